#include "stages/nav/curves.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <sstream>

#include "pipeline/json_config.h"
#include "stages/nav/plot.h"

namespace zsnav::stages {

using pipeline::Status;

Status WriteCurves(const std::string& csv, const std::string& png, const std::vector<CurveRow>& rows) {
  std::string text = "step,episodes,reward,success_rate,episode_length,seconds,a3c_loss";
  if (!rows.empty())
    for (const auto& [name, v] : rows.back().extra) text += "," + name;
  text += "\n";
  char line[256];
  for (const auto& r : rows) {
    std::snprintf(line, sizeof(line), "%lld,%lld,%.6f,%.4f,%.4f,%.2f,%.6g", (long long)r.step, (long long)r.episodes,
                  r.reward, r.success, r.length, r.seconds, r.a3c_loss);
    text += line;
    for (const auto& [name, v] : r.extra) {
      std::snprintf(line, sizeof(line), ",%.6g", v);
      text += line;
    }
    text += "\n";
  }
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(csv, text));
  // One panel a figure against environment steps.
  std::vector<std::pair<std::string, std::function<double(const CurveRow&)>>> figs = {
      {"mean episode reward", [](const CurveRow& r) { return r.reward; }},
      {"success rate (%)", [](const CurveRow& r) { return r.success; }},
      {"episode length (steps)", [](const CurveRow& r) { return r.length; }},
      {"A3C loss", [](const CurveRow& r) { return r.a3c_loss; }}};
  if (!rows.empty())
    for (size_t k = 0; k < rows.back().extra.size(); ++k)
      figs.push_back({rows.back().extra[k].first,
                      [k](const CurveRow& r) { return k < r.extra.size() ? r.extra[k].second : 0.0; }});
  std::vector<Panel> panels;
  for (const auto& [name, f] : figs) {
    Series s{"this run", {}, {}};
    for (const auto& r : rows) s.x.push_back(double(r.step)), s.y.push_back(f(r));
    panels.push_back({name + " over training (window means)", "environment steps", name, {s}});
  }
  ZSNAV_RETURN_IF_ERROR(WritePanels(png, panels, 960, 260));
  return Status::Ok();
}

pipeline::StatusOr<std::vector<CurveRow>> ReadCurves(const std::string& csv) {
  std::ifstream in(csv);
  if (!in) return Status::NotFound(csv + ": cannot open");
  std::string line;
  std::getline(in, line);
  const std::string head = "step,episodes,reward,success_rate,episode_length,seconds,a3c_loss";
  // A run's curves from before the A3C loss was recorded: 6 columns.
  const bool legacy = line == "step,episodes,reward,success_rate,episode_length,seconds";
  if (!legacy && line.rfind(head, 0) != 0)
    return Status::DataError(csv + ": header: expected " + head + "[,...], got '" + line + "'");
  std::vector<std::string> names;  // the model's own columns, after the fixed ones
  if (!legacy) {
    std::stringstream hs(line.substr(head.size()));
    std::string name;
    while (std::getline(hs, name, ','))
      if (!name.empty()) names.push_back(name);
  }
  std::vector<CurveRow> rows;
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    std::vector<double> v;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {
      char* end = nullptr;
      v.push_back(std::strtod(cell.c_str(), &end));
      if (end == cell.c_str() || *end != '\0')
        return Status::DataError(csv + ":" + std::to_string(n) + ": '" + cell + "' is not a number");
    }
    const size_t want = legacy ? 6 : 7 + names.size();
    if (v.size() != want)
      return Status::DataError(csv + ":" + std::to_string(n) + ": expected " + std::to_string(want) +
                               " numbers, got " + std::to_string(v.size()));
    if (legacy) v.push_back(0.0);
    CurveRow r;
    r.step = int64_t(v[0]), r.episodes = int64_t(v[1]), r.reward = v[2], r.success = v[3], r.length = v[4];
    r.seconds = v[5], r.a3c_loss = v[6];
    for (size_t k = 0; k < names.size(); ++k) r.extra.emplace_back(names[k], v[7 + k]);
    rows.push_back(r);
  }
  return rows;
}

}  // namespace zsnav::stages
