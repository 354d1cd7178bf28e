// `zsnav bench tfg`: the target feature generator at a profile's sizes
// (TfgSettings, CropsSettings' side) on random images and attributes:
// training steps per second, the UNet's forward and backward apart, and
// images sampled per second in both conditioning modes; the stage's time at
// the profile's steps estimated from the measured rate.
#include <cstdio>

#include "models/nn/optim.h"
#include "stages/bench/bench.h"
#include "stages/bench/timing.h"
#include "stages/pretrain/tfg_stage.h"

namespace zsnav::stages {

pipeline::Status BenchTfg(const std::string& profile, int threads, int reps) {
  const TfgSettings ts = TfgSettings::ForProfile(profile);
  const int side = CropsSettings::ForProfile(profile).side, A = 39;
  models::IntraOpThreads intra(threads);
  std::printf("profile %s: side %d, base %d, %zu levels, emb %d, batch %d, %d threads\n", profile.c_str(), side,
              ts.base, ts.mults.size(), ts.emb, ts.batch, threads);
  double train_s = 0;
  for (const char* mode : {"composable", "joint"}) {
    TfgSettings m = ts;
    m.mode = mode;
    pipeline::Rng rng(1);
    models::Tfg<float> g(m.ModelConfig(side, A), &rng);
    models::Mat<float> x(ts.batch, 3 * side * side);
    for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = float(rng.Uniform(-1, 1));
    std::vector<uint8_t> attrs(size_t(ts.batch) * A, 0);
    for (size_t i = 0; i < attrs.size(); ++i) attrs[i] = rng.Uniform() < 0.15;
    models::AdamOptions ao;
    ao.lr = ts.lr, ao.eps = 1e-8, ao.amsgrad = false;
    models::Adam<float> adam(models::CollectParams<float>(&g), ao);
    const double step = MedianSeconds(
        [&] {
          models::ZeroGrad<float>(&g);
          g.TrainBatch(x, attrs, ts.drop, &rng);
          adam.Step();
        },
        reps);
    // The UNet alone: the prediction, then the prediction with its backward.
    models::Mat<float> cond = models::Mat<float>::Zero(ts.batch, A), eps;
    const std::vector<int> t(size_t(ts.batch), 500);
    const std::vector<uint8_t> null(size_t(ts.batch), 0);
    const double fwd = MedianSeconds([&] { g.Predict(x, t, cond, null, &eps, nullptr); }, reps);
    const double fwd_bwd = MedianSeconds(
        [&] {
          models::Tfg<float>::Cache c;
          g.Predict(x, t, cond, null, &eps, &c);
          g.Backward(eps, c);
        },
        reps);
    // Sampling K images of a class with 6 attributes.
    std::vector<uint8_t> a(A, 0);
    for (int k : {1, 6, 9, 17, 24, 30}) a[size_t(k)] = 1;
    const double sample = MedianSeconds([&] { g.Sample(a, ts.images_per_class, ts.sample_steps, ts.guidance, &rng); },
                                        std::max(1, reps / 4));
    std::printf("%s: train step %.1f ms (prediction %.1f ms, with backward %.1f ms), %d images in %.2f s\n", mode,
                step * 1e3, fwd * 1e3, fwd_bwd * 1e3, ts.images_per_class, sample);
    std::printf("tfg_%s_sampled_images_per_s: %.2f\n", mode, ts.images_per_class / sample);
    if (m.mode == ts.mode) train_s = step;
  }
  std::printf("tfg stage at %s (%d steps): about %.1f min\n", profile.c_str(), ts.steps, ts.steps * train_s / 60);
  std::printf("tfg_train_steps_per_s: %.2f\n", 1 / train_s);
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
