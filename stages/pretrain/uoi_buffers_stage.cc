#include "stages/pretrain/uoi_buffers_stage.h"

#include <cmath>

#include "data/catalog/catalog.h"
#include "stages/perception/perception_common.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

std::string UoiBuffersPath(const std::string& dir, const std::string& scene, bool ground_truth_cls) {
  return dir + (ground_truth_cls ? "/uoi_buffers_gt/" : "/uoi_buffers/") + scene + ".h5";
}

Status RunUoiBuffersStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                          const UoiSettings& us, const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefusePerceptionOnly(spec, "uoi-buffers"));
  auto gen = ReadGenerated(dir);
  if (!gen.ok()) return gen.status();
  const GeneratedMaps& g = gen.value();
  auto trained = LoadUoi(dir, cfg, g);
  if (!trained.ok()) return trained.status();
  auto fi = pipeline::CheckArtifact(FeaturesPath(dir, spec.name), "features", kFeaturesSchema);
  if (!fi.ok()) return fi.status();
  pipeline::Provenance p;
  p.stage = "uoi-buffers";
  p.schema_version = kUoiBuffersSchema;
  p.config_json = Json{{"ground_truth_cls", us.ground_truth_cls}, {"float16", cfg.perception_float16}}.dump();
  p.inputs["uoi"] = trained.value().fingerprint;
  p.inputs["tfg_images"] = g.fingerprint;
  p.inputs["features"] = fi.value().fingerprint;
  if (us.ground_truth_cls) {
    auto gi = pipeline::CheckArtifact(WorldPaths{dir}.graph(spec.name), "graph", kGraphSchema);
    if (!gi.ok()) return gi.status();
    p.inputs["graph"] = gi.value().fingerprint;
  }
  const std::string out = UoiBuffersPath(dir, spec.name, us.ground_truth_cls);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();

  // The split's unlabeled classes: unknown (training), unknown then unseen (val, test).
  std::vector<int> cols;
  for (size_t m = 0; m < g.classes.size(); ++m)
    if (g.kinds[m] == int(data::TargetKind::kUnknown) || (spec.split > 0 && g.kinds[m] == int(data::TargetKind::kUnseen)))
      cols.push_back(int(m));
  auto scene = LoadSceneMaps(dir, spec.name, g.D);
  if (!scene.ok()) return scene.status();
  const SceneMaps& sm = scene.value();
  const int S = int(sm.maps.rows()), U = int(cols.size());
  models::Uoi<float>& net = *trained.value().net;
  const int F = net.config().feature;
  std::vector<float> cls(size_t(S) * U), ft(size_t(S) * U * F);
  // Blocks of 64 states: one forward over a whole scene (≈ 1,800 states)
  // ran 7× slower than `bench uoi`'s batches of 64, and held 4 GB.
  constexpr int kBlock = 64;
  models::Mat<float> gen_rows, f, logit;
  for (int u = 0; u < U; ++u) {
    const int m = cols[size_t(u)];
    for (int s0 = 0; s0 < S; s0 += kBlock) {
      const int n = std::min(kBlock, S - s0);
      gen_rows = Eigen::Map<const models::Mat<float>>(g.mean(size_t(m)), 1, g.D).replicate(n, 1);
      net.Forward(sm.maps.middleRows(s0, n), gen_rows, 1, &f, &logit, nullptr);
      for (int k = 0; k < n; ++k) {
        const int s = s0 + k;
        cls[size_t(s) * U + size_t(u)] = us.ground_truth_cls ? (Visible(sm, s, g.classes[size_t(m)]) ? 1.f : 0.f)
                                                             : 1.f / (1.f + std::exp(-logit(k, 0)));
        std::copy(f.row(k).data(), f.row(k).data() + F, &ft[(size_t(s) * U + size_t(u)) * size_t(F)]);
      }
    }
    if (opt.progress) opt.progress->Update(u + 1, U);
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(out, p));
  std::vector<int32_t> classes, kinds;
  for (int m : cols) classes.push_back(g.classes[size_t(m)]), kinds.push_back(g.kinds[size_t(m)]);
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/classes", classes));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/kinds", kinds));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/cls", Dims{hsize_t(S), hsize_t(U)}, cls.data()));
  pipeline::DatasetOptions o;
  o.chunk = {1, hsize_t(std::max(1, U * F))};
  o.float16 = cfg.perception_float16;
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/ft", Dims{hsize_t(S), hsize_t(U) * hsize_t(F)}, ft.data(), o));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/ft", "layout", std::string("(S, U*F): class u's f_t at [u*F, (u+1)*F)")));
  ZSNAV_RETURN_IF_ERROR(
      aw.file().SetAttr("/", "cls_source", std::string(us.ground_truth_cls ? "ground_truth" : "uoi")));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "feature", int64_t{F}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "kept_epoch", trained.value().kept_epoch));
  return aw.Commit();
}

}  // namespace zsnav::stages
