#include "stages/eval/tables.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "pipeline/artifact.h"
#include "pipeline/rng.h"
#include "stages/nav/curves.h"
#include "stages/nav/plot.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

namespace {

constexpr const char* kKinds[] = {"known", "unknown", "unseen", "all"};

// The paper's Tables 2 (AI2-THOR) and 3 (RoboTHOR): SR ± std, SPL ± std per
// kind (known, unknown, unseen); "all" is not reported there.
struct PaperRow {
  const char* table;
  const char* label;
  double v[3][4];  // kind → sr, sr_std, spl, spl_std (NAN: not reported)
  int min_lstar = 1;  // the L ≥ bucket
};
constexpr double X = NAN;
const PaperRow kPaper[] = {
    {"table2", "Random", {{4.53, 0.84, 2.02, 0.31}, {0.80, 0.07, 0.22, 0.31}, {0.00, 0.00, 0.00, 0.00}}},
    {"table2", "Baseline", {{52.20, 1.10, 33.40, 0.58}, {20.80, 0.66, 9.28, 0.84}, {18.50, 0.13, 8.05, 0.29}}},
    {"table2", "SP", {{45.30, 0.78, 24.80, 1.22}, {20.50, 0.82, 10.11, 0.21}, {19.60, 0.08, 9.86, 0.10}}},
    {"table2", "SAVN", {{48.60, 1.29, 27.20, 1.15}, {19.20, 0.75, 6.21, 0.19}, {18.60, 0.10, 5.96, 0.25}}},
    {"table2", "LWMCM", {{50.70, 1.20, 32.65, 0.48}, {40.40, 1.52, 29.47, 0.47}, {38.50, 1.44, 27.02, 1.25}}},
    {"table3", "Random", {{2.59, 0.44, 1.02, 0.11}, {0.00, 0.00, 0.00, 0.00}, {0.00, 0.00, 0.00, 0.00}}},
    {"table3", "Baseline", {{42.50, 0.27, 23.87, 0.50}, {17.60, 0.79, 9.52, 0.14}, {16.70, 0.58, 9.15, 0.40}}},
    {"table3", "SP", {{20.20, 1.21, 12.55, 0.47}, {15.70, 0.20, 10.01, 0.41}, {13.20, 0.85, 7.72, 0.50}}},
    {"table3", "SAVN", {{32.90, 0.50, 16.80, 1.15}, {18.50, 0.21, 10.21, 0.88}, {20.90, 0.33, 11.26, 0.74}}},
    {"table3", "GMAN", {{37.10, 0.61, 16.80, 1.15}, {NAN, NAN, NAN, NAN}, {27.67, 0.67, 14.29, 0.37}}},
    {"table3", "LWMCM", {{40.20, 1.31, 21.22, 1.08}, {31.20, 1.55, 20.10, 0.11}, {29.50, 0.85, 19.82, 0.97}}},
    // Table 4: each component added in turn (UOT, TFG + UOI, MCFM, MOGL).
    {"table4", "Baseline", {{52.20, 1.10, 33.40, 0.58}, {20.80, 0.66, 9.28, 0.84}, {18.50, 0.13, 8.05, 0.29}}},
    {"table4", "+UOT", {{49.40, 0.18, 29.29, 0.12}, {29.30, 0.05, 23.03, 0.24}, {28.00, 0.85, 21.88, 0.14}}},
    {"table4", "+TFG+UOI", {{48.40, 0.30, 28.46, 0.45}, {33.00, 0.09, 24.67, 0.41}, {31.40, 0.10, 22.07, 0.32}}},
    {"table4", "+MCFM", {{47.50, 0.27, 28.20, 0.88}, {35.50, 0.40, 27.32, 0.28}, {32.20, 0.44, 25.01, 0.30}}},
    {"table4", "LWMCM", {{50.70, 1.20, 32.65, 0.48}, {40.40, 1.52, 29.47, 0.47}, {38.50, 1.44, 27.02, 1.25}}},
    // Table 5: losses and meta-learning of MCFM and MOGL.
    {"table5", "No L_mcfm", {{50.20, 1.08, 31.62, 0.33}, {37.10, 0.27, 27.07, 0.70}, {35.30, 0.42, 25.98, 1.01}}},
    {"table5", "No L_cca", {{48.90, 0.88, 30.40, 0.45}, {39.50, 0.89, 26.55, 1.25}, {37.80, 0.23, 25.27, 1.31}}},
    {"table5", "MCFM no meta", {{50.60, 1.10, 32.35, 0.55}, {37.50, 0.43, 28.60, 0.22}, {36.40, 0.42, 24.73, 0.08}}},
    {"table5", "MOGL no meta", {{49.70, 0.25, 32.07, 0.88}, {40.00, 1.22, 28.97, 0.59}, {38.30, 0.91, 25.84, 1.20}}},
    {"table5", "LWMCM", {{50.70, 1.20, 32.65, 0.48}, {40.40, 1.52, 29.47, 0.47}, {38.50, 1.44, 27.02, 1.25}}},
    // Supplementary Table 2: the UOI's CLS against its ground truth.
    {"supp2", "LWMCM", {{50.70, 1.20, 32.65, 0.48}, {40.40, 1.52, 29.47, 0.47}, {38.50, 1.44, 27.02, 1.25}}},
    {"supp2", "LWMCM (UOI GT)", {{50.58, 0.99, 32.01, 0.67}, {44.08, 0.58, 30.85, 0.22}, {42.35, 0.66, 27.09, 0.85}}},
    // Supplementary Table 3: LWMCM at L ≥ 1 and L ≥ 5.
    {"supp3", "LWMCM", {{X, X, X, X}, {40.40, 1.52, 29.47, 0.47}, {38.50, 1.44, 27.02, 1.25}}, 1},
    {"supp3", "LWMCM", {{X, X, X, X}, {14.50, 0.33, 9.52, 0.11}, {11.84, 0.22, 8.37, 0.05}}, 5},
};

// One evaluation file's episodes: kind and L* per episode, success and
// SPL per seed and episode.
struct EvalFile {
  std::string checkpoint;  // "" for Random
  std::vector<std::string> kind;
  std::vector<int> lstar;
  std::vector<std::vector<double>> success, spl;
};

pipeline::StatusOr<EvalFile> ReadEval(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound(path + ": cannot open (an evaluation JSON, zsnav evaluate --out)");
  Json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    return Status::DataError(path + ": not JSON: " + e.what());
  }
  if (!j.contains("episode_results"))
    return Status::DataError(path + ": field episode_results missing (evaluated by an older zsnav: evaluate again)");
  EvalFile f;
  if (j.contains("checkpoint") && j["checkpoint"].is_string()) f.checkpoint = j["checkpoint"].get<std::string>();
  try {
    const Json& e = j["episode_results"];
    const auto kinds = e.at("kind").get<std::vector<int>>(), lstar = e.at("lstar").get<std::vector<int>>();
    const auto length = e.at("length").get<std::vector<std::vector<int>>>();
    const auto success = e.at("success").get<std::vector<std::vector<int>>>();
    if (length.size() != success.size() || length.empty())
      return Status::DataError(path + ": episode_results: length and success must hold the same seeds (>= 1)");
    for (int k : kinds) {
      if (k < 0 || k > 2) return Status::DataError(path + ": episode_results.kind: expected 0..2, got " + std::to_string(k));
      f.kind.push_back(kKinds[k]);
    }
    f.lstar = lstar;
    for (size_t s = 0; s < length.size(); ++s) {
      if (length[s].size() != kinds.size() || success[s].size() != kinds.size() || lstar.size() != kinds.size())
        return Status::DataError(path + ": episode_results: seed " + std::to_string(s) + " holds " +
                                 std::to_string(length[s].size()) + " episodes, expected " +
                                 std::to_string(kinds.size()));
      std::vector<double> ok, spl;
      for (size_t i = 0; i < kinds.size(); ++i) {
        ok.push_back(success[s][i] ? 1.0 : 0.0);
        spl.push_back(success[s][i] ? double(lstar[i]) / double(std::max(length[s][i], lstar[i])) : 0.0);
      }
      f.success.push_back(ok), f.spl.push_back(spl);
    }
  } catch (const std::exception& e) {
    return Status::DataError(path + ": episode_results: " + e.what());
  }
  return f;
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / double(v.size());
}
double Std(const std::vector<double>& v) {
  if (v.size() < 2) return 0;
  const double m = Mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / double(v.size() - 1));
}

std::string Fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof(b), "%.2f", v);
  return b;
}

}  // namespace

Json PaperNumbers(const std::string& name, const std::string& label, const std::string& kind, int min_lstar) {
  int k = -1;
  for (int i = 0; i < 3; ++i)
    if (kind == kKinds[i]) k = i;
  if (k < 0) return nullptr;
  for (const PaperRow& r : kPaper)
    if (name == r.table && label == r.label && min_lstar == r.min_lstar && !std::isnan(r.v[k][0]))
      return {{"sr", r.v[k][0]}, {"sr_std", r.v[k][1]}, {"spl", r.v[k][2]}, {"spl_std", r.v[k][3]}};
  return nullptr;
}

pipeline::StatusOr<TableRowSpec> ParseTableRow(const std::string& s) {
  const size_t eq = s.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == s.size())
    return Status::InvalidArgument("--row: expected LABEL=FILE[,FILE...], got '" + s + "'");
  TableRowSpec r;
  r.label = s.substr(0, eq);
  std::stringstream ss(s.substr(eq + 1));
  std::string f;
  while (std::getline(ss, f, ','))
    if (!f.empty()) r.files.push_back(f);
  return r;
}

pipeline::StatusOr<Json> MakeTable(const TableOptions& opt, std::string* markdown) {
  if (opt.rows.empty()) return Status::InvalidArgument("zsnav table: no --row");
  if (opt.resamples < 10) return Status::InvalidArgument("zsnav table: --resamples: expected >= 10");
  Json out = {{"name", opt.name}, {"rows", Json::array()}};
  if (opt.buckets.empty()) return Status::InvalidArgument("zsnav table: no bucket");
  std::string md =
      "| agent | kind | bucket | SR (%) | SR 95% CI | SPL (%) | SPL 95% CI | seeds | episodes | paper SR / SPL | SR − paper |\n"
      "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (size_t ri = 0; ri < opt.rows.size(); ++ri) {
    const TableRowSpec& row = opt.rows[ri];
    if (row.files.empty()) return Status::InvalidArgument("zsnav table: row " + row.label + ": no file");
    std::vector<EvalFile> files;
    for (const std::string& p : row.files) {
      auto f = ReadEval(p);
      if (!f.ok()) return f.status();
      if (!files.empty() && f.value().kind != files[0].kind)
        return Status::DataError(p + ": other episodes than " + row.files[0] + " (a table compares the same episodes)");
      files.push_back(f.take());
    }
    // Units of the spread: the files (training seeds), or one file's seeds.
    const bool by_file = files.size() > 1;
    for (int bucket : opt.buckets)
    for (int k = 0; k < 4; ++k) {
      const std::string kind = kKinds[k];
      std::vector<size_t> idx;
      for (size_t i = 0; i < files[0].kind.size(); ++i)
        if ((kind == "all" || files[0].kind[i] == kind) && files[0].lstar[i] >= bucket) idx.push_back(i);
      if (idx.empty()) continue;
      // The rows' value over a list of episode indices, per unit.
      auto units = [&](const std::vector<size_t>& ep, bool spl) {
        std::vector<double> u;
        for (const EvalFile& f : files) {
          std::vector<double> per_seed;
          for (const auto& seed : spl ? f.spl : f.success) {
            double s = 0;
            for (size_t i : ep) s += seed[i];
            per_seed.push_back(100.0 * s / double(ep.size()));
          }
          if (by_file) {
            u.push_back(Mean(per_seed));
          } else {
            u.insert(u.end(), per_seed.begin(), per_seed.end());
          }
        }
        return u;
      };
      const std::vector<double> sr = units(idx, false), spl = units(idx, true);
      pipeline::Rng rng(
          pipeline::SplitSeed(1, "table-bootstrap", (uint64_t(ri) << 16) | (uint64_t(bucket) << 8) | uint64_t(k)));
      std::vector<double> bsr, bspl;
      std::vector<size_t> pick(idx.size());
      for (int b = 0; b < opt.resamples; ++b) {
        for (auto& p : pick) p = idx[size_t(rng.Below(idx.size()))];
        bsr.push_back(Mean(units(pick, false))), bspl.push_back(Mean(units(pick, true)));
      }
      std::sort(bsr.begin(), bsr.end()), std::sort(bspl.begin(), bspl.end());
      const size_t lo = size_t(0.025 * double(opt.resamples)), hi = size_t(0.975 * double(opt.resamples)) - 1;
      const std::string bname = "L>=" + std::to_string(bucket);
      Json r = {{"label", row.label},          {"kind", kind},          {"bucket", bname},
                {"sr", Mean(sr)},              {"sr_std", Std(sr)},
                {"spl", Mean(spl)},            {"spl_std", Std(spl)},
                {"sr_ci95", {bsr[lo], bsr[hi]}}, {"spl_ci95", {bspl[lo], bspl[hi]}},
                {"seeds", int(sr.size())},     {"spread_over", by_file ? "training seeds" : "evaluation seeds"},
                {"episodes", int(idx.size())}, {"files", row.files}};
      const Json paper = PaperNumbers(opt.name, row.label, kind, bucket);
      if (!paper.is_null()) r["paper"] = paper;
      md += "| " + row.label + " | " + kind + " | " + bname + " | " + Fmt(Mean(sr)) + " ± " + Fmt(Std(sr)) + " | [" + Fmt(bsr[lo]) +
            ", " + Fmt(bsr[hi]) + "] | " + Fmt(Mean(spl)) + " ± " + Fmt(Std(spl)) + " | [" + Fmt(bspl[lo]) + ", " +
            Fmt(bspl[hi]) + "] | " + std::to_string(sr.size()) + " | " + std::to_string(idx.size()) + " | " +
            (paper.is_null() ? std::string("–")
                             : Fmt(paper["sr"].get<double>()) + " / " + Fmt(paper["spl"].get<double>())) +
            " | " + (paper.is_null() ? std::string("–") : Fmt(Mean(sr) - paper["sr"].get<double>())) + " |\n";
      out["rows"].push_back(r);
    }
  }
  if (!opt.curves.empty()) {
    Panel p{opt.name + ": training success rate of every row and seed (window means)", "environment steps",
            "success rate (%)", {}};
    for (size_t ri = 0; ri < opt.rows.size(); ++ri)
      for (size_t k = 0; k < opt.rows[ri].files.size(); ++k) {
        const TableRowSpec& row = opt.rows[ri];
        auto f = ReadEval(row.files[k]);
        if (!f.ok() || f.value().checkpoint.empty()) continue;
        std::string run = f.value().checkpoint;  // the run's curves are beside CKPT, not CKPT.best.h5
        const std::string best = ".best.h5";
        if (run.size() > best.size() && run.compare(run.size() - best.size(), best.size(), best) == 0)
          run.resize(run.size() - best.size());
        auto rows = ReadCurves(run + ".curves.csv");
        if (!rows.ok()) continue;  // a run without curves (an imported checkpoint) is left out
        Series s{row.label + (row.files.size() > 1 ? " s" + std::to_string(k + 1) : ""), {}, {}, int(ri), int(k)};
        for (const CurveRow& r : rows.value()) s.x.push_back(double(r.step)), s.y.push_back(r.success);
        p.series.push_back(std::move(s));
      }
    ZSNAV_RETURN_IF_ERROR(WritePanels(opt.curves, {p}, 1100, 520));
    out["curves"] = opt.curves;
  }
  if (!opt.out.empty()) {
    ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(opt.out + ".json", out.dump(2) + "\n"));
    ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(opt.out + ".md", "# " + opt.name + "\n\n" + md));
  }
  if (markdown) *markdown = md;
  return out;
}

}  // namespace zsnav::stages
