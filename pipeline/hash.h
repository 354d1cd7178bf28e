// Content fingerprints: 64-bit FNV-1a, printed as 16 hex digits. Used for
// config hashes and artifact fingerprints (not for security).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace zsnav::pipeline {

constexpr uint64_t kFnvOffset = 14695981039346656037ULL;

uint64_t Fnv1a(const void* data, size_t n, uint64_t h = kFnvOffset);
inline uint64_t Fnv1a(std::string_view s, uint64_t h = kFnvOffset) { return Fnv1a(s.data(), s.size(), h); }
std::string HashHex(uint64_t h);
// Hash of a whole file's bytes; 0 and a false return when it cannot be read.
bool HashFile(const std::string& path, uint64_t* out);

}  // namespace zsnav::pipeline
