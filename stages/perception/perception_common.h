// What the perception stages share: schema versions, artifact paths, the
// derived-file check, frame and map readers, and the labelled-frames
// iterator that both training-set builders walk.
//
//   backbone  frames/ + scenes/ of the training scenes  -> backbone.h5
//   features  frames/<scene>.h5 + backbone.h5           -> features/<scene>.h5
//   detector  features/ + frames/ of the training scenes -> detector.h5
//   buffers   features/<scene>.h5 + detector.h5 + depth -> buffers/<scene>.h5
//
// Strict zero-shot: training sets hold only training-scene frames (which
// hold no unseen class) and only known-class labels; unknown objects are
// background. Formats: docs/formats.md.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "data/store/frames.h"
#include "data/world/world_config.h"
#include "models/perception/detector.h"
#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "stages/perception/perception_settings.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

constexpr int64_t kBackboneSchema = 1, kFeaturesSchema = 1, kDetectorSchema = 2, kBuffersSchema = 1;

std::string BackbonePath(const std::string& dir);
std::string FeaturesPath(const std::string& dir, const std::string& scene);
std::string DetectorPath(const std::string& dir);
std::string BuffersPath(const std::string& dir, const std::string& scene);

// What the profile's perception gives navigation: the backbone map's
// channels and side, and the detector's feature width.
struct PerceptionShape {
  int channels = 0, side = 0, det_dim = 0;
};
PerceptionShape PerceptionShapeFor(const data::WorldConfig& cfg);

// An (H, W) RGB frame resized to the backbone's input `side`, as a normalised row.
Status ResizeFrame(uint8_t* rgb, int H, int W, int side, float* row);
// State `state`'s (H, W) RGB frame from a frames file, mirrored with `mirror`.
Status ReadFrame(const pipeline::H5File& f, int state, int H, int W, bool mirror, uint8_t* rgb);
// The same frame, unmirrored, resized to `side`, as a normalised row.
Status LoadFrame(const pipeline::H5File& f, int state, int H, int W, int side, float* row);

// One instance in a frame, with its catalog class (any kind: a builder
// keeps the known ones as labels).
struct FrameObject {
  int id = 0;      // instance id in the scene (1-based)
  int cls = 0;     // catalog class id
  int pixels = 0;  // visible pixels in the frame
  const int32_t* bbox = nullptr;  // x0, y0, x1, y1 (pixels, inclusive)
};
struct LabelledFrame {
  int scene = 0;  // index into the scene names returned
  int state = 0;
  std::vector<FrameObject> objects;
};
// Walks every rendered state of every scene of `split` (training with
// with_perception: the navigation training scenes, then the perception-only
// ones, ListPerceptionTrainingScenes' order), pushing each scene's name to
// `scenes` before its frames.
Status ForEachLabelledFrame(const std::string& dir, const data::WorldConfig& cfg, int split, bool with_perception,
                            std::vector<std::string>* scenes, const std::function<void(const LabelledFrame&)>& fn);

// Records the frames of every training scene (ListPerceptionTrainingScenes)
// among p's inputs, "frames/<scene>" -> fingerprint, after checking each.
Status AddTrainingFrames(const std::string& dir, const data::WorldConfig& cfg, pipeline::Provenance* p);

// A file derived from an upstream artifact of the world (features and the
// detector from the backbone, buffers from the detector), opened after
// checking it was made from the current one; the refusal names both (their
// fingerprints and settings). A file that records no such upstream, in a
// world without one, is an imported artifact: its own schema is checked.
struct Derived {
  pipeline::H5File file;
  pipeline::ArtifactInfo info;  // the file's own provenance
};
StatusOr<Derived> OpenDerived(const std::string& path, const std::string& stage, int64_t schema,
                              const std::string& upstream_path, const std::string& upstream_stage,
                              int64_t upstream_schema);
// features/<scene>.h5, made from the world's backbone.
StatusOr<Derived> OpenFeatures(const std::string& dir, const std::string& scene);

// The backbone map's shape, from a features file's attributes.
Status MapShape(const pipeline::H5File& f, int* channels, int* side);
// The same for the finer map, which a detector with fine_layers reads.
Status FineMapShape(const pipeline::H5File& f, int fine_layers, int* channels, int* side);
// Whether a features file holds the maps (and finer maps) of a detector's shapes.
Status CheckDetectorInputs(const pipeline::H5File& f, const models::DetectorConfig& dc);
// One state's detector input (Detector::input_size() values): its map,
// then its finer map when the detector reads one.
Status ReadDetectorInput(const pipeline::H5File& f, int state, const models::DetectorConfig& n, float* row);

// The per-class best query of one image's final predictions.
struct BestQuery {
  int query = -1;
  double score = 0;
};
std::vector<BestQuery> BestPerClass(const models::Detector<float>::Output& o, const models::DetectorConfig& dc);

}  // namespace zsnav::stages
