#include "pipeline/progress.h"

#include <cstdio>

namespace zsnav::pipeline {

std::string FormatDuration(double s) {
  char buf[32];
  if (s < 60)
    std::snprintf(buf, sizeof(buf), "%.1fs", s);
  else if (s < 3600)
    std::snprintf(buf, sizeof(buf), "%dm%02ds", int(s) / 60, int(s) % 60);
  else
    std::snprintf(buf, sizeof(buf), "%dh%02dm", int(s) / 3600, (int(s) % 3600) / 60);
  return buf;
}

StderrProgress::StderrProgress(std::string tag, std::string unit, double interval_s)
    : tag_(std::move(tag)),
      unit_(std::move(unit)),
      interval_s_(interval_s),
      start_(std::chrono::steady_clock::now()),
      last_(start_) {}

double StderrProgress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void StderrProgress::Update(int64_t done, int64_t total) {
  auto now = std::chrono::steady_clock::now();
  if (std::chrono::duration<double>(now - last_).count() < interval_s_ && done < total) return;
  if (done >= total && !printed_ && elapsed_s() < interval_s_) return;  // fast: summary only
  last_ = now;
  printed_ = true;
  double el = elapsed_s();
  double rate = el > 0 ? done / el : 0;
  double eta = rate > 0 ? (total - done) / rate : 0;
  std::fprintf(stderr, "[%s] %lld/%lld %s (%.1f%%) %.1f/s eta %s\n", tag_.c_str(), (long long)done, (long long)total,
               unit_.c_str(), total ? 100.0 * done / total : 100.0, rate, FormatDuration(eta).c_str());
}

void StderrProgress::Finish(const std::string& summary) {
  std::fprintf(stderr, "[%s] done: %s in %s\n", tag_.c_str(), summary.c_str(), FormatDuration(elapsed_s()).c_str());
}

}  // namespace zsnav::pipeline
