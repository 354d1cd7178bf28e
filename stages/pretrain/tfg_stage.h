// The target feature generator's stages (issue 28 items 2 and 3):
//
//   tfg           crops.h5 (KNOWN classes of training scenes)     -> tfg.h5
//   tfg-generate  tfg.h5 + backbone.h5 + the catalog's attributes -> tfg_images.h5, tfg/<Class>.png
//
// tfg.h5: the conditional DDPM (models/tfg/tfg.h) as a checkpoint, its
// configuration as attributes, /loss per step. tfg_images.h5: for each
// unknown and unseen class of the family (catalog order: unknown, then
// unseen), K images generated from its attribute vector alone, placed on a
// neutral canvas at the backbone's input size and passed through the
// frozen backbone: /classes int32 (M), /kinds int32 (M; 1 unknown,
// 2 unseen), /images uint8 (M, K, s, s, 3), /maps float32 (M, K, C·m²),
// /g_t float32 (M, C·m²) (the mean map, the paper's g_t). The contact
// sheets put the generated images above real crops of the class from VAL
// scenes, for people: no stage reads them. Strict zero-shot: the TFG
// trains on known crops only; generation reads an unlabeled class's
// attribute vector and nothing else of it.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/perception/backbone.h"
#include "models/tfg/tfg.h"
#include "pipeline/artifact.h"
#include "stages/pretrain/crops_stage.h"

namespace zsnav::stages {

// tfg 2: `threads` split each batch between copies of the network (tfg 1: only its convolutions).
constexpr int64_t kTfgSchema = 2, kTfgImagesSchema = 1;

struct TfgSettings {
  // The model.
  std::string mode = "composable";  // composable | joint (models/tfg/tfg.h)
  int diffusion_steps = 1000;       // T
  // Cosine and v: at 16², 2,000 steps, the linear-ε model drew noise (pixel
  // std 71 on the unknown classes' images against the crops' 29), cosine v
  // did not (25; docs/notebook/2026-12-22-unlabeled.md).
  std::string schedule = "cosine";  // linear (DDPM's β) | cosine (Nichol & Dhariwal's ᾱ)
  std::string prediction = "v";     // eps | v: what the network predicts
  int base = 8;                     // UNet channels of the first level
  std::vector<int> mults = {1, 2};  // per level: channels = base · mult
  int emb = 32;                     // timestep and condition embedding width
  int groups = 4;                   // GroupNorm groups
  // Training.
  int steps = 400, batch = 16;
  double lr = 2e-3;     // Adam (no AMSGrad); a tenth after lr_drop of the steps
  double lr_drop = 0.8;
  double drop = 0.1;    // share of training rows with the null condition
  double ema = 0.0;     // decay of the weight average that tfg.h5 keeps (0: the last weights)
  bool flip = true;     // mirror half the crops
  int threads = 2;      // images of a batch split between threads
  // Generation.
  int sample_steps = 20;       // DDIM steps
  double guidance = 2.0;       // w
  int images_per_class = 4;    // K
  double object_fraction = 0.5;  // the generated image's side on the backbone's canvas

  static TfgSettings ForProfile(const std::string& profile);
  Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  pipeline::Json TrainJson() const;     // what tfg.h5 depends on
  pipeline::Json GenerateJson() const;  // what generation adds
  bool Validate(std::string* error) const;
  models::TfgConfig ModelConfig(int side, int attributes) const;
};
inline TfgSettings TfgFor(const data::WorldConfig& cfg) { return TfgSettings::ForProfile(cfg.profile); }

std::string TfgPath(const std::string& dir);
std::string TfgImagesPath(const std::string& dir);
std::string TfgSheetPath(const std::string& dir, const std::string& class_name);

Status RunTfgStage(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                   const StageOptions& opt, bool* skipped);
Status RunTfgGenerateStage(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                           const StageOptions& opt, bool* skipped);
// What tfg_images.h5 is made from (the generation settings, the seed, the
// generator, the backbone and the catalog), for the stage and its readers.
Status TfgGenerateProvenance(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                             pipeline::Provenance* p);
// The world's trained generator.
StatusOr<std::unique_ptr<models::Tfg<float>>> LoadTfg(const std::string& dir);

// Backbone maps (n, C·m²) of n images (side, side, 3) RGB, each resized to
// object_fraction of the backbone's input side and centred on a canvas of
// the grey `background`.
void CanvasFeatures(models::Backbone* net, const uint8_t* images, size_t n, int side, int background,
                    double object_fraction, models::Mat<float>* maps);
// Float images (n, 3·s²) in [−1, 1], channel-major, as uint8 (n, s, s, 3).
void ToRgb(const models::Mat<float>& x, int side, uint8_t* out);

}  // namespace zsnav::stages
