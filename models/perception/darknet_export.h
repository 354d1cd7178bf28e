// A ResNet-18-family trunk as a Darknet network (.cfg + .weights), the
// format OpenCV's dnn module reads (cv::dnn::readNetFromDarknet): used to
// run the same architecture with the same weights in OpenCV, side by side
// with zsnav (`zsnav bench backbone --vs opencv`).
#pragma once

#include <string>

#include "models/nn/resnet.h"
#include "pipeline/status.h"

namespace zsnav::models {

pipeline::Status WriteDarknetResNet(ResNet18<float>* net, int input, int width, const std::string& cfg_path,
                                    const std::string& weights_path);

}  // namespace zsnav::models
