// Error classes in zsnav (after habitat-sim's Check.h):
//
//  1. Programmer error (broken invariant, shape mismatch between our own
//     modules): ZSNAV_CHECK(cond) << "msg"; prints file:line and aborts.
//     Always on. ZSNAV_DCHECK is compiled out in release builds (hot loops).
//  2. Bad input or environment (malformed file, invalid config, OSMesa
//     failure): return a Status (status.h). Never abort, never exit().
//  3. Suspicious but usable data: ZSNAV_LOG(WARNING), counted in summaries.
#pragma once

#include <cstdlib>
#include <iostream>
#include <sstream>

namespace zsnav::pipeline {

// Collects the message of a failed check and aborts in its destructor.
class CheckFailure {
 public:
  CheckFailure(const char* file, int line, const char* func, const char* cond) {
    stream_ << file << ":" << line << " " << func << "(): check failed: " << cond << " ";
  }
  [[noreturn]] ~CheckFailure() {
    std::cerr << stream_.str() << std::endl;
    std::abort();
  }
  std::ostream& stream() { return stream_; }

 private:
  std::ostringstream stream_;
};

// Turns `CheckFailure(...).stream() << x` into a void expression.
struct CheckVoidify {
  void operator&(std::ostream&) {}
};

}  // namespace zsnav::pipeline

#define ZSNAV_CHECK(cond)                      \
  (cond) ? (void)0                             \
         : ::zsnav::pipeline::CheckVoidify() & \
               ::zsnav::pipeline::CheckFailure(__FILE__, __LINE__, __func__, #cond).stream()

#define ZSNAV_CHECK_OP(a, op, b) ZSNAV_CHECK((a)op(b)) << "(" << (a) << " vs " << (b) << ") "
#define ZSNAV_CHECK_EQ(a, b) ZSNAV_CHECK_OP(a, ==, b)
#define ZSNAV_CHECK_NE(a, b) ZSNAV_CHECK_OP(a, !=, b)
#define ZSNAV_CHECK_LT(a, b) ZSNAV_CHECK_OP(a, <, b)
#define ZSNAV_CHECK_LE(a, b) ZSNAV_CHECK_OP(a, <=, b)
#define ZSNAV_CHECK_GT(a, b) ZSNAV_CHECK_OP(a, >, b)
#define ZSNAV_CHECK_GE(a, b) ZSNAV_CHECK_OP(a, >=, b)

#ifdef NDEBUG
#define ZSNAV_DCHECK(cond) \
  while (false) ZSNAV_CHECK(cond)
#else
#define ZSNAV_DCHECK(cond) ZSNAV_CHECK(cond)
#endif
