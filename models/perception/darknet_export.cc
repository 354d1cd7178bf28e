#include "models/perception/darknet_export.h"

#include <cstdio>
#include <fstream>
#include <map>

namespace zsnav::models {

using pipeline::Status;

namespace {
struct Writer {
  std::map<std::string, const Mat<float>*> t;  // torchvision name -> values
  std::string cfg;
  std::vector<float> weights;
  int layers = 0;  // Darknet layer count so far
  bool ok = true;
  std::string missing;

  const Mat<float>& Get(const std::string& n) {
    auto it = t.find(n);
    if (it == t.end()) {
      ok = false, missing = n;
      static const Mat<float> empty;
      return empty;
    }
    return *it->second;
  }
  void Append(const Mat<float>& m) { weights.insert(weights.end(), m.data(), m.data() + m.size()); }
  // A convolution with BatchNorm: Darknet stores beta, gamma, mean, var, then weights.
  void Conv(const std::string& conv, const std::string& bn, int filters, int size, int stride, const char* act) {
    cfg += "[convolutional]\nbatch_normalize=1\nfilters=" + std::to_string(filters) + "\nsize=" + std::to_string(size) +
           "\nstride=" + std::to_string(stride) + "\npad=1\nactivation=" + act + "\n\n";
    Append(Get(bn + ".bias"));
    Append(Get(bn + ".weight"));
    Append(Get(bn + ".running_mean"));
    Append(Get(bn + ".running_var"));
    Append(Get(conv + ".weight"));
    ++layers;
  }
};
}  // namespace

Status WriteDarknetResNet(ResNet18<float>* net, int input, int width, const std::string& cfg_path,
                          const std::string& weights_path) {
  Writer w;
  for (auto* p : CollectParams<float>(net)) w.t[p->name] = &p->value;
  std::map<std::string, Mat<float>> buffers;
  net->ExportBuffers(&buffers);
  for (const auto& [n, m] : buffers) w.t[n] = &m;
  w.cfg = "[net]\nbatch=1\nwidth=" + std::to_string(input) + "\nheight=" + std::to_string(input) + "\nchannels=3\n\n";
  w.Conv("conv1", "bn1", width, 7, 2, "relu");
  if (net->stem_pool()) {
    w.cfg += "[maxpool]\nsize=3\nstride=2\npadding=2\n\n";
    ++w.layers;
  }
  for (int stage = 0; stage < 4; ++stage) {
    const int oc = width << stage;
    for (int b = 0; b < 2; ++b) {
      const std::string p = "layer" + std::to_string(stage + 1) + "." + std::to_string(b);
      const bool down = b == 0 && stage > 0;
      const int stride = down ? 2 : 1;
      w.Conv(p + ".conv1", p + ".bn1", oc, 3, stride, "relu");
      w.Conv(p + ".conv2", p + ".bn2", oc, 3, 1, "linear");
      if (down) {
        // Back to the block input, its 1x1 projection, then the sum.
        w.cfg += "[route]\nlayers=-3\n\n";
        ++w.layers;
        w.Conv(p + ".downsample.0", p + ".downsample.1", oc, 1, 2, "linear");
        w.cfg += "[shortcut]\nfrom=-3\nactivation=relu\n\n";
      } else {
        w.cfg += "[shortcut]\nfrom=-3\nactivation=relu\n\n";
      }
      ++w.layers;
    }
  }
  if (!w.ok) return Status::InvalidArgument("WriteDarknetResNet(): tensor '" + w.missing + "' not in the network");
  std::ofstream c(cfg_path);
  c << w.cfg;
  if (!c) return Status::IoError("WriteDarknetResNet(): cannot write '" + cfg_path + "'");
  std::ofstream f(weights_path, std::ios::binary);
  const int32_t header[3] = {0, 2, 0};  // major, minor, revision: "seen" is 64-bit from 0.2 on
  const uint64_t seen = 0;
  f.write(reinterpret_cast<const char*>(header), sizeof(header));
  f.write(reinterpret_cast<const char*>(&seen), sizeof(seen));
  f.write(reinterpret_cast<const char*>(w.weights.data()), std::streamsize(w.weights.size() * sizeof(float)));
  if (!f) return Status::IoError("WriteDarknetResNet(): cannot write '" + weights_path + "'");
  return Status::Ok();
}

}  // namespace zsnav::models
