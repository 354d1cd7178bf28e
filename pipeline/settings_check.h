// What every settings struct does with a --config file and in Validate():
// merge a JSON file's overrides (its MergeJson rejects unknown keys), and
// check ranges with messages that name the field, the value and the range.
#pragma once

#include <cstdio>
#include <string>
#include <type_traits>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::pipeline {

// Applies the overrides of the JSON file at `path` through
// settings->MergeJson(json, path); an empty path changes nothing.
template <typename S>
Status MergeJsonFile(S* settings, const std::string& path) {
  if (path.empty()) return Status::Ok();
  auto j = ReadJsonFile(path);
  if (!j.ok()) return j.status();
  return settings->MergeJson(j.value(), path);
}

// Validate()'s checks; the first failure is kept in *error.
struct RangeCheck {
  std::string* error;
  bool ok = true;
  // lo <= v <= hi: "field: expected lo..hi, got v".
  template <typename T>
  void Range(const char* field, T v, T lo, T hi) {
    if (ok && !(v >= lo && v <= hi))
      Fail(std::string(field) + ": expected " + Num(lo) + ".." + Num(hi) + ", got " + Num(v));
  }
  // lo < v <= hi (a rate or a fraction that must not be 0).
  void Open(const char* field, double v, double lo, double hi) {
    if (ok && !(v > lo && v <= hi))
      Fail(std::string(field) + ": expected in (" + Num(lo) + ", " + Num(hi) + "], got " + Num(v));
  }
  void Fail(const std::string& m) {
    ok = false;
    *error = m;
  }
  template <typename T>
  static std::string Num(T v) {
    if constexpr (std::is_integral_v<T>) {
      return std::to_string(v);
    } else {
      char b[32];
      std::snprintf(b, sizeof(b), "%g", double(v));
      return b;
    }
  }
};

}  // namespace zsnav::pipeline
