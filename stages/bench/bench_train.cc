// `zsnav bench train`: A3C training throughput at a profile's model size on
// a paper-size room, with random maps and detections (the network's cost
// does not depend on their values).
#include <cstdio>

#include "data/catalog/catalog.h"
#include "stages/bench/bench.h"
#include "stages/bench/timing.h"
#include "stages/nav/train.h"

namespace zsnav::stages {

pipeline::Status BenchTrain(const std::string& model, const std::string& profile, int workers, int envs,
                            int64_t steps) {
  if (model != "baseline")
    return pipeline::Status::InvalidArgument("zsnav bench train: --model: expected baseline, got '" + model + "'");
  auto c = data::WorldConfig::ForProfile("thor", profile);
  if (!c.ok()) return c.status();
  TrainSettings s = TrainFor(c.value());
  if (envs > 0) s.envs = envs;
  // The perception sizes of the profile (backbone map, detector width).
  int channels = 512, side = 7, det_dim = 256;
  if (profile == "default") channels = 128, side = 6, det_dim = 128;
  if (profile == "tiny") channels = 64, side = 2, det_dim = 64;
  NavWorld w;
  w.dir = "(bench)";
  w.scenes.push_back(BenchNavScene());
  w.names.push_back(w.scenes[0].scene);
  const data::Catalog& cat = data::Catalog::Embedded();
  w.known = cat.Targets("thor", data::TargetKind::kKnown);
  w.classes = int(w.known.size()), w.attributes = cat.num_attributes();
  w.channels = channels, w.side = side, w.det_dim = det_dim;
  w.target.resize(cat.classes().size());
  std::vector<float> ti(size_t(w.target_dim()), 0.0f);
  ti[0] = 1.0f;
  w.target[size_t(w.known[0])] = ti;
  const int S = w.scenes[0].num_states();
  pipeline::Rng rng(1);
  w.maps.resize(1);
  w.maps[0].resize(S, channels * side * side);
  for (Eigen::Index i = 0; i < w.maps[0].size(); ++i) w.maps[0].data()[i] = float(rng.Uniform());
  data::ObjectBuffers b;
  b.classes = w.classes, b.dim = det_dim;
  b.offsets = {0};
  for (int st = 0; st < S; ++st) {
    for (int k = 0; k < 3; ++k) {
      b.cls.push_back(int32_t((st + 7 * k) % w.classes));
      for (int q = 0; q < det_dim; ++q) b.feature.push_back(float(rng.Uniform(-1, 1)));
      for (int q = 0; q < 4; ++q) b.box.push_back(float(rng.Uniform()));
      b.score.push_back(float(rng.Uniform()));
    }
    b.offsets.push_back(int32_t(b.cls.size()));
  }
  w.objects.push_back(std::move(b));
  TrainOptions o;
  o.steps = steps, o.workers = workers, o.quiet = true, o.seed = 1;
  TrainReport r;
  ZSNAV_RETURN_IF_ERROR(TrainOn(w, s, o, &r));
  const auto& m = w.Fit(s.sizes);
  std::printf("profile: %s  maps %dx%dx%d  classes %d  det_dim %d  lstm %d->%d\n", profile.c_str(), channels, side,
              side, w.classes, det_dim, m.lstm_input(), m.hidden);
  std::printf("workers: %d  envs_per_worker: %d  rollout: %d  scene states: %d\n", workers, s.envs, s.rollout, S);
  std::printf("steps: %lld  updates: %lld  episodes: %lld  seconds: %.2f\n", (long long)r.steps,
              (long long)r.updates, (long long)r.episodes, r.seconds);
  // This machine's one-core GEMM peak in the same run: these machines vary
  // (we measured 46 to 158 GFLOP/s on days apart), so compare the ratio.
  Eigen::setNbThreads(1);
  models::Mat<float> a = models::Mat<float>::Random(512, 512), bm = models::Mat<float>::Random(512, 512), cm(512, 512);
  const double gemm = 2.0 * 512 * 512 * 512 / MedianSeconds([&] { cm.noalias() = a * bm; }, 9) / 1e9;
  std::printf("gemm_gflops: %.1f\n", gemm);
  std::printf("train_steps_per_s_per_gemm_gflops: %.1f\n", r.steps_per_s / gemm);
  std::printf("peak_rss_mb: %.0f\n", r.peak_rss_kb / 1024.0);
  std::printf("train_steps_per_s: %.0f\n", r.steps_per_s);
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
