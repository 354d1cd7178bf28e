#include "stages/eval/report.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <thread>

#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "pipeline/hash.h"
#include "pipeline/progress.h"
#include "stages/eval/draw.h"
#include "stages/nav/curves.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

namespace fs = std::filesystem;
using pipeline::Json;
using pipeline::Status;

std::string TimingsPath(const std::string& world) { return world + "/timings.json"; }

Status RecordStageTime(const std::string& world, const std::string& stage, double seconds, long made,
                       long up_to_date) {
  Json all = Json::object();
  if (pipeline::FileExists(TimingsPath(world))) {
    auto j = pipeline::ReadJsonFile(TimingsPath(world));
    if (j.ok() && j.value().is_object()) all = j.take();  // a damaged file is replaced, not fatal
  }
  const std::time_t now = std::time(nullptr);
  char when[32];
  std::strftime(when, sizeof(when), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  all[stage] = {{"seconds", seconds}, {"made", made}, {"up_to_date", up_to_date}, {"finished", when}};
  return pipeline::WriteFileAtomic(TimingsPath(world), all.dump(2) + "\n");
}

std::string ClaimVerdict(double ours, double paper, const double a_ci[2], const double b_ci[2]) {
  if (ours == 0 || (ours > 0) != (paper > 0)) return "does not hold";
  const bool apart = a_ci[0] > b_ci[1] || a_ci[1] < b_ci[0];
  return apart ? "holds" : "same sign, within the intervals";
}

namespace {

std::string Fmt(const char* f, double a) {
  char b[64];
  std::snprintf(b, sizeof(b), f, a);
  return b;
}

// A table's rows by label and kind (L ≥ 1).
struct Table {
  std::string name;
  Json json;
  const Json* Row(const std::string& label, const std::string& kind) const {
    for (const Json& r : json["rows"])
      if (r.value("label", "") == label && r.value("kind", "") == kind && r.value("bucket", "") == "L>=1") return &r;
    return nullptr;
  }
};

// One claim: SR of row a minus row b on a kind, ours beside the paper's.
Json Claim(const Table& t, const std::string& what, const std::string& a, const std::string& b,
           const std::string& kind) {
  const Json *ra = t.Row(a, kind), *rb = t.Row(b, kind);
  if (!ra || !rb) return nullptr;
  const double ours = (*ra)["sr"].get<double>() - (*rb)["sr"].get<double>();
  Json c = {{"table", t.name}, {"claim", what}, {"kind", kind}, {"a", a}, {"b", b}, {"ours", ours}};
  const bool paper = ra->contains("paper") && rb->contains("paper") && (*ra)["paper"].is_object() &&
                     (*rb)["paper"].is_object();
  const double pd = paper ? (*ra)["paper"]["sr"].get<double>() - (*rb)["paper"]["sr"].get<double>() : 0.0;
  if (paper) c["paper"] = pd;
  const double aci[2] = {(*ra)["sr_ci95"][0].get<double>(), (*ra)["sr_ci95"][1].get<double>()};
  const double bci[2] = {(*rb)["sr_ci95"][0].get<double>(), (*rb)["sr_ci95"][1].get<double>()};
  c["verdict"] = paper ? ClaimVerdict(ours, pd, aci, bci) : "no paper number";
  return c;
}

std::vector<Json> Claims(const std::vector<Table>& tables) {
  std::vector<Json> out;
  auto add = [&](Json c) {
    if (!c.is_null()) out.push_back(std::move(c));
  };
  for (const Table& t : tables) {
    if (t.name == "table2" || t.name == "table3" || t.name == "demo") {
      for (const char* k : {"unknown", "unseen"}) add(Claim(t, "LWMCM − Baseline", "LWMCM", "Baseline", k));
      Json known = Claim(t, "known SR within 2 points of the Baseline", "LWMCM", "Baseline", "known");
      if (!known.is_null()) {
        known["verdict"] = std::fabs(known["ours"].get<double>()) <= 2 ? "holds" : "does not hold";
        add(known);
      }
    } else if (t.name == "table4") {
      const std::vector<std::string> order = {"Baseline", "+UOT", "+TFG+UOI", "+MCFM", "LWMCM"};
      for (size_t i = 1; i < order.size(); ++i)
        for (const char* k : {"unknown", "unseen"})
          add(Claim(t, "each module adds: " + order[i] + " over " + order[i - 1], order[i], order[i - 1], k));
    } else if (t.name == "table5") {
      for (const char* ab : {"No L_mcfm", "No L_cca", "MCFM no meta", "MOGL no meta"})
        add(Claim(t, std::string("LWMCM over ") + ab, "LWMCM", ab, "unseen"));
    } else if (t.name == "supp2") {
      for (const char* k : {"unknown", "unseen"})
        add(Claim(t, "the UOI's ground truth over the UOI", "LWMCM (UOI GT)", "LWMCM", k));
    }
  }
  return out;
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

Json Machine() {
  Json m = {{"cores", std::thread::hardware_concurrency()}};
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);)
    if (line.rfind("model name", 0) == 0) {
      m["cpu"] = line.substr(line.find(':') + 2);
      break;
    }
  std::ifstream mem("/proc/meminfo");
  for (std::string line; std::getline(mem, line);)
    if (line.rfind("MemTotal:", 0) == 0) {
      m["memory_gib"] = std::round(std::stod(line.substr(9)) / (1024.0 * 1024.0) * 10) / 10;
      break;
    }
  return m;
}

// Each world-level artifact, and each per-scene folder as one combined fingerprint.
Json Artifacts(const std::string& dir) {
  Json out = Json::array();
  auto describe = [](const std::string& path, Json* row) {
    auto f = pipeline::H5File::Open(path);
    if (!f.ok()) return false;
    for (const char* a : {"zsnav_stage", "zsnav_fingerprint", "zsnav_config_hash", "zsnav_version"})
      if (auto v = f.value().GetAttrString("/", a); v.ok()) (*row)[std::string(a).substr(6)] = v.value();
    return true;
  };
  for (const char* n : {"episodes.h5", "backbone.h5", "detector.h5", "crops.h5", "tfg.h5", "tfg_images.h5", "uoi.h5"}) {
    Json row = {{"artifact", n}};
    if (pipeline::FileExists(dir + "/" + n) && describe(dir + "/" + n, &row)) out.push_back(row);
  }
  for (const char* folder : {"scenes", "frames", "graph", "features", "buffers", "uoi_buffers", "uoi_buffers_gt"}) {
    if (!fs::is_directory(dir + "/" + folder)) continue;
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(dir + "/" + folder))
      if (e.path().extension() == ".h5") files.push_back(e.path().string());
    if (files.empty()) continue;
    std::sort(files.begin(), files.end());
    uint64_t h = pipeline::kFnvOffset;
    Json row = {{"artifact", std::string(folder) + "/ (" + std::to_string(files.size()) + " files)"}};
    for (const auto& p : files) {
      Json one;
      if (describe(p, &one)) h = pipeline::Fnv1a(one.value("fingerprint", "") + ";", h), row["stage"] = one["stage"];
    }
    row["fingerprint"] = pipeline::HashHex(h);
    out.push_back(row);
  }
  return out;
}

// Fig. 7 panels: episodes (L* ≥ 5) where the second agent succeeds and the
// first fails (unknown, then unseen targets) and one unseen target both
// miss; too few such episodes (weak runs): the first long ones of each kind.
std::vector<std::pair<int, std::string>> PickEpisodes(const Json& a, const Json& b, int n) {
  std::vector<std::pair<int, std::string>> out;
  auto ok = [](const Json& ep) { return ep["seeds"][0]["success"].get<bool>(); };
  const Json &ea = a["episodes"], &eb = b["episodes"];
  const size_t N = std::min(ea.size(), eb.size());
  auto pick = [&](const std::string& kind, const std::function<bool(bool, bool)>& want, const std::string& tag) {
    for (size_t i = 0; i < N && int(out.size()) < n; ++i) {
      bool taken = false;
      for (const auto& o : out) taken |= o.first == int(i);
      if (!taken && ea[i]["kind"] == kind && ea[i]["lstar"].get<int>() >= 5 && want(ok(ea[i]), ok(eb[i]))) {
        out.push_back({int(i), kind + "_" + tag});
        return;
      }
    }
  };
  pick("unknown", [](bool x, bool y) { return !x && y; }, "second_only");
  pick("unseen", [](bool x, bool y) { return !x && y; }, "second_only");
  pick("unseen", [](bool x, bool y) { return !x && !y; }, "both_fail");
  for (const char* kind : {"unseen", "unknown", "known"}) pick(kind, [](bool, bool) { return true; }, "any");
  return out;
}

}  // namespace

pipeline::StatusOr<Json> WriteReport(const ReportOptions& opt, std::string* markdown) {
  const std::string& dir = opt.world;
  auto cfg = LoadWorld(dir);
  if (!cfg.ok()) return cfg.status();
  const std::string out = opt.out.empty() ? dir + "/report" : opt.out;
  if (!pipeline::MakeDirs(out)) return Status::IoError("cannot create " + out);
  const std::string rel = fs::relative(fs::path(dir), fs::path(out)).string();  // links from the page to the world

  std::vector<Table> tables;
  for (const char* n : {"demo", "table2", "table3", "table4", "table5", "supp2", "supp3"}) {
    const std::string p = dir + "/tables/" + n + ".json";
    if (!pipeline::FileExists(p)) continue;
    auto j = pipeline::ReadJsonFile(p);
    if (!j.ok()) return j.status();
    if (!j.value().contains("rows") || !j.value()["rows"].is_array())
      return Status::DataError(p + ": rows: expected an array of table rows (zsnav table --out), found none");
    tables.push_back({n, j.take()});
  }
  const std::vector<Json> claims = Claims(tables);

  std::string md = "# zsnav report: " + dir + "\n\n";
  const std::time_t now = std::time(nullptr);
  char when[32];
  std::strftime(when, sizeof(when), "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  const data::WorldConfig& w = cfg.value();
  const Json machine = Machine();
  md += std::string("Written ") + when + " by zsnav " + pipeline::kZsnavVersion + " (`zsnav report`). World: family " +
        w.family + ", profile " + w.profile + ", seed " + std::to_string(w.seed) + "; " +
        std::to_string(w.train_scenes) + " / " + std::to_string(w.val_scenes) + " / " + std::to_string(w.test_scenes) +
        " train / val / test scenes per room type, " + std::to_string(w.episodes_per_room_type) +
        " val and test episodes per room type, frames " + std::to_string(w.image_width) + "×" +
        std::to_string(w.image_height) + ". Machine: " + machine.value("cpu", std::string("?")) + ", " +
        std::to_string(machine["cores"].get<int>()) + " cores, " + Fmt("%.1f", machine.value("memory_gib", 0.0)) +
        " GiB.\n\n";

  md += "## The paper's claims on this world\n\nSR differences in points, test split, L ≥ 1. \"holds\": the same "
        "sign as the paper's and the two rows' 95% bootstrap intervals apart; \"same sign, within the intervals\": "
        "the sign agrees but the episodes cannot tell the rows apart.\n\n";
  if (claims.empty()) {
    md += "No table yet: `make table2` (and table4, table5, supp2) write them.\n\n";
  } else {
    md += "| table | claim | kind | ours | paper | verdict |\n| --- | --- | --- | --- | --- | --- |\n";
    for (const Json& c : claims)
      md += "| " + c["table"].get<std::string>() + " | " + c["claim"].get<std::string>() + " | " +
            c["kind"].get<std::string>() + " | " + Fmt("%+.2f", c["ours"].get<double>()) + " | " +
            (c.contains("paper") ? Fmt("%+.2f", c["paper"].get<double>()) : "–") + " | " +
            c["verdict"].get<std::string>() + " |\n";
    md += "\n";
  }

  md += "## Tables\n\n";
  for (const Table& t : tables) {
    std::string text = ReadText(dir + "/tables/" + t.name + ".md");
    if (text.rfind("# ", 0) == 0) text = text.substr(text.find('\n') + 1);
    md += "### " + t.name + "\n" + text + "\n";
  }

  // Figures: those the tables and stages drew, then the trajectory panels.
  Json figures = Json::array();
  std::string video;
  auto figure = [&](const std::string& path, const std::string& caption) {
    if (!pipeline::FileExists(dir + "/" + path)) return;
    figures.push_back({{"path", path}, {"caption", caption}});
  };
  for (const Table& t : tables) figure("tables/" + t.name + "_curves.png", t.name + ": training success rate of every row and seed");
  figure("uoi_isr.png", "the UOI's identified success rate per epoch on val, unknown and unseen classes (uoi_isr.csv)");
  if (opt.trajectories.size() == 2) {
    auto a = pipeline::ReadJsonFile(opt.trajectories[0]);
    if (!a.ok()) return a.status();
    auto b = pipeline::ReadJsonFile(opt.trajectories[1]);
    if (!b.ok()) return b.status();
    const auto picked = PickEpisodes(a.value(), b.value(), opt.figures);
    for (const auto& [index, tag] : picked) {
      DrawOptions d;
      d.world = dir, d.trajectories = opt.trajectories, d.episode = index;
      d.out = out + "/fig7_" + tag + ".png";
      ZSNAV_RETURN_IF_ERROR(DrawEpisode(d));
      figures.push_back({{"path", fs::relative(fs::path(d.out), fs::path(dir)).string()},
                         {"caption", "Fig. 7: test episode " + std::to_string(index) + " (" + tag + "), " +
                                         a.value().value("agent", "") + " left, " + b.value().value("agent", "") +
                                         " right"}});
    }
    if (!picked.empty()) {  // the first one as a video of the second agent's run
      DrawOptions v;
      v.world = dir, v.trajectories = {opt.trajectories[1]}, v.episode = picked[0].first;
      v.video = out + "/episode_" + std::to_string(picked[0].first) + ".avi";
      ZSNAV_RETURN_IF_ERROR(DrawEpisode(v));
      video = fs::relative(fs::path(v.video), fs::path(dir)).string();
    }
  } else if (!opt.trajectories.empty()) {
    return Status::InvalidArgument("zsnav report: --trajectories: expected two files (the Baseline's, then "
                                   "LWMCM's), got " + std::to_string(opt.trajectories.size()));
  }
  md += "## Figures\n\n";
  if (fs::is_directory(dir + "/tfg"))
    md += "The TFG's generated images beside real val crops of each unlabeled class: `" + rel + "/tfg/*.png`.\n\n";
  for (const Json& f : figures)
    md += "![" + f["caption"].get<std::string>() + "](" + rel + "/" + f["path"].get<std::string>() + ")\n\n" +
          f["caption"].get<std::string>() + "\n\n";
  if (!video.empty())
    md += "The first of those episodes as a video of the second agent's run, its first-person view beside the map: [" +
          video + "](" + rel + "/" + video + ").\n\n";

  const Json artifacts = Artifacts(dir);
  md += "## Artifacts\n\n| artifact | stage | fingerprint | settings hash | zsnav |\n| --- | --- | --- | --- | --- |\n";
  for (const Json& a : artifacts)
    md += "| " + a["artifact"].get<std::string>() + " | " + a.value("stage", "") + " | " + a.value("fingerprint", "") +
          " | " + a.value("config_hash", "") + " | " + a.value("version", "") + " |\n";

  // Times: each stage's last run under make, then each training run.
  Json times = Json::array();
  if (pipeline::FileExists(TimingsPath(dir))) {
    auto t = pipeline::ReadJsonFile(TimingsPath(dir));
    if (t.ok() && t.value().is_object())
      for (const auto& [stage, v] : t.value().items())
        times.push_back({{"what", "stage " + stage}, {"seconds", v.value("seconds", 0.0)},
                         {"note", std::to_string(v.value("made", 0)) + " made, " + v.value("finished", "")}});
  }
  const std::string suffix = ".curves.csv";  // beside each run's checkpoint: its cumulative seconds
  std::vector<std::string> curves;
  for (const std::string& folder : {dir, dir + "/runs"})
    if (fs::is_directory(folder))
      for (const auto& e : fs::directory_iterator(folder)) {
        const std::string name = e.path().filename().string();
        if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
          curves.push_back(e.path().string());
      }
  std::sort(curves.begin(), curves.end());
  for (const auto& c : curves) {
    auto rows = ReadCurves(c);
    if (!rows.ok() || rows.value().empty()) continue;
    const std::string name = fs::path(c).filename().string();
    times.push_back({{"what", "train " + name.substr(0, name.size() - suffix.size())},
                     {"seconds", rows.value().back().seconds},
                     {"note", std::to_string(rows.value().back().step) + " steps"}});
  }
  md += "\n## Time\n\n";
  if (times.empty()) {
    md += "No stage or training time recorded yet.\n";
  } else {
    md += "| what | time | note |\n| --- | --- | --- |\n";
    for (const Json& t : times)
      md += "| " + t["what"].get<std::string>() + " | " + pipeline::FormatDuration(t["seconds"].get<double>()) + " | " +
            t["note"].get<std::string>() + " |\n";
  }

  Json j = {{"world", dir},      {"family", w.family},   {"profile", w.profile}, {"claims", claims},
            {"figures", figures}, {"artifacts", artifacts}, {"times", times},     {"machine", machine},
            {"video", video}};
  j["tables"] = Json::array();
  for (const Table& t : tables) j["tables"].push_back(t.name);
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(out + "/report.json", j.dump(2) + "\n"));
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(out + "/README.md", md));
  if (markdown) *markdown = md;
  return j;
}

}  // namespace zsnav::stages
