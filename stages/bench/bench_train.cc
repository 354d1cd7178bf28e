// `zsnav bench train`: A3C training throughput at a profile's model size on
// paper-size rooms, with random maps and detections (the network's cost
// does not depend on their values), held in memory or streamed from HDF5.
#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "data/catalog/catalog.h"
#include "models/nav/registry.h"
#include "stages/bench/bench.h"
#include "stages/perception/perception_stages.h"
#include "stages/bench/timing.h"
#include "stages/nav/train.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::Status;

namespace {

// One scene's random detections (three known objects per state) without
// their feature vectors, which `features` receives (rows × det_dim).
data::ObjectBuffers RandomBuffers(int S, int classes, int det_dim, pipeline::Rng* rng, std::vector<float>* features) {
  data::ObjectBuffers b;
  b.classes = classes, b.dim = det_dim;
  b.offsets = {0};
  b.pose.assign(size_t(S) * 4, 0.0f);
  for (int st = 0; st < S; ++st) {
    for (int k = 0; k < 3; ++k) {
      b.cls.push_back(int32_t((st + 7 * k) % classes));
      for (int q = 0; q < det_dim; ++q) features->push_back(float(rng->Uniform(-1, 1)));
      for (int q = 0; q < 4; ++q) b.box.push_back(float(rng->Uniform()));
      b.score.push_back(float(rng->Uniform()));
    }
    b.offsets.push_back(int32_t(b.cls.size()));
  }
  return b;
}

// features_<i>.h5 (/features, one chunk per state as the features stage
// writes it) and buffers_<i>.h5 (/feature), filled block by block.
Status WriteBenchScene(const std::string& tmp, int i, int S, int dim, const std::vector<float>& det, int det_dim,
                       pipeline::Rng* rng, std::string* features_path, std::string* buffers_path) {
  *features_path = tmp + "/features_" + std::to_string(i) + ".h5";
  *buffers_path = tmp + "/buffers_" + std::to_string(i) + ".h5";
  auto f = pipeline::H5File::Create(*features_path);
  if (!f.ok()) return f.status();
  pipeline::DatasetOptions o;
  o.chunk = {1, hsize_t(dim)};
  ZSNAV_RETURN_IF_ERROR(f.value().Create<float>("/features", Dims{hsize_t(S), hsize_t(dim)}, o));
  std::vector<float> block;
  for (int s0 = 0; s0 < S; s0 += 256) {
    const int n = std::min(256, S - s0);
    block.resize(size_t(n) * size_t(dim));
    for (float& v : block) v = float(rng->Uniform());
    ZSNAV_RETURN_IF_ERROR(f.value().WriteBlock("/features", hsize_t(s0), Dims{hsize_t(n), hsize_t(dim)}, block.data()));
  }
  ZSNAV_RETURN_IF_ERROR(f.value().Close());
  auto b = pipeline::H5File::Create(*buffers_path);
  if (!b.ok()) return b.status();
  ZSNAV_RETURN_IF_ERROR(
      b.value().Write("/feature", Dims{hsize_t(det.size() / size_t(det_dim)), hsize_t(det_dim)}, det.data()));
  return b.value().Close();
}

}  // namespace

Status BenchTrain(const BenchTrainOptions& opt) {
  if (opt.obs != "memory" && opt.obs != "stream")
    return Status::InvalidArgument("zsnav bench train: --obs: expected memory or stream, got '" + opt.obs + "'");
  if (opt.scenes < 1) return Status::InvalidArgument("zsnav bench train: --scenes: expected ≥ 1");
  auto c = data::WorldConfig::ForProfile("thor", opt.profile);
  if (!c.ok()) return c.status();
  auto ts = TrainSettings::ForProfile(opt.profile, opt.model);
  if (!ts.ok()) return ts.status();
  TrainSettings s = ts.value();
  if (opt.envs > 0) s.envs = opt.envs;
  s.steps = opt.steps;
  // The perception sizes of the profile (backbone map, detector width).
  const PerceptionShape ps = PerceptionShapeFor(c.value());
  const int channels = ps.channels, side = ps.side, det_dim = ps.det_dim;
  const int dim = channels * side * side;
  NavWorld w;
  w.dir = "(bench)";
  const data::Catalog& cat = data::Catalog::Embedded();
  w.known = cat.Targets("thor", data::TargetKind::kKnown);
  w.classes = int(w.known.size()), w.attributes = cat.num_attributes();
  w.channels = channels, w.side = side, w.det_dim = det_dim;
  w.target.resize(cat.classes().size());
  std::vector<float> ti(size_t(w.target_dim()), 0.0f);
  ti[0] = 1.0f;
  w.target[size_t(w.known[0])] = ti;
  w.streamed = opt.obs == "stream";
  data::NavData room = BenchNavScene();
  const int S = room.num_states();
  // A model that reads the UOI buffers trains on known and unknown targets:
  // the room gets an unknown target too (the same goal cell), and random
  // CLS and f_t per state.
  const models::NavNetEntry* entry = models::FindNavNet(opt.model);
  const bool uoi = entry && entry->needs.uoi;
  const int unknown = cat.Targets("thor", data::TargetKind::kUnknown)[0];
  if (uoi) {
    if (opt.obs == "stream")
      return Status::InvalidArgument("zsnav bench train: --model " + opt.model + " is benched in memory only");
    room.targets.insert(room.targets.end(), {unknown, int32_t(data::TargetKind::kUnknown)});
    const std::vector<int32_t> dist = room.dist;
    const std::vector<int8_t> opt_a = room.optimal_action;
    room.dist.insert(room.dist.end(), dist.begin(), dist.end());
    room.optimal_action.insert(room.optimal_action.end(), opt_a.begin(), opt_a.end());
    std::vector<float> tu(size_t(w.target_dim()), 0.0f);
    tu[size_t(w.classes)] = 1.0f;
    for (int a = 0; a < w.attributes; ++a) tu[size_t(w.classes + 1 + a)] = cat.cls(unknown).Has(a) ? 1.0f : 0.0f;
    w.target[size_t(unknown)] = tu;
    w.uoi_dim = det_dim;
  }
  if (entry && (entry->needs.class_prior || entry->pretrain || entry->reward != "sparse")) {
    // SP's prior, GMAN's known-class frames and reward: every known and
    // unknown class a target of the room (the same goal cell), one
    // instance each, each state seeing three of them.
    const std::vector<int32_t> dist = room.dist;
    const std::vector<int8_t> opt_a = room.optimal_action;
    room.instance_class = {-1};
    for (auto kind : {data::TargetKind::kKnown, data::TargetKind::kUnknown})
      for (int c : cat.Targets("thor", kind)) {
        room.instance_class.push_back(c);
        if (room.TargetRow(c) >= 0) continue;
        room.targets.insert(room.targets.end(), {c, int32_t(kind)});
        room.dist.insert(room.dist.end(), dist.begin(), dist.end());
        room.optimal_action.insert(room.optimal_action.end(), opt_a.begin(), opt_a.end());
        std::vector<float> t(size_t(w.target_dim()), 0.0f);
        const auto at = std::find(w.known.begin(), w.known.end(), c);
        t[size_t(at != w.known.end() ? at - w.known.begin() : w.classes)] = 1.0f;
        for (int a = 0; a < w.attributes; ++a) t[size_t(w.classes + 1 + a)] = cat.cls(c).Has(a) ? 1.0f : 0.0f;
        w.target[size_t(c)] = t;
      }
    const int n = int(room.instance_class.size()) - 1;
    room.visible_offsets = {0}, room.visible_instances.clear();
    for (int st = 0; st < S; ++st) {
      for (int k = 0; k < 3; ++k) room.visible_instances.push_back(1 + (st * 7 + k * 5) % n);
      room.visible_offsets.push_back(int32_t(room.visible_instances.size()));
    }
    room.visible15_offsets = room.visible_offsets, room.visible15_instances = room.visible_instances;
    room.instance_position.assign(room.instance_class.size() * 3, 0.0f);
  }
  if (w.streamed) std::filesystem::create_directories(opt.tmp);
  double write_s = 0;
  for (int i = 0; i < opt.scenes; ++i) {
    w.scenes.push_back(room);
    w.names.push_back(room.scene + "_" + std::to_string(i));
    pipeline::Rng rng(pipeline::SplitSeed(1, "bench-train-scene", uint64_t(i)));
    std::vector<float> det;
    w.objects.push_back(RandomBuffers(S, w.classes, det_dim, &rng, &det));
    for (int st = 0; st < S; ++st) {
      float* p = &w.objects.back().pose[size_t(st) * 4];
      p[0] = float(room.X(st)), p[1] = float(room.Z(st)), p[2] = float(room.Rotation(st)), p[3] = float(room.Horizon(st));
    }
    if (uoi) {
      data::UoiBuffers u;
      u.classes = {unknown}, u.kinds = {int32_t(data::TargetKind::kUnknown)}, u.states = S, u.feature = det_dim;
      u.cls_source = "uoi";
      for (int st = 0; st < S; ++st) u.cls.push_back(float(rng.Uniform()));
      for (int k = 0; k < S * det_dim; ++k) u.ft.push_back(float(rng.Uniform(-1, 1)));
      w.uoi.push_back(std::move(u));
      w.uoi_paths.emplace_back();
    }
    w.maps.emplace_back();
    w.feature_paths.emplace_back(), w.buffer_paths.emplace_back();
    const int64_t map_bytes = int64_t(S) * dim * 4, det_bytes = int64_t(det.size()) * 4;
    w.stream_bytes += map_bytes + det_bytes;
    if (w.streamed) {
      const double t0 = NowSeconds();
      ZSNAV_RETURN_IF_ERROR(
          WriteBenchScene(opt.tmp, i, S, dim, det, det_dim, &rng, &w.feature_paths.back(), &w.buffer_paths.back()));
      write_s += NowSeconds() - t0;
    } else {
      w.maps.back().resize(S, dim);
      for (Eigen::Index k = 0; k < w.maps.back().size(); ++k) w.maps.back().data()[k] = float(rng.Uniform());
      w.objects.back().feature = std::move(det);
      w.memory_bytes += map_bytes + det_bytes;
    }
  }
  std::vector<std::string> gemms = {opt.gemm};
  if (opt.gemm == "both") gemms = {"fp32", "bf16"};
  std::vector<TrainReport> reports;
  Status st;
  for (const std::string& g : gemms) {
    TrainOptions o;
    o.workers = opt.workers, o.quiet = true, o.seed = 1;
    s.gemm = g;
    reports.emplace_back();
    st = TrainOn(w, s, o, &reports.back());
    if (!st.ok()) break;
  }
  // Another model is measured beside the Baseline, in the same run.
  TrainReport base;
  if (st.ok() && opt.model != "baseline") {
    auto bs = TrainSettings::ForProfile(opt.profile, "baseline");
    if (!bs.ok()) return bs.status();
    TrainSettings b = bs.value();
    b.envs = s.envs, b.steps = s.steps;
    TrainOptions o;
    o.workers = opt.workers, o.quiet = true, o.seed = 1;
    st = TrainOn(w, b, o, &base);
  }
  if (w.streamed) std::filesystem::remove_all(opt.tmp);
  ZSNAV_RETURN_IF_ERROR(st);
  const TrainReport& r = reports.back();
  std::printf("model: %s  profile: %s  maps %dx%dx%d  classes %d  det_dim %d  settings %s\n", opt.model.c_str(),
              opt.profile.c_str(), channels, side, side, w.classes, det_dim, s.net.dump().c_str());
  std::printf("workers: %d  envs_per_worker: %d  rollout: %d  scenes: %d x %d states\n", opt.workers, s.envs, s.rollout,
              opt.scenes, S);
  std::printf("obs: %s  maps+detector features %.0f MB (%s)%s\n", opt.obs.c_str(), w.stream_bytes / 1e6,
              w.streamed ? "on disk, read per step" : "in memory",
              w.streamed ? ("; files written in " + std::to_string(int(write_s)) + " s").c_str() : "");
  for (const TrainReport& q : reports) {
    std::printf("gemm: %s  steps: %lld  updates: %lld  episodes: %lld  seconds: %.2f\n", q.gemm.c_str(),
                (long long)q.steps, (long long)q.updates, (long long)q.episodes, q.seconds);
    if (reports.size() > 1) std::printf("train_steps_per_s_%s: %.0f\n", q.gemm.c_str(), q.steps_per_s);
  }
  if (reports.size() > 1)
    std::printf("bf16_speedup: %.2f  (bf16 over fp32, one run)\n", reports[1].steps_per_s / reports[0].steps_per_s);
  // This machine's one-core GEMM peak in the same run: these machines vary
  // (we measured 46 to 158 GFLOP/s on days apart), so compare the ratio.
  Eigen::setNbThreads(1);
  models::Mat<float> a = models::Mat<float>::Random(512, 512), bm = models::Mat<float>::Random(512, 512), cm(512, 512);
  const double gemm = 2.0 * 512 * 512 * 512 / MedianSeconds([&] { cm.noalias() = a * bm; }, 9) / 1e9;
  std::printf("gemm_gflops: %.1f\n", gemm);
  std::printf("train_steps_per_s_per_gemm_gflops: %.1f\n", r.steps_per_s / gemm);
  // The matrix products of one environment step (NavNet::TrainFlopsPerStep).
  pipeline::Rng init(1);
  auto net = MakeNavNet(*models::FindNavNet(opt.model), s.net, w, &init, "bench");
  if (!net.ok()) return net.status();
  if (const double flop = net.value()->TrainFlopsPerStep(); flop > 0) {
    const double achieved = flop * r.steps_per_s / 1e9;
    std::printf("gemm_mflop_per_env_step: %.1f\n", flop / 1e6);
    std::printf("train_gemm_gflops: %.1f\n", achieved);
    std::printf("train_gemm_fraction_of_peak: %.2f  (over %d workers at the one-core fp32 peak; %s run)\n",
                achieved / (gemm * opt.workers), opt.workers, r.gemm.c_str());
  }
  std::printf("peak_rss_mb: %.0f\n", r.peak_rss_kb / 1024.0);
  if (opt.model != "baseline") {
    std::printf("baseline_train_steps_per_s: %.0f  (the same world, workers and environments)\n", base.steps_per_s);
    std::printf("vs_baseline: %.3f\n", r.steps_per_s / base.steps_per_s);
  }
  std::printf("train_steps_per_s: %.0f\n", r.steps_per_s);
  return Status::Ok();
}

}  // namespace zsnav::stages
