// What a learned navigation agent sees of a world: the scenes' state graphs
// (for the environment) and, per state, the backbone map (features/) and
// the detector's known objects (buffers/); the target indicator of every
// class. Shared read-only by every worker thread; each thread reads the
// observations through its own NavReader.
//
// Where the observations live (ObsStore): in memory, loaded once (tiny and
// default: 0.5 GB at default), or streamed, one state's map and detector
// features read from the HDF5 files at each step (the SAVN code's way, and
// the paper profile's: its 80 training scenes' maps are ≈ 40 GB). A
// streamed world keeps only the detections' small columns (offsets, class,
// box, score) in memory. Both give the same numbers, bit for bit.
//
// Strict zero-shot: an unknown or unseen target reaches the agent only as
// the "unlabeled" slot of the one-hot plus its attribute vector.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "data/store/object_buffers.h"
#include "data/store/uoi_buffers.h"
#include "models/nav/nav_net.h"
#include "models/nav/registry.h"
#include "pipeline/status.h"

namespace zsnav::stages {

enum class ObsStore { kAuto, kMemory, kStream };
// Which UOI buffers a world loads: none, the UOI's (uoi_buffers/), or the
// same f_t with the ground-truth CLS (uoi_buffers_gt/, supplementary Table 2).
enum class UoiSource { kNone, kUoi, kGroundTruth };
pipeline::StatusOr<UoiSource> ParseUoiCls(const std::string& s);  // uoi | ground_truth
// kAuto streams when the in-memory copy would be larger than this.
constexpr int64_t kStreamAboveBytes = int64_t{2} << 30;
pipeline::StatusOr<ObsStore> ParseObsStore(const std::string& s);  // auto | memory | stream

struct NavWorld {
  std::string dir;
  std::vector<std::string> names;
  std::vector<data::NavData> scenes;
  // Per scene (empty when not perceived): (S, C·cells) maps (in memory
  // only), the buffers (without `feature` when streamed; `appearance`,
  // which the agents do not use, is never kept).
  std::vector<models::Mat<float>> maps;
  std::vector<data::ObjectBuffers> objects;
  bool streamed = false;
  std::vector<std::string> feature_paths, buffer_paths;  // per perceived scene
  // With a UoiSource: per perceived scene the UOI's CLS and f_t of the split's
  // unlabeled classes (uoi_buffers/; `ft` in memory unless streamed).
  std::vector<data::UoiBuffers> uoi;
  std::vector<std::string> uoi_paths;
  int uoi_dim = 0;  // f_t's width (0: not loaded)
  std::string uoi_fingerprint;  // of uoi.h5, which every UOI buffer was checked to derive from
  int64_t memory_bytes = 0;                              // observation bytes held in memory
  int64_t stream_bytes = 0;  // of them, what streaming leaves on disk (maps and detector features)
  int channels = 0, side = 0, classes = 0, attributes = 0, det_dim = 0;
  std::vector<int> known;                  // catalog ids of the known classes, in index order
  std::vector<std::vector<float>> target;  // per catalog class id: TI ++ attributes ("" for non-targets)
  // Fingerprints of the world's backbone.h5 and detector.h5 ("" when the
  // world has none: imported maps), recorded in checkpoints.
  std::string backbone_fingerprint, detector_fingerprint;

  int target_dim() const { return classes + 1 + attributes; }
  // True when `class_id` is one of the known classes (else an unlabeled target).
  bool IsKnown(int class_id) const;
  int det_input() const { return classes * (det_dim + 5); }
  bool perceived(int scene) const { return objects[size_t(scene)].num_states() > 0; }
  const std::vector<float>& Target(int class_id) const { return target[size_t(class_id)]; }
  // The attribute vector of a target class (the tail of its Target row;
  // empty for a non-target).
  std::vector<float> Attributes(int class_id) const;
  // Attributes() of every catalog class, by id.
  std::vector<std::vector<float>> AllAttributes() const;
  int max_steps_train = 30;  // the world's WorldConfig::max_steps_train
  // The observation sizes every network of this world is built for.
  models::NavShape shape() const;
  // "" when a `file` trained on `backbone` / `detector` (and, when this
  // world was loaded with the UOI buffers, `uoi`) fits this world's
  // perception; else the mismatch, naming both.
  std::string PerceptionMismatch(const std::string& file, const std::string& backbone, const std::string& detector,
                                 const std::string& uoi = "") const;
};

// One thread's access to a NavWorld's observations: copies from memory, or
// reads a streamed scene's rows through files it opens at first use and
// keeps open (HDF5 serialises the reads of all threads).
class NavReader {
 public:
  explicit NavReader(const NavWorld* world);
  ~NavReader();
  NavReader(NavReader&&) noexcept;
  NavReader& operator=(NavReader&&) noexcept;
  // One state's observation rows (float spans of map_dim / det_input).
  pipeline::Status FillMap(int scene, int state, float* out);
  pipeline::Status FillDetections(int scene, int state, float* out);
  // The UOI's CLS probability and f_t (uoi_dim floats) for an unlabeled
  // class at a state; NotFound when the world was loaded without with_uoi
  // or the class is not among the scene's.
  pipeline::Status FillUoi(int scene, int state, int class_id, float* cls, float* ft);

 private:
  struct Open;
  pipeline::Status Opened(int scene, Open** out);
  const NavWorld* world_;
  std::vector<std::unique_ptr<Open>> open_;
  std::vector<float> rows_;
};

// One batch of B slots' observations, sized for a net's shape and needs,
// filled row by row from a NavReader: what the trainer and the evaluator
// give every net (NavObs).
struct ObsBatch {
  models::Mat<float> maps, target, det, prev, uoi, pose;
  models::NavNeeds needs;
  void Resize(int B, const models::NavShape& shape, const models::NavNeeds& needs);
  models::NavObs obs() const;
  // Row n: slot at `state` of `scene`, seeking `target_class` (a catalog
  // id), after `prev_action` (-1 at an episode's start).
  pipeline::Status Fill(NavReader* reader, const NavWorld& world, int n, int scene, int state, int target_class,
                        int prev_action);
};

// A fresh net of `entry` for this world: `settings` plus what the entry's
// needs ask of the world (the class prior of its scenes, which must all be
// training scenes).
pipeline::StatusOr<std::unique_ptr<models::NavNet>> MakeNavNet(const models::NavNetEntry& entry,
                                                               pipeline::Json settings, const NavWorld& world,
                                                               pipeline::Rng* init, const std::string& where);

// GMAN's pretraining frames (NavPretrainData): every state of the world's
// perceived scenes with an instance of a KNOWN class in view at the success
// distance (visible15), one sample per such class, its map mean-pooled.
models::NavPretrainData KnownClassFrames(const NavWorld& world);

// Loads the graphs of `names` (scenes of the world) and, where perceive[i],
// their features and object buffers, refusing files made from another
// backbone or detector than the world's; with a UoiSource also their UOI
// buffers (checked to hold that CLS source).
pipeline::StatusOr<NavWorld> LoadNavWorld(const std::string& dir, const std::vector<std::string>& names,
                                          const std::vector<bool>& perceive, ObsStore store = ObsStore::kAuto,
                                          UoiSource uoi = UoiSource::kNone);
// The world's scenes of one split (0 train, 1 val, 2 test), perceived
// unless `perceive` is false (graphs only: the Random and Oracle agents).
pipeline::StatusOr<NavWorld> LoadNavSplit(const std::string& dir, int split, bool perceive = true,
                                          ObsStore store = ObsStore::kAuto, UoiSource uoi = UoiSource::kNone);

}  // namespace zsnav::stages
