// Strict reading of typed configs from JSON: every field read by name with
// its expected type, and any key left over is an error (no silent ignores).
//
//   JsonFields f(json, "world.json");
//   f.Get("seed", &cfg.seed);
//   f.Get("image_width", &cfg.image_width);
//   ZSNAV_RETURN_IF_ERROR(f.Finish());
//
// A missing key keeps the member's default. Errors name the source, the
// field, what was expected and what was found.
#pragma once

#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace zsnav::pipeline {

using Json = nlohmann::json;

class JsonFields {
 public:
  // `where` names the source in messages (a file name or "--config").
  JsonFields(const Json& j, std::string where);

  void Get(const char* key, int* out);
  void Get(const char* key, int64_t* out);
  void Get(const char* key, uint64_t* out);
  void Get(const char* key, double* out);
  void Get(const char* key, float* out);
  void Get(const char* key, bool* out);
  void Get(const char* key, std::string* out);
  void Get(const char* key, std::vector<int>* out);
  void Get(const char* key, std::vector<std::string>* out);
  // The raw sub-object (for nested configs); nullptr when absent.
  const Json* Sub(const char* key);
  // Marks a key as known without reading it (checked by the caller).
  void Allow(const char* key) { used_.insert(key); }

  // First type error, else an error naming every unknown key, else Ok.
  Status Finish() const;

 private:
  const Json* Take(const char* key, bool (*ok)(const Json&), const char* expected);
  const Json& j_;
  std::string where_;
  std::set<std::string> used_;
  Status first_error_;
};

// "number", "string", ... for error messages.
const char* JsonTypeName(const Json& j);

// Reads a whole JSON file; the error names the file and the parse position.
StatusOr<Json> ReadJsonFile(const std::string& path);
// Writes `text` to `path` atomically (path.partial, fsync-free rename).
Status WriteFileAtomic(const std::string& path, const std::string& text);

}  // namespace zsnav::pipeline
