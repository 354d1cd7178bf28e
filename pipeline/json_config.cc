#include "pipeline/json_config.h"

#include <cstdio>
#include <fstream>
#include <sstream>

namespace zsnav::pipeline {

namespace {
// A JSON value for a message: at most 60 characters.
std::string Short(const std::string& s) { return s.size() <= 60 ? s : s.substr(0, 57) + "..."; }
}  // namespace

const char* JsonTypeName(const Json& j) {
  if (j.is_null()) return "null";
  if (j.is_boolean()) return "boolean";
  if (j.is_number_integer()) return "integer";
  if (j.is_number()) return "number";
  if (j.is_string()) return "string";
  if (j.is_array()) return "array";
  return "object";
}

JsonFields::JsonFields(const Json& j, std::string where) : j_(j), where_(std::move(where)) {
  if (!j_.is_object())
    first_error_ = Status::InvalidArgument(where_ + ": expected a JSON object, got " + JsonTypeName(j_));
}

const Json* JsonFields::Take(const char* key, bool (*ok)(const Json&), const char* expected) {
  if (!j_.is_object()) return nullptr;
  used_.insert(key);
  auto it = j_.find(key);
  if (it == j_.end()) return nullptr;
  if (!ok(*it)) {
    if (first_error_.ok())
      first_error_ = Status::InvalidArgument(where_ + ": field '" + key + "': expected " + expected + ", got " +
                                             JsonTypeName(*it) + " " + Short(it->dump()));
    return nullptr;
  }
  return &*it;
}

namespace {
bool IsInt(const Json& j) { return j.is_number_integer(); }
bool IsUInt(const Json& j) { return j.is_number_unsigned() || (j.is_number_integer() && j.get<int64_t>() >= 0); }
bool IsNum(const Json& j) { return j.is_number(); }
bool IsBool(const Json& j) { return j.is_boolean(); }
bool IsStr(const Json& j) { return j.is_string(); }
bool IsIntArray(const Json& j) {
  if (!j.is_array()) return false;
  for (const auto& e : j)
    if (!e.is_number_integer()) return false;
  return true;
}
bool IsStrArray(const Json& j) {
  if (!j.is_array()) return false;
  for (const auto& e : j)
    if (!e.is_string()) return false;
  return true;
}
bool IsObj(const Json& j) { return j.is_object(); }
}  // namespace

void JsonFields::Get(const char* key, int* out) {
  if (auto* v = Take(key, IsInt, "an integer")) *out = v->get<int>();
}
void JsonFields::Get(const char* key, int64_t* out) {
  if (auto* v = Take(key, IsInt, "an integer")) *out = v->get<int64_t>();
}
void JsonFields::Get(const char* key, uint64_t* out) {
  if (auto* v = Take(key, IsUInt, "a non-negative integer")) *out = v->get<uint64_t>();
}
void JsonFields::Get(const char* key, double* out) {
  if (auto* v = Take(key, IsNum, "a number")) *out = v->get<double>();
}
void JsonFields::Get(const char* key, float* out) {
  if (auto* v = Take(key, IsNum, "a number")) *out = v->get<float>();
}
void JsonFields::Get(const char* key, bool* out) {
  if (auto* v = Take(key, IsBool, "a boolean")) *out = v->get<bool>();
}
void JsonFields::Get(const char* key, std::string* out) {
  if (auto* v = Take(key, IsStr, "a string")) *out = v->get<std::string>();
}
void JsonFields::Get(const char* key, std::vector<int>* out) {
  if (auto* v = Take(key, IsIntArray, "an array of integers")) *out = v->get<std::vector<int>>();
}
void JsonFields::Get(const char* key, std::vector<std::string>* out) {
  if (auto* v = Take(key, IsStrArray, "an array of strings")) *out = v->get<std::vector<std::string>>();
}
const Json* JsonFields::Sub(const char* key) { return Take(key, IsObj, "an object"); }

Status JsonFields::Finish() const {
  if (!first_error_.ok()) return first_error_;
  std::string unknown;
  for (auto it = j_.begin(); it != j_.end(); ++it)
    if (!used_.count(it.key())) unknown += (unknown.empty() ? "'" : ", '") + it.key() + "'";
  if (!unknown.empty()) {
    std::string known;
    for (const auto& k : used_) known += (known.empty() ? "" : ", ") + k;
    return Status::InvalidArgument(where_ + ": unknown key " + unknown + "; expected one of: " + known);
  }
  return Status::Ok();
}

StatusOr<Json> ReadJsonFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound("ReadJsonFile(): cannot open '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  Json j = Json::parse(ss.str(), nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) {
    // Re-parse with exceptions to get the position for the message.
    try {
      Json again = Json::parse(ss.str());
      (void)again;
    } catch (const std::exception& e) {
      return Status::DataError(path + ": not valid JSON (" + e.what() + ")");
    }
    return Status::DataError(path + ": not valid JSON");
  }
  return j;
}

Status WriteFileAtomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".partial";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Status::IoError("WriteFileAtomic(): cannot create '" + tmp + "'");
    out << text;
    if (!out) return Status::IoError("WriteFileAtomic(): write failed for '" + tmp + "'");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    return Status::IoError("WriteFileAtomic(): cannot rename '" + tmp + "' to '" + path + "'");
  return Status::Ok();
}

}  // namespace zsnav::pipeline
