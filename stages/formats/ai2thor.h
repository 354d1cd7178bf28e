// The AI2-THOR offline dataset format of the SAVN / ORG / HOZ / VTNet / GMAN
// code line (see README, "AI2-THOR offline format"), both ways.
//
// Export writes one folder per scene: grid.json, graph.json (networkx
// node-link DiGraph with both "links" and "edges"), visible_object_map.json
// (the world's visibility distance), visible_object_map_1.5.json,
// images.hdf5, depth.hdf5, optimal_action.json, metadata.json and
// zsnav_provenance.json. Import reads such folders (ours, or real SAVN /
// ECCV-VN dumps, which lack masks, depth and metadata) into a zsnav world
// that `zsnav evaluate` and `zsnav export` run on.
//
// Both write under "<out>.partial" and rename at the end: on any error
// nothing is left under the final name.
#pragma once

#include <string>

#include "pipeline/progress.h"
#include "pipeline/status.h"

namespace zsnav::stages {

pipeline::Status ExportAi2thor(const std::string& world_dir, const std::string& out_dir, pipeline::Progress* progress);

// `not_recovered` receives one line: what the source could not give.
pipeline::Status ImportAi2thor(const std::string& in_dir, const std::string& world_dir, std::string* not_recovered);

}  // namespace zsnav::stages
