#include "pipeline/hash.h"

#include <cstdio>
#include <fstream>
#include <vector>

namespace zsnav::pipeline {

uint64_t Fnv1a(const void* data, size_t n, uint64_t h) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ULL;
  }
  return h;
}

std::string HashHex(uint64_t h) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

bool HashFile(const std::string& path, uint64_t* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  uint64_t h = kFnvOffset;
  std::vector<char> buf(1 << 16);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h = Fnv1a(buf.data(), static_cast<size_t>(in.gcount()), h);
  }
  *out = h;
  return true;
}

}  // namespace zsnav::pipeline
