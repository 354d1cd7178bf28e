// Benchmarks (never timed tests): each prints figures, the headline last.
#pragma once

#include <string>

#include "data/store/nav_data.h"
#include "pipeline/status.h"

namespace zsnav::stages {

// Renders every state of one generated scene at size x size with `threads`
// renderers (one OSMesa context each); prints `render_fps: X` (frame sets of
// RGB + depth + instance ids, read back to host memory, per second).
pipeline::Status BenchRender(const std::string& family, int size, int threads, int max_frames, int batch);
// The state graph of thor's first paper-profile test kitchen, with one
// known target (class Targets(thor, known)[0]) whose success states are
// one cell's 16 states; room type 0.
data::NavData BenchNavScene();
// Random actions in the offline environment; prints `env_steps_per_s: X`.
pipeline::Status BenchEnv(int64_t steps);
// The NN core on one core; prints gemm_gflops, conv_fwd_efficiency,
// baseline_train_steps_per_s, LSTM and GCN timings per backend.
pipeline::Status BenchNn();
// ResNet-18 in zsnav and in OpenCV's dnn (same weights, via Darknet files):
// prints backbone_ms, opencv_dnn_ms and last backbone_vs_opencv.
pipeline::Status BenchBackbone(int reps);
// A3C training of `model` at `profile`'s sizes (paper: 512x7x7 maps, 20
// known classes, d 256, LSTM 512) on `scenes` copies of a paper-size
// generated room with random maps and detections (each its own draws),
// `workers` threads of `envs` environments, the observations in memory or
// streamed from HDF5 files written under `tmp` (removed afterwards);
// prints peak_rss_mb and last train_steps_per_s (environment steps of all
// workers per second, after a warm-up).
struct BenchTrainOptions {
  std::string model = "baseline", profile = "paper", obs = "memory", tmp = "/tmp/zsnav-bench-train";
  std::string gemm = "fp32";  // fp32 | bf16 (TrainOptions::gemm), or both: fp32 then bf16 in one run
  int workers = 2, envs = 0, scenes = 1;
  int64_t steps = 40000;
};
pipeline::Status BenchTrain(const BenchTrainOptions& o);
// The TFG at `profile`'s sizes with `threads` intra-op threads; prints per
// mode the train step, the UNet's prediction with and without its backward
// and tfg_<mode>_sampled_images_per_s, then last tfg_train_steps_per_s.
pipeline::Status BenchTfg(const std::string& profile, int threads, int reps);
// The UOI's forward per state and class at the tiny, default and paper
// sizes, one thread; prints uoi_<profile>_forward_ms, last uoi_forward_ms (paper).
pipeline::Status BenchUoi(int reps);

}  // namespace zsnav::stages
