#include "models/perception/torchvision_io.h"

#include <cstdio>
#include <map>

#include "pipeline/h5.h"

namespace zsnav::models {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Status;

namespace {
// torchvision's shape of a tensor we hold as (rows, cols).
Dims NativeShape(const std::string& name, const Mat<float>& m, const std::map<std::string, Dims>& conv_shapes) {
  auto it = conv_shapes.find(name);
  if (it != conv_shapes.end()) return it->second;
  return Dims{hsize_t(m.size())};  // BatchNorm weight/bias/running stats: 1-D
}

// Conv weights are (OC, C*KH*KW) here, (OC, C, KH, KW) in torchvision.
std::map<std::string, Dims> ConvShapes(ResNet18<float>* net) {
  std::map<std::string, Dims> out;
  for (auto* p : CollectParams<float>(net)) {
    if (p->name.find("conv") == std::string::npos && p->name.find("downsample.0") == std::string::npos) continue;
    const hsize_t oc = hsize_t(p->value.rows()), k = hsize_t(p->value.cols());
    // Kernel side from the name: conv1 7x7, downsample 1x1, block convs 3x3.
    const hsize_t side = p->name == "conv1.weight" ? 7 : p->name.find("downsample") != std::string::npos ? 1 : 3;
    out[p->name] = Dims{oc, k / (side * side), side, side};
  }
  return out;
}
}  // namespace

Status WriteTorchvisionResNet(const std::string& path, ResNet18<float>* net) {
  const std::string partial = path + ".partial";
  {
    auto f = H5File::Create(partial);
    if (!f.ok()) return f.status();
    const auto convs = ConvShapes(net);
    for (auto* p : CollectParams<float>(net))
      ZSNAV_RETURN_IF_ERROR(f.value().Write("/" + p->name, NativeShape(p->name, p->value, convs), p->value.data()));
    std::map<std::string, Mat<float>> buffers;
    net->ExportBuffers(&buffers);
    for (const auto& [name, m] : buffers)
      ZSNAV_RETURN_IF_ERROR(f.value().Write("/" + name, Dims{hsize_t(m.size())}, m.data()));
    ZSNAV_RETURN_IF_ERROR(f.value().Close());
  }
  if (std::rename(partial.c_str(), path.c_str()) != 0)
    return Status::IoError("WriteTorchvisionResNet(): cannot rename '" + partial + "' to '" + path + "'");
  return Status::Ok();
}

Status LoadTorchvisionResNet(const std::string& path, ResNet18<float>* net) {
  auto f = H5File::Open(path);
  if (!f.ok()) return f.status();
  const auto convs = ConvShapes(net);
  auto params = CollectParams<float>(net);
  std::map<std::string, Mat<float>> buffers;
  net->ExportBuffers(&buffers);
  // Read and check everything first.
  std::vector<Mat<float>> values(params.size());
  auto read = [&](const std::string& name, const Mat<float>& like, Mat<float>* out) -> Status {
    const std::string key = "/" + name;
    if (!f.value().Exists(key)) return Status::DataError(path + ": key '" + name + "' missing (torchvision layout)");
    auto shape = f.value().Shape<float>(key);
    if (!shape.ok()) return shape.status();
    const Dims want = NativeShape(name, like, convs);
    if (shape.value() != want)
      return Status::DataError(path + ":" + key + ": shape " + pipeline::DimsString(shape.value()) + " in the file, " +
                               pipeline::DimsString(want) + " in the model. Hint: another width, or not a ResNet-18?");
    std::vector<float> v;
    ZSNAV_RETURN_IF_ERROR(f.value().Read(key, &v));
    *out = Eigen::Map<Mat<float>>(v.data(), like.rows(), like.cols());
    return Status::Ok();
  };
  for (size_t i = 0; i < params.size(); ++i) ZSNAV_RETURN_IF_ERROR(read(params[i]->name, params[i]->value, &values[i]));
  std::map<std::string, Mat<float>> bufs;
  for (const auto& [name, like] : buffers) ZSNAV_RETURN_IF_ERROR(read(name, like, &bufs[name]));
  for (size_t i = 0; i < params.size(); ++i) params[i]->value = std::move(values[i]);
  net->ImportBuffers(bufs);
  return Status::Ok();
}

}  // namespace zsnav::models
