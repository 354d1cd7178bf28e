// `zsnav bench tfg` and `zsnav bench uoi`. tfg: the target feature generator at a profile's sizes
// (TfgSettings, CropsSettings' side) on random images and attributes:
// training steps per second, the UNet's forward and backward apart, and
// images sampled per second in both conditioning modes; the stage's time at
// the profile's steps estimated from the measured rate. uoi: the UOI's
// forward per state and class (N = 1, batches of 64) at each profile's sizes,
// on the calling thread (nothing in the UOI splits a batch between threads).
#include <cstdio>

#include "models/nn/optim.h"
#include "stages/bench/bench.h"
#include "stages/bench/timing.h"
#include "stages/perception/perception_common.h"
#include "stages/pretrain/tfg_stage.h"
#include "stages/pretrain/uoi_stage.h"

namespace zsnav::stages {

pipeline::Status BenchTfg(const std::string& profile, int threads, int reps) {
  const TfgSettings ts = TfgSettings::ForProfile(profile);
  const int side = CropsSettings::ForProfile(profile).side, A = 39;
  models::IntraOpThreads intra(threads);
  std::printf("profile %s: side %d, base %d, %zu levels, emb %d, batch %d, %d threads\n", profile.c_str(), side,
              ts.base, ts.mults.size(), ts.emb, ts.batch, threads);
  double train_s = 0;
  for (const char* mode : {"composable", "joint"}) {
    TfgSettings m = ts;
    m.mode = mode;
    pipeline::Rng rng(1);
    models::Tfg<float> g(m.ModelConfig(side, A), &rng);
    models::Mat<float> x(ts.batch, 3 * side * side);
    for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = float(rng.Uniform(-1, 1));
    std::vector<uint8_t> attrs(size_t(ts.batch) * A, 0);
    for (size_t i = 0; i < attrs.size(); ++i) attrs[i] = rng.Uniform() < 0.15;
    models::AdamOptions ao;
    ao.lr = ts.lr, ao.eps = 1e-8, ao.amsgrad = false;
    models::Adam<float> adam(models::CollectParams<float>(&g), ao);
    const double step = MedianSeconds(
        [&] {
          models::ZeroGrad<float>(&g);
          g.TrainBatch(x, attrs, ts.drop, &rng);
          adam.Step();
        },
        reps);
    // The UNet alone: the prediction, then the prediction with its backward.
    models::Mat<float> cond = models::Mat<float>::Zero(ts.batch, A), eps;
    const std::vector<int> t(size_t(ts.batch), 500);
    const std::vector<uint8_t> null(size_t(ts.batch), 0);
    const double fwd = MedianSeconds([&] { g.Predict(x, t, cond, null, &eps, nullptr); }, reps);
    const double fwd_bwd = MedianSeconds(
        [&] {
          models::Tfg<float>::Cache c;
          g.Predict(x, t, cond, null, &eps, &c);
          g.Backward(eps, c);
        },
        reps);
    // Sampling K images of a class with 6 attributes.
    std::vector<uint8_t> a(A, 0);
    for (int k : {1, 6, 9, 17, 24, 30}) a[size_t(k)] = 1;
    const double sample = MedianSeconds([&] { g.Sample(a, ts.images_per_class, ts.sample_steps, ts.guidance, &rng); },
                                        std::max(1, reps / 4));
    std::printf("%s: train step %.1f ms (prediction %.1f ms, with backward %.1f ms), %d images in %.2f s\n", mode,
                step * 1e3, fwd * 1e3, fwd_bwd * 1e3, ts.images_per_class, sample);
    std::printf("tfg_%s_sampled_images_per_s: %.2f\n", mode, ts.images_per_class / sample);
    if (m.mode == ts.mode) train_s = step;
  }
  std::printf("tfg stage at %s (%d steps): about %.1f min\n", profile.c_str(), ts.steps, ts.steps * train_s / 60);
  std::printf("tfg_train_steps_per_s: %.2f\n", 1 / train_s);
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages

namespace zsnav::stages {

pipeline::Status BenchUoi(int reps) {
  double last = 0;
  for (const char* profile : {"tiny", "default", "paper"}) {
    auto cfg = data::WorldConfig::ForProfile("thor", profile);
    if (!cfg.ok()) return cfg.status();
    const PerceptionShape ps = PerceptionShapeFor(cfg.value());
    const UoiSettings us = UoiSettings::ForProfile(profile);
    pipeline::Rng rng(1);
    models::Uoi<float> u(models::UoiConfig{ps.channels, ps.side, us.d_model, us.heads, us.ffn, us.layers, ps.det_dim},
                         &rng);
    const int B = 64, D = ps.channels * ps.side * ps.side;
    models::Mat<float> obs(B, D), gen(B, D), ft, logit;
    for (Eigen::Index i = 0; i < obs.size(); ++i) obs.data()[i] = float(rng.Normal()), gen.data()[i] = float(rng.Normal());
    const double t = MedianSeconds([&] { u.Forward(obs, gen, 1, &ft, &logit, nullptr); }, reps) / B;
    std::printf("%s: map %dx%d² (%d tokens), d_model %d, %d layers: %.3f ms per state and class\n", profile,
                ps.channels, ps.side, 1 + 2 * ps.side * ps.side, us.d_model, us.layers, t * 1e3);
    std::printf("uoi_%s_forward_ms: %.4f\n", profile, t * 1e3);
    last = t;
  }
  std::printf("uoi_forward_ms: %.4f\n", last * 1e3);
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
