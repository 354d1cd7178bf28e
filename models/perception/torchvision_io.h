// ResNet-18 weights in torchvision's state_dict layout, in HDF5: one
// dataset per state_dict key at the file root, with its native shape and
// float32 values ("conv1.weight" (64,3,7,7), "bn1.running_mean" (64), ...,
// "layer4.1.bn2.bias" (512)). fc.* and *.num_batches_tracked are ignored on
// load. Conversion recipe for users with PyTorch and torchvision:
//
//   import h5py, torchvision
//   m = torchvision.models.resnet18(weights="IMAGENET1K_V1")
//   with h5py.File("resnet18.h5", "w") as f:
//       for k, v in m.state_dict().items():
//           if v.dtype.is_floating_point: f[k] = v.numpy().astype("float32")
//
// zsnav writes its own backbones in the same layout (WriteTorchvisionResNet).
#pragma once

#include <string>

#include "models/nn/resnet.h"
#include "pipeline/status.h"

namespace zsnav::models {

// Loads every parameter and BatchNorm buffer; checks names and element
// counts first and changes nothing on error (the message names the key and
// both shapes).
pipeline::Status LoadTorchvisionResNet(const std::string& path, ResNet18<float>* net);
pipeline::Status WriteTorchvisionResNet(const std::string& path, ResNet18<float>* net);

}  // namespace zsnav::models
