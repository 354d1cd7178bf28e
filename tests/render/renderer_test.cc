// The OSMesa renderer: depth against geometry, ids in range, batched vs
// single-view rendering, same bytes twice, golden images of a tiny scene.
#include "data/render/renderer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "data/world/scene.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::data {
namespace {

class RendererTest : public ::testing::Test {
 protected:
  void SetUp() override {
    setenv("LP_NUM_THREADS", "0", 0);
    ZSNAV_SKIP_WITHOUT_OSMESA();
  }
  static std::unique_ptr<Renderer> Make(int w, int h, int batch = 16) {
    RenderOptions o;
    o.width = w, o.height = h, o.max_batch = batch;
    auto r = Renderer::Create(o);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? std::move(r.value()) : nullptr;
  }
  static Scene TinyScene() {
    auto cfg = testing::TinyConfig();
    return GenerateScene(cfg, Catalog::Embedded(), ListScenes(cfg)[0], nullptr);
  }
};

TEST_F(RendererTest, DepthMatchesTheGeometryOfAnEmptyRoom) {
  Scene s;
  s.name = "empty";
  s.rooms.push_back({0, {-2, -2, 2, 3}});
  s.bounds = s.rooms[0].rect;
  s.walls.push_back({{-2.05f, 2.95f, 2.05f, 3.05f}, 0, 2.5f, 0});  // the wall ahead (+z)
  s.walls.push_back({{-2.05f, -2.05f, 2.05f, -1.95f}, 0, 2.5f, 0});
  s.walls.push_back({{-2.05f, -2.05f, -1.95f, 3.05f}, 0, 2.5f, 0});
  s.walls.push_back({{1.95f, -2.05f, 2.05f, 3.05f}, 0, 2.5f, 0});
  auto r = Make(65, 65);
  ASSERT_TRUE(r->LoadScene(s, Catalog::Embedded()).ok());
  Frame f;
  r->Render({0.f, 0.5f, 0, 0}, &f);
  const size_t centre = 32 * 65 + 32;
  EXPECT_NEAR(f.depth[centre], 2.45f, 0.02f);  // 2.95 - 0.5
  r->Render({0.f, 0.5f, 180, 0}, &f);
  EXPECT_NEAR(f.depth[centre], 2.45f, 0.02f);  // 0.5 - (-1.95)
  r->Render({0.f, 0.5f, 90, 0}, &f);
  EXPECT_NEAR(f.depth[centre], 1.95f, 0.02f);
  for (uint16_t id : f.instance) EXPECT_EQ(id, 0);
  for (float d : f.depth) EXPECT_GT(d, 0.f);  // a closed room: every ray hits
}

TEST_F(RendererTest, IdsInRangeAndSameBytesTwice) {
  Scene s = TinyScene();
  auto r = Make(64, 64);
  ASSERT_TRUE(r->LoadScene(s, Catalog::Embedded()).ok());
  Frame a, b;
  std::set<int> seen;
  for (int rot = 0; rot < 360; rot += 45) {
    r->Render({0.f, 0.f, rot, 30}, &a);
    r->Render({0.f, 0.f, rot, 30}, &b);
    EXPECT_EQ(a.rgb, b.rgb);
    EXPECT_EQ(a.instance, b.instance);
    EXPECT_EQ(a.depth, b.depth);
    for (uint16_t id : a.instance) {
      EXPECT_LE(id, s.instances.size());
      seen.insert(id);
    }
    for (float d : a.depth) EXPECT_TRUE(d == 0.f || (d >= 0.05f && d < 30.f));
  }
  EXPECT_GT(seen.size(), 2u);  // objects are seen, not only structure
}

TEST_F(RendererTest, BatchedRenderingMatchesSingleViews) {
  Scene s = TinyScene();
  auto single = Make(64, 64, 1), batched = Make(64, 64, 16);
  ASSERT_TRUE(single->LoadScene(s, Catalog::Embedded()).ok());
  ASSERT_TRUE(batched->LoadScene(s, Catalog::Embedded()).ok());
  std::vector<CameraPose> poses;
  for (int k = 0; k < 16; ++k) poses.push_back({0.25f * (k % 3) - 0.25f, 0.25f * (k % 2), 45 * (k % 8), 30 * (k / 8)});
  std::vector<Frame> fb(16);
  batched->RenderBatch(poses.data(), 16, fb.data());
  for (int k = 0; k < 16; ++k) {
    Frame f;
    single->Render(poses[size_t(k)], &f);
    // Differences are edge pixels only (a view's tile offset changes the
    // rasteriser's sub-pixel snapping): every differing id occurs in the
    // single view's 3x3 neighbourhood, and they are few.
    int ids_differ = 0, not_edge = 0;
    const Frame& b = fb[size_t(k)];
    for (int y = 0; y < 64; ++y)
      for (int x = 0; x < 64; ++x) {
        const size_t p = size_t(y * 64 + x);
        if (f.instance[p] == b.instance[p]) continue;
        ++ids_differ;
        bool near = false;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            int yy = std::clamp(y + dy, 0, 63), xx = std::clamp(x + dx, 0, 63);
            near |= f.instance[size_t(yy * 64 + xx)] == b.instance[p];
          }
        not_edge += !near;
      }
    EXPECT_EQ(not_edge, 0) << "view " << k;
    EXPECT_LE(ids_differ, int(f.instance.size() / 40)) << "view " << k;
  }
}

// Golden images (habitat-style: max and mean per-pixel thresholds, so a
// newer llvmpipe does not fail us, while a changed scene or shader does).
TEST_F(RendererTest, GoldenImagesOfATinyScene) {
  Scene s = TinyScene();
  auto r = Make(64, 48);
  ASSERT_TRUE(r->LoadScene(s, Catalog::Embedded()).ok());
  const CameraPose poses[3] = {{0.f, 0.f, 0, 0}, {0.f, 0.f, 135, 30}, {0.25f, -0.25f, 270, 0}};
  const bool update = std::getenv("ZSNAV_GOLDEN_UPDATE") != nullptr;
  for (int k = 0; k < 3; ++k) {
    Frame f;
    r->Render(poses[k], &f);
    cv::Mat rgb(48, 64, CV_8UC3, f.rgb.data()), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    const std::string name = "tiny_thor_FloorPlan1_view" + std::to_string(k) + ".png";
    const std::string path = std::string(ZSNAV_GOLDEN_DIR) + "/" + name;
    if (update) {
      ASSERT_TRUE(cv::imwrite(path, bgr));
      std::printf("golden-update: wrote %s\n", path.c_str());
      continue;
    }
    cv::Mat ref = cv::imread(path, cv::IMREAD_COLOR);
    ASSERT_FALSE(ref.empty()) << path << " missing. Hint: run 'make golden-update'.";
    ASSERT_EQ(ref.size(), bgr.size());
    cv::Mat diff;
    cv::absdiff(ref, bgr, diff);
    double maxv = 0;
    cv::minMaxLoc(diff.reshape(1), nullptr, &maxv);
    double mean = cv::mean(diff)[0];
    if (maxv > 96 || mean > 2.0) {
      cv::imwrite(std::string(ZSNAV_TEST_TMP) + "/actual_" + name, bgr);
      cv::imwrite(std::string(ZSNAV_TEST_TMP) + "/diff_" + name, diff * 4);
    }
    EXPECT_LE(maxv, 96) << name;
    EXPECT_LE(mean, 2.0) << name << " (actual and diff written to " << ZSNAV_TEST_TMP << ")";
  }
}

}  // namespace
}  // namespace zsnav::data
