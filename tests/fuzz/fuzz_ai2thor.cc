// libFuzzer target: the AI2-THOR offline import on hostile JSON. The
// template (ZSNAV_FUZZ_AI2THOR: a folder holding one scene folder exported
// by `zsnav export ai2thor`; make fuzz makes it) is copied, the input's first
// byte picks which of graph.json, grid.json, visible_object_map.json and
// metadata.json the rest of the input replaces, and the import must return
// a Status whatever the files say (never throw, crash or hang).
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "stages/formats/ai2thor.h"

namespace fs = std::filesystem;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const char* tmpl = std::getenv("ZSNAV_FUZZ_AI2THOR");
  if (!tmpl || !fs::is_directory(tmpl)) {
    std::fprintf(stderr, "ZSNAV_FUZZ_AI2THOR: expected a folder holding one exported scene folder\n");
    std::abort();
  }
  if (size == 0) return 0;
  static const std::string root = "/tmp/zsnav_fuzz_ai2thor_" + std::to_string(getpid());
  static const std::string scene = fs::directory_iterator(tmpl)->path().filename().string();
  std::error_code ec;
  fs::remove_all(root, ec);
  fs::create_directories(root, ec);
  fs::copy(tmpl, root + "/in", fs::copy_options::recursive, ec);
  static const char* files[] = {"graph.json", "grid.json", "visible_object_map.json", "metadata.json"};
  {
    std::ofstream out(root + "/in/" + scene + "/" + files[data[0] % 4], std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data + 1), std::streamsize(size - 1));
  }
  std::string not_recovered;
  (void)zsnav::stages::ImportAi2thor(root + "/in", root + "/world", &not_recovered);
  fs::remove_all(root, ec);
  return 0;
}
