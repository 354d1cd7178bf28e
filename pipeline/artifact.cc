#include "pipeline/artifact.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <filesystem>

#include "pipeline/hash.h"
#include "pipeline/json_config.h"

namespace zsnav::pipeline {

bool MakeDirs(const std::string& path) {
  if (path.empty()) return true;
  std::string cur;
  for (size_t i = 0; i <= path.size(); ++i) {
    if (i == path.size() || path[i] == '/') {
      if (!cur.empty() && mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST) return false;
    }
    if (i < path.size()) cur += path[i];
  }
  return true;
}

bool FileExists(const std::string& path) { return access(path.c_str(), F_OK) == 0; }

Status ReplaceDir(const std::string& partial, const std::string& final_dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const std::string old = final_dir + ".old";
  fs::remove_all(old, ec);
  if (fs::exists(final_dir) && (fs::rename(final_dir, old, ec), ec))
    return Status::IoError("ReplaceDir(): cannot move '" + final_dir + "' aside: " + ec.message());
  if (fs::rename(partial, final_dir, ec), ec) {
    std::error_code back;
    if (fs::exists(old)) fs::rename(old, final_dir, back);  // put the earlier one back
    return Status::IoError("ReplaceDir(): cannot rename '" + partial + "' to '" + final_dir + "': " + ec.message());
  }
  fs::remove_all(old, ec);
  return Status::Ok();
}

std::string Provenance::Fingerprint() const {
  Json in = Json::object();
  for (const auto& [k, v] : inputs) in[k] = v;
  std::string all = stage + "\n" + std::to_string(schema_version) + "\n" + config_json + "\n" + in.dump();
  return HashHex(Fnv1a(all));
}

StatusOr<ArtifactInfo> CheckArtifact(const std::string& path, const std::string& stage, int64_t schema_version) {
  auto f = H5File::Open(path);
  if (!f.ok()) return f.status();
  const H5File& h = f.value();
  auto complete = h.GetAttrInt("/", "zsnav_complete");
  if (!complete.ok() || complete.value() != 1)
    return Status::DataError(path + ": artifact is incomplete (no zsnav_complete = 1). Hint: re-run stage '" + stage +
                             "'.");
  ArtifactInfo info;
  auto st = h.GetAttrString("/", "zsnav_stage");
  if (!st.ok()) return st.status();
  info.stage = st.value();
  if (info.stage != stage)
    return Status::DataError(path + ": zsnav_stage: expected '" + stage + "', got '" + info.stage + "'");
  auto ver = h.GetAttrInt("/", "zsnav_schema_version");
  if (!ver.ok()) return ver.status();
  info.schema_version = ver.value();
  if (info.schema_version != schema_version)
    return Status::DataError(path + ": zsnav_schema_version: expected " + std::to_string(schema_version) + ", got " +
                             std::to_string(info.schema_version) + ". Hint: re-run stage '" + stage +
                             "' with --force.");
  auto fp = h.GetAttrString("/", "zsnav_fingerprint");
  if (!fp.ok()) return fp.status();
  info.fingerprint = fp.value();
  auto cfg = h.GetAttrString("/", "zsnav_config");
  if (cfg.ok()) info.config_json = cfg.value();
  return info;
}

bool IsUpToDate(const std::string& path, const Provenance& p) {
  if (!FileExists(path)) return false;
  auto info = CheckArtifact(path, p.stage, p.schema_version);
  return info.ok() && info.value().fingerprint == p.Fingerprint();
}

ArtifactWriter::~ArtifactWriter() {
  if (!committed_ && !partial_.empty()) {
    file_.Close();
    std::remove(partial_.c_str());
  }
}

Status ArtifactWriter::Open(const std::string& path, const Provenance& p) {
  path_ = path;
  partial_ = path + ".partial";
  size_t slash = path.rfind('/');
  if (slash != std::string::npos && !MakeDirs(path.substr(0, slash)))
    return Status::IoError("ArtifactWriter::Open(): cannot create folder for '" + path + "'");
  auto f = H5File::Create(partial_);
  if (!f.ok()) return f.status();
  file_ = std::move(f.value());
  Json in = Json::object();
  for (const auto& [k, v] : p.inputs) in[k] = v;
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_stage", p.stage));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_schema_version", p.schema_version));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_version", std::string(kZsnavVersion)));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_config", p.config_json));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_config_hash", HashHex(Fnv1a(p.config_json))));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_inputs", in.dump()));
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_fingerprint", p.Fingerprint()));
  return Status::Ok();
}

Status ArtifactWriter::Commit() {
  ZSNAV_RETURN_IF_ERROR(file_.SetAttr("/", "zsnav_complete", int64_t{1}));
  ZSNAV_RETURN_IF_ERROR(file_.Close());
  if (std::rename(partial_.c_str(), path_.c_str()) != 0)
    return Status::IoError("ArtifactWriter::Commit(): cannot rename '" + partial_ + "' to '" + path_ + "'");
  committed_ = true;
  return Status::Ok();
}

}  // namespace zsnav::pipeline
