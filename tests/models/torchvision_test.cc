// ResNet weights in torchvision's layout: a file zsnav writes loads back
// into a fresh network with identical outputs; shapes are torchvision's;
// another width is a clear error that changes nothing.
#include <gtest/gtest.h>

#include <opencv2/dnn.hpp>

#include "models/perception/darknet_export.h"
#include "models/perception/torchvision_io.h"
#include "pipeline/h5.h"
#include "tests/support/grad_check.h"
#include "tests/support/tiny_world.h"

namespace zsnav::models {
namespace {

TEST(TorchvisionResNet, WriteLoadRoundTripAndShapes) {
  std::string dir = testing::FreshDir("torchvision");
  pipeline::Rng a(1), b(2);
  ResNet18<float> src(64, 8, &a), dst(64, 8, &b);
  // Give the BatchNorms non-trivial running statistics.
  Mat<float> x = testing::RandomMat(4, 3 * 64 * 64, 3).cast<float>(), y;
  ResNet18<float>::Cache k;
  src.Forward(x, &y, &k, true);
  ASSERT_TRUE(WriteTorchvisionResNet(dir + "/r.h5", &src).ok());
  auto f = pipeline::H5File::Open(dir + "/r.h5");
  ASSERT_TRUE(f.ok());
  EXPECT_EQ(f.value().Shape<float>("/conv1.weight").value(), (pipeline::Dims{8, 3, 7, 7}));
  EXPECT_EQ(f.value().Shape<float>("/layer2.0.conv1.weight").value(), (pipeline::Dims{16, 8, 3, 3}));
  EXPECT_EQ(f.value().Shape<float>("/layer2.0.downsample.0.weight").value(), (pipeline::Dims{16, 8, 1, 1}));
  EXPECT_EQ(f.value().Shape<float>("/layer4.1.bn2.running_var").value(), (pipeline::Dims{64}));
  f.value().Close();
  ASSERT_TRUE(LoadTorchvisionResNet(dir + "/r.h5", &dst).ok());
  Mat<float> ys, yd;
  src.Forward(x, &ys, nullptr, false);
  dst.Forward(x, &yd, nullptr, false);
  EXPECT_EQ(ys, yd);
  // A ResNet of another width: the error names the key and both shapes.
  pipeline::Rng c(4);
  ResNet18<float> wide(64, 16, &c);
  auto before = CollectParams<float>(&wide)[0]->value;
  auto s = LoadTorchvisionResNet(dir + "/r.h5", &wide);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("/conv1.weight: shape (8,3,7,7) in the file, (16,3,7,7) in the model"), std::string::npos)
      << s.message();
  EXPECT_EQ(CollectParams<float>(&wide)[0]->value, before);
}

// The Darknet export (what `bench backbone --vs opencv` runs): OpenCV's dnn
// reads it and computes the same maps as zsnav, for a small member too,
// with and without the stem's max-pool.
TEST(DarknetResNet, OpenCvDnnComputesTheSameMaps) {
  for (bool pool : {true, false}) {
    SCOPED_TRACE(pool ? "with the max-pool" : "without the max-pool");
    std::string dir = testing::FreshDir(pool ? "darknet" : "darknet_nopool");
    pipeline::Rng a(5);
    ResNet18<float> net(64, 8, &a, pool);
    Mat<float> x = testing::RandomMat(2, 3 * 64 * 64, 6).cast<float>(), y;
    ResNet18<float>::Cache k;
    net.Forward(x, &y, &k, true);  // non-trivial running statistics
    ASSERT_TRUE(WriteDarknetResNet(&net, 64, 8, dir + "/r.cfg", dir + "/r.weights").ok());
    cv::dnn::Net cvnet = cv::dnn::readNetFromDarknet(dir + "/r.cfg", dir + "/r.weights");
    Mat<float> frame = x.topRows(1), ours;
    net.Forward(frame, &ours, nullptr, false);
    const int dims[4] = {1, 3, 64, 64};
    cv::Mat blob(4, dims, CV_32F, frame.data());
    cvnet.setInput(blob);
    cv::Mat theirs = cvnet.forward();
    ASSERT_EQ(size_t(theirs.total()), size_t(ours.size()));
    const float* tv = theirs.ptr<float>();
    double max_diff = 0, max_ref = 0;
    for (Eigen::Index i = 0; i < ours.size(); ++i) {
      max_diff = std::max(max_diff, double(std::fabs(ours.data()[i] - tv[i])));
      max_ref = std::max(max_ref, double(std::fabs(ours.data()[i])));
    }
    EXPECT_LT(max_diff, 1e-3 * std::max(1.0, max_ref)) << "max |zsnav - opencv| " << max_diff;
  }
}

}  // namespace
}  // namespace zsnav::models
