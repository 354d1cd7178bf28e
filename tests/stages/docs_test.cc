// The manual against the code: the schema versions docs/formats.md states
// are the constants the stages write, every artifact is in its table, and
// the README stays a manual (at most 250 lines).
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <regex>
#include <sstream>

#include "stages/nav/run_files.h"
#include "stages/perception/perception_common.h"
#include "stages/pretrain/crops_stage.h"
#include "stages/pretrain/tfg_stage.h"
#include "stages/pretrain/uoi_buffers_stage.h"
#include "stages/pretrain/uoi_stage.h"
#include "stages/world/world_stages.h"
#include "test_paths.h"

namespace zsnav::stages {
namespace {

std::string ReadText(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(Docs, FormatsStateTheSchemaVersionsTheCodeWrites) {
  const std::string text = ReadText(std::string(ZSNAV_SOURCE_DIR) + "/docs/formats.md");
  // Rows "| artifact | stage | version | `kConstant` |".
  std::map<std::string, int64_t> stated;
  const std::regex row(R"(\|[^|\n]*\|[^|\n]*\|\s*(\d+)\s*\|\s*`(k[A-Za-z]+Schema)`\s*\|)");
  for (std::sregex_iterator it(text.begin(), text.end(), row), end; it != end; ++it)
    stated[(*it)[2]] = std::stoll((*it)[1]);
  const std::map<std::string, int64_t> code = {
      {"kScenesSchema", kScenesSchema},     {"kFramesSchema", kFramesSchema},
      {"kGraphSchema", kGraphSchema},       {"kEpisodesSchema", kEpisodesSchema},
      {"kBackboneSchema", kBackboneSchema}, {"kFeaturesSchema", kFeaturesSchema},
      {"kDetectorSchema", kDetectorSchema}, {"kBuffersSchema", kBuffersSchema},
      {"kCropsSchema", kCropsSchema},       {"kNavCheckpointSchema", kNavCheckpointSchema},
      {"kTfgSchema", kTfgSchema},           {"kTfgImagesSchema", kTfgImagesSchema},
      {"kUoiSchema", kUoiSchema},           {"kUoiBuffersSchema", kUoiBuffersSchema}};
  EXPECT_EQ(stated, code) << "docs/formats.md's schema table and the code's constants differ";
}

TEST(Docs, TheReadmeIsAManual) {
  const std::string text = ReadText(std::string(ZSNAV_SOURCE_DIR) + "/README.md");
  int lines = 0;
  for (char c : text) lines += c == '\n';
  EXPECT_LE(lines, 250);
  for (const char* doc : {"docs/formats.md", "docs/perception.md", "docs/navigation.md", "docs/benchmarks.md"})
    EXPECT_NE(text.find(doc), std::string::npos) << "the README links " << doc;
}

}  // namespace
}  // namespace zsnav::stages
