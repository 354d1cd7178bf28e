#include "pipeline/log.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>

namespace zsnav::pipeline {

namespace {
LogLevel ParseLevel(const std::string& s) {
  if (s == "debug") return LogLevel::kDebug;
  if (s == "warning" || s == "warn") return LogLevel::kWarning;
  if (s == "error" || s == "quiet") return LogLevel::kError;
  return LogLevel::kInfo;
}

struct LogConfig {
  LogLevel global = LogLevel::kInfo;
  std::map<std::string, LogLevel> per;
  LogConfig() {
    const char* env = std::getenv("ZSNAV_LOG");
    if (!env) return;
    std::string s = env;
    size_t pos = 0;
    while (pos <= s.size()) {
      size_t end = s.find(',', pos);
      if (end == std::string::npos) end = s.size();
      std::string item = s.substr(pos, end - pos);
      size_t eq = item.find('=');
      if (eq == std::string::npos)
        global = ParseLevel(item);
      else
        per[item.substr(0, eq)] = ParseLevel(item.substr(eq + 1));
      pos = end + 1;
    }
  }
};

const LogConfig& Config() {
  static const LogConfig c;  // the logger is the one allowed singleton
  return c;
}
std::mutex& LogMutex() {
  static std::mutex m;
  return m;
}
}  // namespace

bool LogEnabled(const char* subsystem, LogLevel level) {
  const auto& c = Config();
  auto it = c.per.find(subsystem);
  return level >= (it == c.per.end() ? c.global : it->second);
}

LogLine::~LogLine() {
  static const char* names[] = {"debug", "info", "warning", "error"};
  std::lock_guard<std::mutex> lock(LogMutex());
  std::fprintf(stderr, "[%s] %s: %s\n", subsystem_, names[int(level_)], s_.str().c_str());
}

}  // namespace zsnav::pipeline
