// `zsnav report` (make report): one page, $(WORLD)/report/README.md, that
// says whether the paper's claims hold on this world. It reads what the
// other commands wrote and computes nothing it could not check:
//  - the claims, each from the tables present (tables/NAME.json): LWMCM −
//    Baseline on unknown and unseen targets (Table 2 or 3), known SR within
//    2 points, each module adding (Table 4's order), each loss and
//    meta-learning helping (Table 5), the UOI against its ground truth
//    (supplementary Table 2), ours beside the paper's difference, with a
//    verdict: "holds" (same sign and the 95% bootstrap intervals apart),
//    "same sign, within the intervals", or "does not hold";
//  - every table (tables/NAME.md, the paper's numbers and the difference in it);
//  - the figures present (learning curves, UOI ISR, TFG sheets, Fig. 7
//    panels drawn from trajectory files when given);
//  - the world and profile, each artifact's stage, fingerprint and settings
//    hash, the machine, and the time every stage took (timings.json, which
//    `zsnav tally` keeps, and each training run's curves).
#pragma once

#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct ReportOptions {
  std::string world;
  std::string out;  // the folder (default WORLD/report): README.md, report.json, figures drawn
  // `zsnav evaluate --trajectories` files of two agents on the same episodes
  // (the Baseline's, then LWMCM's): Fig. 7 panels of a few episodes.
  std::vector<std::string> trajectories;
  int figures = 3;  // episodes drawn
};

// Writes README.md and report.json into opt.out (atomically) and returns
// the JSON; `markdown` gets the page.
pipeline::StatusOr<pipeline::Json> WriteReport(const ReportOptions& opt, std::string* markdown);

// A claim's verdict from our difference (a − b) and the paper's, with the
// two rows' 95% intervals: "holds", "same sign, within the intervals" or
// "does not hold" (public for tests).
std::string ClaimVerdict(double ours, double paper, const double a_ci[2], const double b_ci[2]);

// Where `zsnav tally` records each stage's last run: WORLD/timings.json,
// {stage: {seconds, made, up_to_date, finished}}, rewritten atomically.
std::string TimingsPath(const std::string& world);
pipeline::Status RecordStageTime(const std::string& world, const std::string& stage, double seconds, long made,
                                 long up_to_date);

}  // namespace zsnav::stages
