// The paper's tables from evaluation files (`zsnav table`): one row per
// agent (or ablation), each from the test evaluations of its training seeds
// (`zsnav evaluate --out`, one file a seed; Random: one file of several
// evaluation seeds), per target kind SR and SPL at L ≥ 1:
//   mean ± std      over the files (training seeds), or over a single
//                   file's evaluation seeds
// per L ≥ bucket (1; supp3 also 5):
//   95% interval    a bootstrap over episodes: 1,000 resamples of the
//                   episode list (the same resample for every seed), the
//                   2.5th and 97.5th percentiles of the rows' mean
// beside the paper's numbers (copied as data from its tables, with the
// difference) when the table is one of the paper's. Writes NAME.md and
// NAME.json atomically.
#pragma once

#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct TableRowSpec {
  std::string label;               // "Baseline", "SP", ...
  std::vector<std::string> files;  // evaluation JSONs, one per training seed
};

struct TableOptions {
  std::string name;   // table2 | table3 | ... (the paper's, for its numbers; any other name: none)
  std::string out;    // OUT.md, OUT.json
  std::vector<TableRowSpec> rows;
  int resamples = 1000;
  std::vector<int> buckets = {1};  // L ≥ b rows (supp3: 1 and 5)
  // With a path: the training success rate of every row's seeds on one
  // plot (each evaluation's checkpoint names its run's curves CSV).
  std::string curves;
};

// "Label=file1,file2,..." (what --row takes).
pipeline::StatusOr<TableRowSpec> ParseTableRow(const std::string& s);
// The table as JSON (rows: label, kind, sr, spl, their std, ci95 [lo, hi]
// of each, seeds, episodes, paper values when known); `markdown` gets it printed.
pipeline::StatusOr<pipeline::Json> MakeTable(const TableOptions& opt, std::string* markdown);
// The paper's number of `label` in table `name` for a kind: {sr, sr_std,
// spl, spl_std}; null when the paper has none.
pipeline::Json PaperNumbers(const std::string& name, const std::string& label, const std::string& kind,
                            int min_lstar = 1);

}  // namespace zsnav::stages
