// Finite-difference gradient checks (Ceres gradient_checker, ggml
// test-backend-ops): L = <r, f(x)> for a random probe r, dy = r through
// Backward, then every entry of every checked tensor (inputs and
// parameters) against central differences in double.
//
//   GradCheck gc(options);
//   gc.Check(entries, loss, grads) -> report; report.ok, report.table
//
// `loss()` recomputes L from the current values (forward only); `grads()`
// zeroes and recomputes every analytic gradient. Entries are (name, value,
// analytic gradient) triples of matrices the checker perturbs in place.
#pragma once

#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "models/nn/tensor.h"

namespace zsnav::testing {

using models::Mat;

struct GradCheckOptions {
  double eps = 1e-6;        // relative to max(1, |x|)
  bool precise = false;     // 4-point stencil
  int max_elements = 400;   // per entry; sampled above this
  double tolerance = 1e-6;  // mean asymmetry |a-b|/(|a|+|b|)
  double abs_floor = 1e-8;  // |a|,|b| below this agree: central-difference noise is ~1e-10
  bool skip_kinks = true;   // drop entries whose one-sided slopes disagree
  double kink_ratio = 0.1;
  uint64_t seed = 1;
};

struct GradCheckEntry {
  std::string name;
  Mat<double>* value;
  const Mat<double>* grad;  // analytic, filled by grads()
};

struct GradCheckReport {
  bool ok = true;
  double mean_asymmetry = 0, max_abs_err = 0;
  int checked = 0, kinks = 0;
  std::string table;  // "param index analytic numeric abs_err rel_err", failures first
};

class GradCheck {
 public:
  explicit GradCheck(GradCheckOptions o = {}) : o_(o) {}

  GradCheckReport Check(const std::vector<GradCheckEntry>& entries, const std::function<double()>& loss,
                        const std::function<void()>& grads) const {
    GradCheckReport r;
    grads();
    pipeline::Rng rng(o_.seed);
    double asym_sum = 0;
    char line[256];
    for (const auto& e : entries) {
      const Eigen::Index n = e.value->size();
      for (Eigen::Index k = 0; k < n; ++k)
        if (!std::isfinite(e.grad->data()[k])) {
          r.ok = false;
          r.table += e.name + ": non-finite analytic gradient at " + std::to_string(k) + "\n";
          return r;
        }
      std::vector<Eigen::Index> idx;
      if (n <= o_.max_elements) {
        for (Eigen::Index k = 0; k < n; ++k) idx.push_back(k);
      } else {
        for (int k = 0; k < o_.max_elements; ++k) idx.push_back(Eigen::Index(rng.Below(uint64_t(n))));
      }
      for (Eigen::Index k : idx) {
        double& x = e.value->data()[k];
        const double x0 = x, h = o_.eps * std::max(1.0, std::fabs(x0));
        auto at = [&](double v) {
          x = v;
          return loss();
        };
        const double fp = at(x0 + h), fm = at(x0 - h), f0 = at(x0);
        double num = (fp - fm) / (2 * h);
        if (o_.precise) num = (8 * (fp - fm) - (at(x0 + 2 * h) - at(x0 - 2 * h))) / (12 * h);
        x = x0;
        const double right = (fp - f0) / h, left = (f0 - fm) / h;
        if (o_.skip_kinks && std::fabs(right - left) > o_.kink_ratio * (std::fabs(right) + std::fabs(left)) + 1e-7) {
          ++r.kinks;
          continue;
        }
        const double a = e.grad->data()[k];
        const double err = std::fabs(a - num);
        const double asym = (std::fabs(a) < o_.abs_floor && std::fabs(num) < o_.abs_floor)
                                ? 0.0
                                : err / (std::fabs(a) + std::fabs(num));
        asym_sum += asym;
        r.max_abs_err = std::max(r.max_abs_err, err);
        ++r.checked;
        if (asym > 100 * o_.tolerance && err > 1e-7) {
          std::snprintf(line, sizeof(line), "%-24s %6ld %14.8g %14.8g %10.3g %10.3g\n", e.name.c_str(), long(k), a, num,
                        err, asym);
          r.table += line;
        }
      }
    }
    r.mean_asymmetry = r.checked ? asym_sum / r.checked : 0;
    r.ok = r.ok && r.checked > 0 && r.mean_asymmetry <= o_.tolerance && r.table.empty();
    if (!r.ok)
      r.table = "param                     index       analytic        numeric    abs_err    rel_err\n" + r.table +
                "mean asymmetry " + std::to_string(r.mean_asymmetry) + " over " + std::to_string(r.checked) +
                " entries (" + std::to_string(r.kinks) + " kinks skipped)\n";
    return r;
  }

 private:
  GradCheckOptions o_;
};

// A random matrix in [-1, 1], seeded.
inline Mat<double> RandomMat(int rows, int cols, uint64_t seed, double scale = 1.0) {
  pipeline::Rng r(seed);
  Mat<double> m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = scale * r.Uniform(-1, 1);
  return m;
}

// A module's check: inputs xs, fwd() -> y; back(r) fills dxs (one per
// input) and the module's parameter gradients from dL/dy = r. Every input
// and parameter is checked; the test fails with the checker's table.
template <typename Module>
void CheckModuleGradients(Module* m, std::vector<Mat<double>*> xs, std::vector<Mat<double>>* dxs,
                          const std::function<Mat<double>()>& fwd,
                          const std::function<void(const Mat<double>&)>& back, const char* what,
                          GradCheckOptions opt = {}) {
  const Mat<double> y0 = fwd();
  const Mat<double> r = RandomMat(int(y0.rows()), int(y0.cols()), 77);
  dxs->resize(xs.size());
  std::vector<GradCheckEntry> entries;
  for (size_t i = 0; i < xs.size(); ++i) entries.push_back({"x" + std::to_string(i), xs[i], &(*dxs)[i]});
  for (auto* p : models::CollectParams<double>(m)) entries.push_back({p->name, &p->value, &p->grad});
  auto rep = GradCheck(opt).Check(
      entries, [&] { return (fwd().array() * r.array()).sum(); },
      [&] {
        models::ZeroGrad<double>(m);
        back(r);
      });
  EXPECT_TRUE(rep.ok) << what << "\n" << rep.table;
  EXPECT_GT(rep.checked, 20) << what;
}

}  // namespace zsnav::testing
