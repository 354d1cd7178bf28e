// Status: the result of anything that can fail because of its input or its
// environment (class 2 in check.h). Messages follow the house form:
//   "Function(): what is wrong; expected X, got Y. Hint: ..."
#pragma once

#include <string>
#include <utility>

namespace zsnav::pipeline {

class Status {
 public:
  enum class Code { kOk = 0, kInvalidArgument, kDataError, kNotFound, kIoError, kEnvironment, kInternal };

  Status() = default;
  static Status Ok() { return Status(); }
  static Status InvalidArgument(std::string m) { return Status(Code::kInvalidArgument, std::move(m)); }
  static Status DataError(std::string m) { return Status(Code::kDataError, std::move(m)); }
  static Status NotFound(std::string m) { return Status(Code::kNotFound, std::move(m)); }
  static Status IoError(std::string m) { return Status(Code::kIoError, std::move(m)); }
  static Status Environment(std::string m) { return Status(Code::kEnvironment, std::move(m)); }
  static Status Internal(std::string m) { return Status(Code::kInternal, std::move(m)); }

  bool ok() const { return code_ == Code::kOk; }
  Code code() const { return code_; }
  const std::string& message() const { return message_; }
  // "DataError: <message>".
  std::string ToString() const;
  // Prefixes the message with context ("while reading x.h5: ...").
  Status WithContext(const std::string& context) const;

 private:
  Status(Code c, std::string m) : code_(c), message_(std::move(m)) {}
  Code code_ = Code::kOk;
  std::string message_;
};

// Value-or-Status.
template <typename T>
class StatusOr {
 public:
  StatusOr(Status s) : status_(std::move(s)) {}  // NOLINT: implicit by design
  StatusOr(T v) : value_(std::move(v)) {}        // NOLINT
  bool ok() const { return status_.ok(); }
  const Status& status() const { return status_; }
  T& value() { return value_; }
  const T& value() const { return value_; }
  T&& take() { return std::move(value_); }

 private:
  Status status_;
  T value_{};
};

}  // namespace zsnav::pipeline

#define ZSNAV_RETURN_IF_ERROR(expr)        \
  do {                                     \
    ::zsnav::pipeline::Status _s = (expr); \
    if (!_s.ok()) return _s;               \
  } while (0)
