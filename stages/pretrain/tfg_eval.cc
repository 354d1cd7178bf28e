#include "stages/pretrain/tfg_eval.h"

#include <cstdio>
#include <map>

#include "data/catalog/catalog.h"
#include "pipeline/artifact.h"
#include "stages/perception/backbone_stage.h"
#include "stages/pretrain/tfg_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

double FrechetDistance(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  auto moments = [](const Eigen::MatrixXd& x, Eigen::VectorXd* mu, Eigen::MatrixXd* cov) {
    *mu = x.colwise().mean().transpose();
    const Eigen::MatrixXd c = x.rowwise() - mu->transpose();
    *cov = c.transpose() * c / double(std::max<Eigen::Index>(1, x.rows() - 1));
  };
  auto sqrt_psd = [](const Eigen::MatrixXd& m) {
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (m + m.transpose()));
    return Eigen::MatrixXd(es.eigenvectors() * es.eigenvalues().cwiseMax(0).cwiseSqrt().asDiagonal() *
                           es.eigenvectors().transpose());
  };
  Eigen::VectorXd ma, mb;
  Eigen::MatrixXd ca, cb;
  moments(a, &ma, &ca);
  moments(b, &mb, &cb);
  const Eigen::MatrixXd ra = sqrt_psd(ca);
  return (ma - mb).squaredNorm() + ca.trace() + cb.trace() - 2 * sqrt_psd(ra * cb * ra).trace();
}

namespace {

// Each map (C·m², channel-major) averaged over its m² cells.
Eigen::MatrixXd Pooled(const float* maps, size_t n, int channels, int cells) {
  Eigen::MatrixXd out(Eigen::Index(n), channels);
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < channels; ++c) {
      double s = 0;
      for (int k = 0; k < cells; ++k) s += maps[(i * size_t(channels) + size_t(c)) * size_t(cells) + size_t(k)];
      out(Eigen::Index(i), c) = s / cells;
    }
  return out;
}

}  // namespace

pipeline::StatusOr<Json> EvaluateTfg(const TfgEvalOptions& o, std::string* report) {
  const std::string& dir = o.world;
  auto cfg = LoadWorld(dir);
  if (!cfg.ok()) return cfg.status();
  auto info = pipeline::CheckArtifact(TfgImagesPath(dir), "tfg-generate", kTfgImagesSchema);
  if (!info.ok()) return info.status();
  // The generated images must come from the world's current generator and backbone.
  TfgSettings ts = TfgFor(cfg.value());
  ZSNAV_RETURN_IF_ERROR(ts.MergeJson(Json::parse(info.value().config_json), TfgImagesPath(dir) + ": zsnav_config"));
  pipeline::Provenance p;
  ZSNAV_RETURN_IF_ERROR(TfgGenerateProvenance(dir, cfg.value(), ts, &p));
  if (!pipeline::IsUpToDate(TfgImagesPath(dir), p))
    return Status::DataError(TfgImagesPath(dir) +
                             ": expected images of the world's current tfg.h5 and backbone.h5, found older ones; "
                             "run `zsnav stage tfg-generate --world " + dir + "`");
  auto f = H5File::Open(TfgImagesPath(dir));
  if (!f.ok()) return f.status();
  std::vector<int32_t> classes, kinds;
  std::vector<float> maps;
  Dims md;
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/classes", &classes));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/kinds", &kinds, nullptr, {(long long)classes.size()}));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/maps", &maps, &md, {(long long)classes.size(), -1, -1}));
  auto channels = f.value().GetAttrInt("/", "channels");
  auto map_side = f.value().GetAttrInt("/", "map_side");
  auto side = f.value().GetAttrInt("/", "side");
  auto background = f.value().GetAttrInt("/", "background");
  for (const Status* s : {&channels.status(), &map_side.status(), &side.status(), &background.status()})
    if (!s->ok()) return *s;
  const int C = int(channels.value()), cells = int(map_side.value() * map_side.value()), K = int(md[1]);

  // Real crops of every class of the family, from val scenes (evaluation only).
  const data::Catalog& cat = data::Catalog::Embedded();
  std::vector<int> all;
  for (int k = 0; k < 3; ++k)
    for (int c : cat.Targets(cfg.value().family, data::TargetKind(k))) all.push_back(c);
  CropsSettings cs = CropsFor(cfg.value());
  cs.side = int(side.value());
  if (o.min_pixels > 0) cs.min_pixels = o.min_pixels;
  CropSet real;
  ZSNAV_RETURN_IF_ERROR(CutCrops(dir, cfg.value(), cs, 1, false, all, "evaluate-tfg", nullptr, &real));
  if (real.size() == 0) return Status::DataError(dir + ": no crop of any class in the val scenes");
  auto net = LoadBackbone(dir);
  if (!net.ok()) return net.status();
  models::Mat<float> rmaps;
  CanvasFeatures(net.value().get(), real.images.data(), real.size(), cs.side, int(background.value()),
                 ts.object_fraction, &rmaps);
  Eigen::MatrixXd rf = Pooled(rmaps.data(), real.size(), C, cells);
  const Eigen::RowVectorXd mu = rf.colwise().mean();
  const Eigen::RowVectorXd sd =
      ((rf.rowwise() - mu).array().square().colwise().mean().sqrt()).cwiseMax(1e-6).matrix();
  auto standardise = [&](Eigen::MatrixXd x) {
    return Eigen::MatrixXd((x.rowwise() - mu).array().rowwise() / sd.array());
  };
  rf = standardise(rf);
  std::map<int, std::vector<Eigen::Index>> rows_of;
  for (size_t i = 0; i < real.size(); ++i) rows_of[real.cls[i]].push_back(Eigen::Index(i));
  std::vector<int> centroid_class;
  Eigen::MatrixXd centroids(Eigen::Index(rows_of.size()), C);
  for (const auto& [c, rows] : rows_of) {
    Eigen::RowVectorXd s = Eigen::RowVectorXd::Zero(C);
    for (auto r : rows) s += rf.row(r);
    centroids.row(Eigen::Index(centroid_class.size())) = s / double(rows.size());
    centroid_class.push_back(c);
  }
  auto nearest = [&](const Eigen::RowVectorXd& x) {
    Eigen::Index best = 0;
    (centroids.rowwise() - x).rowwise().squaredNorm().minCoeff(&best);
    return centroid_class[size_t(best)];
  };
  const double chance = 1.0 / double(centroid_class.size());

  Json per_class = Json::array();
  std::map<int, std::vector<double>> acc_by_kind, real_by_kind;
  char line[256];
  *report = "| class | kind | generated nearest own | real val crops nearest own | val crops | Fréchet |\n"
            "| --- | --- | --- | --- | --- | --- |\n";
  for (size_t m = 0; m < classes.size(); ++m) {
    const int c = classes[m];
    const Eigen::MatrixXd gf = standardise(Pooled(&maps[m * size_t(K) * size_t(C) * size_t(cells)], size_t(K), C, cells));
    const auto it = rows_of.find(c);
    const std::string name = cat.cls(c).name, kind = kinds[m] == 1 ? "unknown" : "unseen";
    Json j = {{"class", name}, {"kind", kind}, {"generated", K}};
    if (it == rows_of.end()) {
      j["val_crops"] = 0;
      per_class.push_back(j);
      std::snprintf(line, sizeof(line), "| %s | %s | - | - | 0 | - |\n", name.c_str(), kind.c_str());
      *report += line;
      continue;
    }
    int right = 0, real_right = 0;
    for (Eigen::Index k = 0; k < gf.rows(); ++k) right += nearest(gf.row(k)) == c;
    Eigen::MatrixXd own(Eigen::Index(it->second.size()), C);
    for (size_t i = 0; i < it->second.size(); ++i) {
      own.row(Eigen::Index(i)) = rf.row(it->second[i]);
      real_right += nearest(rf.row(it->second[i])) == c;
    }
    const double acc = double(right) / K, real_acc = double(real_right) / double(own.rows());
    const double fd = own.rows() >= 2 ? FrechetDistance(own, gf) : -1;
    acc_by_kind[kinds[m]].push_back(acc);
    real_by_kind[kinds[m]].push_back(real_acc);
    j["val_crops"] = own.rows(), j["accuracy"] = acc, j["real_accuracy"] = real_acc, j["frechet"] = fd;
    per_class.push_back(j);
    std::snprintf(line, sizeof(line), "| %s | %s | %.3f | %.3f | %ld | %.1f |\n", name.c_str(), kind.c_str(), acc,
                  real_acc, long(own.rows()), fd);
    *report += line;
  }
  auto mean = [](const std::vector<double>& v) {
    double s = 0;
    for (double x : v) s += x;
    return v.empty() ? 0.0 : s / double(v.size());
  };
  const double unseen = mean(acc_by_kind[2]), unknown = mean(acc_by_kind[1]);
  Json out = {{"world", dir},
              {"classes", per_class},
              {"centroids", centroid_class.size()},
              {"chance", chance},
              {"unknown_accuracy", unknown},
              {"unseen_accuracy", unseen},
              {"unknown_real_accuracy", mean(real_by_kind[1])},
              {"unseen_real_accuracy", mean(real_by_kind[2])},
              {"unseen_vs_chance", unseen / chance},
              {"settings", ts.GenerateJson()},
              {"mode", ts.mode},
              {"val_min_pixels", cs.min_pixels}};
  if (auto mode = f.value().GetAttrString("/", "mode"); mode.ok()) out["mode"] = mode.value();
  std::snprintf(line, sizeof(line),
                "\nunknown: %.3f (real val crops %.3f); unseen: %.3f (real val crops %.3f); %zu centroids\n",
                unknown, mean(real_by_kind[1]), unseen, mean(real_by_kind[2]), centroid_class.size());
  *report += line;
  std::snprintf(line, sizeof(line), "tfg_unseen_accuracy: %.4f\ntfg_chance: %.4f\ntfg_unseen_vs_chance: %.2f\n",
                unseen, chance, unseen / chance);
  *report += line;
  if (!o.out.empty()) ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(o.out, out.dump(2) + "\n"));
  return out;
}

}  // namespace zsnav::stages
