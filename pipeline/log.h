// One logger with a subsystem tag; the level comes from ZSNAV_LOG, e.g.
// ZSNAV_LOG=debug or ZSNAV_LOG=render=debug,world=warning. Default: info.
#pragma once

#include <sstream>
#include <string>

namespace zsnav::pipeline {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

bool LogEnabled(const char* subsystem, LogLevel level);

class LogLine {
 public:
  LogLine(const char* subsystem, LogLevel level) : subsystem_(subsystem), level_(level) {}
  ~LogLine();
  std::ostream& stream() { return s_; }

 private:
  const char* subsystem_;
  LogLevel level_;
  std::ostringstream s_;
};

}  // namespace zsnav::pipeline

#define ZSNAV_LOG_AT(sub, lvl)                                               \
  if (!::zsnav::pipeline::LogEnabled(sub, ::zsnav::pipeline::LogLevel::lvl)) \
    ;                                                                        \
  else                                                                       \
    ::zsnav::pipeline::LogLine(sub, ::zsnav::pipeline::LogLevel::lvl).stream()
#define ZSNAV_LOG_INFO(sub) ZSNAV_LOG_AT(sub, kInfo)
#define ZSNAV_LOG_WARNING(sub) ZSNAV_LOG_AT(sub, kWarning)
#define ZSNAV_LOG_DEBUG(sub) ZSNAV_LOG_AT(sub, kDebug)
