// libFuzzer target: the HDF5 readers on hostile shapes, types and
// attributes. The input describes a valid HDF5 file: datasets named as the
// readers expect (a dictionary of every name they read), each of a drawn
// type and shape with the input's bytes as values (NaN, huge and negative
// ones included), and root attributes of drawn names, types and values.
// Every reader (graph, episodes, object and UOI buffers, frame statistics)
// must return a Status on it (never throw, crash or read out of bounds).
#include <unistd.h>

#include <cstring>
#include <string>
#include <vector>

#include "data/store/frames.h"
#include "data/store/nav_data.h"
#include "data/store/object_buffers.h"
#include "data/store/uoi_buffers.h"
#include "pipeline/h5.h"

using namespace zsnav;

namespace {

const char* kNames[] = {"/appearance", "/box", "/classes", "/cls", "/dist", "/distance", "/feature", "/ft", "/grid",
                        "/inst_bbox", "/inst_ids", "/inst_min_dist", "/inst_offsets", "/inst_pixels",
                        "/instance_class", "/instance_position", "/kinds", "/next", "/offsets", "/optimal_action",
                        "/pose", "/position", "/query", "/score", "/states", "/targets", "/visible15_instances",
                        "/visible15_offsets", "/visible_bbox", "/visible_distance", "/visible_instances",
                        "/visible_offsets", "/val", "/test", "/rgb", "/depth", "/instance"};
const char* kAttrs[] = {"agent_y", "present_threshold", "visibility_distance", "app_dim", "classes", "dim", "feature",
                        "image_height", "image_width", "large", "min_visible_pixels", "room_type", "split",
                        "cls_source", "object_ids", "scene", "scenes", "source_provenance"};

struct Stream {
  const uint8_t* p;
  size_t n;
  uint8_t Byte() { return n ? (--n, *p++) : 0; }
  template <typename T>
  T Value() {
    T v{};
    uint8_t b[sizeof(T)] = {};
    for (auto& x : b) x = Byte();
    std::memcpy(&v, b, sizeof(T));
    return v;
  }
};

template <typename T>
void WriteDataset(pipeline::H5File* f, const std::string& name, const pipeline::Dims& d, Stream* s) {
  size_t count = 1;
  for (auto x : d) count *= size_t(x);
  std::vector<T> v(count);
  for (auto& x : v) x = s->Value<T>();
  (void)f->Write(name, d, v.data());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Stream s{data, size};
  static const std::string path = "/tmp/zsnav_fuzz_h5_" + std::to_string(getpid()) + ".h5";
  {
    auto f = pipeline::H5File::Create(path);
    if (!f.ok()) return 0;
    const int datasets = s.Byte() % 16;
    for (int k = 0; k < datasets; ++k) {
      const std::string name = kNames[s.Byte() % (sizeof(kNames) / sizeof(*kNames))];
      const int rank = 1 + s.Byte() % 4, type = s.Byte() % 5;
      pipeline::Dims d;
      size_t count = 1;
      for (int r = 0; r < rank; ++r) d.push_back(hsize_t(s.Byte() % 7)), count *= size_t(d.back());
      if (count > 4096) continue;
      switch (type) {
        case 0: WriteDataset<int32_t>(&f.value(), name, d, &s); break;
        case 1: WriteDataset<float>(&f.value(), name, d, &s); break;
        case 2: WriteDataset<uint8_t>(&f.value(), name, d, &s); break;
        case 3: WriteDataset<int64_t>(&f.value(), name, d, &s); break;
        default: WriteDataset<double>(&f.value(), name, d, &s); break;
      }
    }
    const int attrs = s.Byte() % 12;
    for (int k = 0; k < attrs; ++k) {
      const std::string name = kAttrs[s.Byte() % (sizeof(kAttrs) / sizeof(*kAttrs))];
      switch (s.Byte() % 3) {
        case 0: (void)f.value().SetAttr("/", name, s.Value<int64_t>()); break;
        case 1: (void)f.value().SetAttr("/", name, s.Value<double>()); break;
        default: {
          std::string v(s.Byte() % 24, ' ');
          for (auto& c : v) c = char(s.Byte());
          (void)f.value().SetAttr("/", name, v);
        }
      }
    }
  }
  auto f = pipeline::H5File::Open(path);
  if (!f.ok()) return 0;
  (void)data::ReadNavData(f.value());
  (void)data::ReadEpisodes(f.value());
  (void)data::ReadObjectBuffers(f.value(), true);
  (void)data::ReadUoiBuffers(f.value(), true);
  (void)data::ReadFrameStats(f.value());
  return 0;
}
