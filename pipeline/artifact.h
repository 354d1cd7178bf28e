// Artifacts: the one output of a stage run, an HDF5 file with provenance.
//
// Every artifact carries root attributes
//   zsnav_stage, zsnav_schema_version, zsnav_version, zsnav_config (JSON),
//   zsnav_config_hash, zsnav_inputs (JSON: input name -> fingerprint),
//   zsnav_fingerprint (hash of all the above), and zsnav_complete = 1,
// the last written last (llm.c's DONE marker). It is written under
// `<path>.partial` and renamed on Commit(), so a final name never holds a
// half-written file. A stage whose output exists, is complete and carries
// the expected fingerprint is up to date and is skipped.
#pragma once

#include <map>
#include <string>

#include "pipeline/h5.h"
#include "pipeline/status.h"

namespace zsnav::pipeline {

constexpr const char* kZsnavVersion = "0.1.0";

struct Provenance {
  std::string stage;
  int64_t schema_version = 1;
  std::string config_json;                    // canonical (sorted keys) JSON
  std::map<std::string, std::string> inputs;  // input name -> its fingerprint
  // Hash of stage, schema, config and inputs: what an up-to-date output carries.
  std::string Fingerprint() const;
};

// What a complete artifact says about itself.
struct ArtifactInfo {
  std::string stage;
  int64_t schema_version = 0;
  std::string fingerprint;
  std::string config_json;
};

// Reads and checks an artifact: exists, is HDF5, complete, of `stage` and
// `schema_version`. Errors name the file and what was expected and found.
StatusOr<ArtifactInfo> CheckArtifact(const std::string& path, const std::string& stage, int64_t schema_version);

// True when `path` is a complete artifact whose fingerprint is `p`'s.
bool IsUpToDate(const std::string& path, const Provenance& p);

// Writes an artifact under its .partial name; Commit() marks it complete and
// renames it. Destroyed without Commit(), it removes the partial file.
class ArtifactWriter {
 public:
  ArtifactWriter() = default;
  ~ArtifactWriter();
  ArtifactWriter(const ArtifactWriter&) = delete;
  ArtifactWriter& operator=(const ArtifactWriter&) = delete;

  // Creates `<path>.partial` (and parent folders) and writes provenance.
  Status Open(const std::string& path, const Provenance& p);
  H5File& file() { return file_; }
  // Writes zsnav_complete = 1, closes, renames to the final name.
  Status Commit();

 private:
  std::string path_, partial_;
  H5File file_;
  bool committed_ = false;
};

// Moves a finished folder `partial` to `final_dir`, replacing an earlier
// one only after the new one is in place (the old is renamed aside first,
// then removed). On error `partial` is left for the caller to remove.
Status ReplaceDir(const std::string& partial, const std::string& final_dir);

// mkdir -p; false on failure.
bool MakeDirs(const std::string& path);
bool FileExists(const std::string& path);

}  // namespace zsnav::pipeline
