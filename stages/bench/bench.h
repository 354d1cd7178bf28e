// Benchmarks (never timed tests): each prints figures, the headline last.
#pragma once

#include <string>

#include "pipeline/status.h"

namespace zsnav::stages {

// Renders every state of one generated scene at size x size with `threads`
// renderers (one OSMesa context each); prints `render_fps: X` (frame sets of
// RGB + depth + instance ids, read back to host memory, per second).
pipeline::Status BenchRender(const std::string& family, int size, int threads, int max_frames, int batch);
// Random actions in the offline environment; prints `env_steps_per_s: X`.
pipeline::Status BenchEnv(int64_t steps);
// The NN core on one core; prints gemm_gflops, conv_fwd_efficiency,
// baseline_train_steps_per_s, LSTM and GCN timings per backend.
pipeline::Status BenchNn();
// ResNet-18 in zsnav and in OpenCV's dnn (same weights, via Darknet files):
// prints backbone_ms, opencv_dnn_ms and last backbone_vs_opencv.
pipeline::Status BenchBackbone(int reps);

}  // namespace zsnav::stages
