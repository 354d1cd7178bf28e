// `zsnav bench backbone --vs opencv`: the same ResNet-18 with the same
// weights in zsnav and in OpenCV's dnn module (read from a Darknet file
// zsnav writes), one 224² frame, one core each, in one run.
#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>

#include "models/perception/darknet_export.h"
#include "stages/bench/bench.h"
#include "stages/bench/timing.h"

namespace zsnav::stages {

pipeline::Status BenchBackbone(int reps) {
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  Eigen::setNbThreads(1);
  cv::setNumThreads(1);
  const int side = 224, width = 64;
  pipeline::Rng rng(1);
  models::ResNet18<float> net(side, width, &rng);
  // Non-trivial BatchNorm statistics: a few training-mode passes.
  models::Mat<float> x(2, 3 * side * side), y;
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = float(rng.Uniform(-1, 1));
  models::ResNet18<float>::Cache cache;
  net.Forward(x, &y, &cache, true);
  const char* tmp = std::getenv("TMPDIR");
  const std::string dir = tmp ? tmp : "/tmp";
  const std::string cfg = dir + "/zsnav_resnet18.cfg", weights = dir + "/zsnav_resnet18.weights";
  ZSNAV_RETURN_IF_ERROR(models::WriteDarknetResNet(&net, side, width, cfg, weights));
  cv::dnn::Net cvnet;
  try {
    cvnet = cv::dnn::readNetFromDarknet(cfg, weights);
    cvnet.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    cvnet.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  } catch (const cv::Exception& e) {
    return pipeline::Status::Environment(std::string("BenchBackbone(): OpenCV could not read the Darknet file: ") +
                                         e.what());
  }
  models::Mat<float> frame = x.topRows(1), ours;
  const int dims[4] = {1, 3, side, side};
  cv::Mat blob(4, dims, CV_32F, frame.data());
  cv::Mat theirs;
  const double t_ours = MedianSeconds([&] { net.Forward(frame, &ours, nullptr, false); }, reps);
  const double t_cv = MedianSeconds(
      [&] {
        cvnet.setInput(blob);
        theirs = cvnet.forward();
      },
      reps);
  // Same outputs (BatchNorm eps differs: Darknet 1e-6 vs 1e-5 here).
  double max_diff = 0, max_ref = 0;
  const float* tv = theirs.ptr<float>();
  for (Eigen::Index i = 0; i < ours.size(); ++i) {
    max_diff = std::max(max_diff, double(std::fabs(ours.data()[i] - tv[i])));
    max_ref = std::max(max_ref, double(std::fabs(ours.data()[i])));
  }
  std::printf("output: %lld values (512x7x7), max |zsnav - opencv| %.3g of max %.3g\n", (long long)ours.size(),
              max_diff, max_ref);
  std::printf("backbone_ms: %.2f\n", t_ours * 1e3);
  std::printf("opencv_dnn_ms: %.2f\n", t_cv * 1e3);
  std::printf("backbone_vs_opencv: %.2f\n", t_ours / t_cv);
  if (!(max_diff <= 1e-2 * std::max(1.0, max_ref)))
    return pipeline::Status::Internal("BenchBackbone(): zsnav and OpenCV disagree: max difference " +
                                      std::to_string(max_diff));
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
