// A generated scene: rooms, walls (with door gaps), and object instances.
// Axes: x right, z forward, y up; metres. Instance id 0 is structure
// (floor, walls, ceiling, door frames); instances are numbered 1..N.
#pragma once

#include <string>
#include <vector>

#include "data/catalog/appearance.h"
#include "data/catalog/catalog.h"
#include "data/world/world_config.h"
#include "pipeline/h5.h"

namespace zsnav::data {

struct Box2 {  // axis-aligned rectangle in the floor plane
  float x0, z0, x1, z1;
  bool Overlaps(const Box2& o, float margin = 0) const {
    return x0 < o.x1 + margin && o.x0 < x1 + margin && z0 < o.z1 + margin && o.z0 < z1 + margin;
  }
  bool Contains(float x, float z) const { return x >= x0 && x <= x1 && z >= z0 && z <= z1; }
};

struct Room {
  int type = 0;  // index into Catalog::room_types()
  Box2 rect;
};

struct Wall {
  Box2 rect;                  // footprint (thickness included)
  float y0 = 0.f, y1 = 2.5f;  // vertical extent
  int kind = 0;               // 0 wall, 1 door frame
};

struct Instance {
  int id = 0;                    // 1..N
  int class_id = 0;              // into the catalog
  float cx = 0, cz = 0, y = 0;   // footprint centre, bottom height
  float ex = 0, ey = 0, ez = 0;  // extents along x, y, z (after rotation)
  int facing = 0;                // front direction: 0 +z, 1 +x, 2 -z, 3 -x
  int parent = 0;                // instance id it rests on (0: floor or wall)
  int room = 0;                  // room index
  Appearance look;
  Box2 footprint() const { return {cx - ex / 2, cz - ez / 2, cx + ex / 2, cz + ez / 2}; }
};

struct Scene {
  std::string name, family;
  int split = 0;
  std::vector<Room> rooms;
  std::vector<Wall> walls;
  std::vector<Instance> instances;  // instances[i].id == i + 1
  Box2 bounds{};
  float ceiling = 2.5f;
  // The biggest room type present, for the evaluation step limit.
  bool large = false;
};

// Generation statistics (for the stage summary).
struct SceneGenStats {
  int placed = 0, dropped = 0, ceres_iterations = 0;
};

// Generates one scene, deterministically from spec.seed. Training scenes
// hold no unseen class of cfg.family; val/test scenes hold at least one
// unseen target per room when the room type has one.
Scene GenerateScene(const WorldConfig& cfg, const Catalog& catalog, const SceneSpec& spec, SceneGenStats* stats);

// HDF5 schema of a scene (schema 1), under `group` of an open file:
//   rooms: int32 (R) type, float32 (R,4) rect; walls: float32 (W,6)
//   instances: int32 (N,4) id,class,facing,parent/room packed;
//   float32 (N,7) cx,cz,y,ex,ey,ez,room; float32 (N,15) appearance
pipeline::Status WriteScene(pipeline::H5File* f, const std::string& group, const Scene& s);
pipeline::StatusOr<Scene> ReadScene(const pipeline::H5File& f, const std::string& group, const Catalog& catalog);

}  // namespace zsnav::data
