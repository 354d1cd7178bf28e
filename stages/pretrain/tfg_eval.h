// `zsnav evaluate-tfg` (issue 28 item 4): does a generated image look like
// its class to the frozen backbone? For each unknown and unseen class, the
// share of its generated images whose feature (the backbone map averaged
// over its cells, standardised by the real crops' spread) lies nearest the
// centroid of the right class, among the centroids of REAL crop features
// of every class of the family cut from VAL scenes (evaluation only: no
// stage that trains reads them); chance is one over the centroids. Beside
// it, the same share for the real val crops of the class (what a perfect
// generator would reach) and the Fréchet distance between the real and
// the generated features of the class.
#pragma once

#include <Eigen/Dense>
#include <string>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct TfgEvalOptions {
  std::string world;
  std::string out;  // the JSON result, when set
  // Visible pixels a val instance needs to be cut. Lower than the crops
  // stage's training threshold: most unseen thor classes are small and
  // would leave no val crop at 100 pixels (96² frames); 0 takes the crops
  // setting of the world's profile.
  int min_pixels = 24;
};

// The per-class table and the summary; *report gets the printed lines, the
// last three `tfg_unseen_accuracy: X`, `tfg_chance: Y`, `tfg_unseen_vs_chance: Z`.
pipeline::StatusOr<pipeline::Json> EvaluateTfg(const TfgEvalOptions& o, std::string* report);

// The Fréchet distance between Gaussians fitted to the rows of a and b
// (‖μa − μb‖² + tr(Σa + Σb − 2 (Σa^½ Σb Σa^½)^½)), covariances unbiased.
double FrechetDistance(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b);

}  // namespace zsnav::stages
