// Progress reporting. Stages never print: they call Update(done, total).
// StderrProgress writes at most one line per `interval_s` seconds:
//   [render] 120/1000 scenes (12.0%) 3.4/s eta 4m18s
// and a summary line on Finish(). Tests pass a SilentProgress.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace zsnav::pipeline {

class Progress {
 public:
  virtual ~Progress() = default;
  virtual void Update(int64_t done, int64_t total) = 0;
  virtual void Finish(const std::string& summary) = 0;
};

class SilentProgress : public Progress {
 public:
  void Update(int64_t, int64_t) override {}
  void Finish(const std::string&) override {}
};

class StderrProgress : public Progress {
 public:
  StderrProgress(std::string tag, std::string unit, double interval_s = 2.0);
  void Update(int64_t done, int64_t total) override;
  void Finish(const std::string& summary) override;
  double elapsed_s() const;

 private:
  std::string tag_, unit_;
  double interval_s_;
  std::chrono::steady_clock::time_point start_, last_;
  bool printed_ = false;
};

// "4m18s", "1h02m", "12.3s".
std::string FormatDuration(double seconds);

}  // namespace zsnav::pipeline
