// Scene generation: strict zero-shot, every kind present in val/test, no
// interpenetration, objects resting on their parents, determinism.
#include <gtest/gtest.h>

#include "data/world/scene.h"
#include "tests/support/tiny_world.h"

namespace zsnav::data {
namespace {

std::vector<Scene> AllScenes(const std::string& family, const std::string& profile, uint64_t seed) {
  auto cfg = WorldConfig::ForProfile(family, profile).value();
  cfg.seed = seed;
  std::vector<Scene> out;
  for (const auto& spec : ListScenes(cfg)) out.push_back(GenerateScene(cfg, Catalog::Embedded(), spec, nullptr));
  return out;
}

TEST(SceneGen, TrainingScenesHoldNoUnseenClass) {
  const Catalog& c = Catalog::Embedded();
  for (const char* fam : {"thor", "robothor"})
    for (uint64_t seed : {1, 2, 3}) {
      int unseen_in_eval = 0;
      for (const Scene& s : AllScenes(fam, "default", seed)) {
        for (const auto& in : s.instances) {
          bool unseen = c.Kind(fam, in.class_id) == TargetKind::kUnseen;
          if (s.split == 0) {
            EXPECT_FALSE(unseen) << fam << " " << s.name << " holds " << c.cls(in.class_id).name;
          }
          unseen_in_eval += unseen && s.split > 0;
        }
      }
      EXPECT_GT(unseen_in_eval, 0) << fam;
    }
}

TEST(SceneGen, EveryEvalRoomHoldsEachKindItsTypeOffers) {
  const Catalog& c = Catalog::Embedded();
  for (const Scene& s : AllScenes("thor", "default", 1)) {
    if (s.split == 0) continue;
    bool kinds[3] = {false, false, false};
    for (const auto& in : s.instances) {
      int k = static_cast<int>(c.Kind("thor", in.class_id));
      if (k >= 0) kinds[k] = true;
    }
    EXPECT_TRUE(kinds[0] && kinds[1] && kinds[2]) << s.name;
  }
}

TEST(SceneGen, NothingInterpenetratesAndObjectsRestOnParents) {
  const Catalog& c = Catalog::Embedded();
  for (const char* fam : {"thor", "robothor"})
    for (const Scene& s : AllScenes(fam, "default", 4)) {
      for (const auto& a : s.instances) {
        Box2 fa = a.footprint();
        // Inside the scene.
        EXPECT_GE(fa.x0, s.bounds.x0) << s.name;
        EXPECT_LE(fa.x1, s.bounds.x1) << s.name;
        EXPECT_GE(fa.z0, s.bounds.z0) << s.name;
        EXPECT_LE(fa.z1, s.bounds.z1) << s.name;
        if (a.parent > 0) {
          const Instance& p = s.instances[size_t(a.parent - 1)];
          Box2 fp = p.footprint();
          EXPECT_TRUE(fa.x0 >= fp.x0 - 1e-4f && fa.x1 <= fp.x1 + 1e-4f && fa.z0 >= fp.z0 - 1e-4f &&
                      fa.z1 <= fp.z1 + 1e-4f)
              << c.cls(a.class_id).name << " hangs over its parent " << c.cls(p.class_id).name << " in " << s.name;
          EXPECT_GT(a.y, 0.f);
          EXPECT_LE(a.y, p.y + p.ey + 0.003f);  // rests 2 mm above
        }
        for (const auto& b : s.instances) {
          if (b.id <= a.id || b.parent != a.parent) continue;
          if (a.parent == 0 && (a.y > 0.5f || b.y > 0.5f)) continue;  // wall-mounted
          EXPECT_FALSE(fa.Overlaps(b.footprint(), -1e-4f))
              << c.cls(a.class_id).name << " and " << c.cls(b.class_id).name << " overlap in " << s.name;
        }
        // Not inside a wall.
        if (a.parent == 0 && a.y < 0.5f) {
          for (const auto& w : s.walls) {
            EXPECT_FALSE(fa.Overlaps(w.rect, -1e-3f)) << c.cls(a.class_id).name << " in a wall of " << s.name;
          }
        }
      }
    }
}

TEST(SceneGen, ApartmentsHaveSeveralRoomsJoinedByDoors) {
  for (const Scene& s : AllScenes("robothor", "tiny", 1)) {
    EXPECT_GE(s.rooms.size(), 2u);
    int frames = 0;
    for (const auto& w : s.walls) frames += w.kind == 1;
    EXPECT_GE(frames, 3 * int(s.rooms.size() - 1)) << s.name;  // posts and lintel per door
  }
}

TEST(SceneGen, SameSeedSameSceneOtherSeedOtherScene) {
  auto a = AllScenes("thor", "tiny", 5), b = AllScenes("thor", "tiny", 5), c = AllScenes("thor", "tiny", 6);
  ASSERT_EQ(a.size(), b.size());
  int differ = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].instances.size(), b[i].instances.size());
    for (size_t k = 0; k < a[i].instances.size(); ++k) {
      EXPECT_EQ(a[i].instances[k].cx, b[i].instances[k].cx);
      EXPECT_EQ(a[i].instances[k].class_id, b[i].instances[k].class_id);
    }
    differ += a[i].instances.size() != c[i].instances.size() ||
              (a[i].instances.size() > 0 && a[i].instances[0].cx != c[i].instances[0].cx);
  }
  EXPECT_GT(differ, int(a.size()) / 2);
}

}  // namespace
}  // namespace zsnav::data
