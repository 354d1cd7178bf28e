#include "models/baselines/savn_net.h"

#include <cmath>

#include "models/baselines/baseline_nav.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

template <typename S>
LearnedLoss<S>::LearnedLoss(int k, int w, pipeline::Rng* rng)
    : steps(k),
      width(w),
      a1(k, 10, w, 2, 1, rng),
      b1(10, 10, w, 2, 1, rng),
      r1(k, 10, w, 1, 1, rng),
      a2(10, 1, w, 2, 2, rng),
      b2(1, 1, w, 2, 2, rng),
      r2(10, 1, w, 1, 1, rng) {
  // Every ReLU starts alive: a dead one at the actor's six features (the
  // causal axis ends with them) would stop the inner step and φ's only
  // gradient for good.
  for (auto* c : {&a1, &b1, &r1, &a2, &b2, &r2}) c->bias.value.setConstant(S(0.1));
}

template <typename S>
std::vector<Param<S>*> LearnedLoss<S>::params() {
  std::vector<Param<S>*> out;
  for (auto* c : {&a1, &b1, &r1, &a2, &b2, &r2}) out.push_back(&c->weight), out.push_back(&c->bias);
  return out;
}

template <typename S>
void LearnedLoss<S>::VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
  a1.VisitParameters(v, Join(p, "block1.conv1")), b1.VisitParameters(v, Join(p, "block1.conv2"));
  r1.VisitParameters(v, Join(p, "block1.downsample"));
  a2.VisitParameters(v, Join(p, "block2.conv1")), b2.VisitParameters(v, Join(p, "block2.conv2"));
  r2.VisitParameters(v, Join(p, "block2.downsample"));
}

template <typename S>
template <typename T>
void LearnedLoss<S>::CopyTo(LearnedLoss<T>* out) const {
  pipeline::Rng rng(0);
  *out = LearnedLoss<T>(steps, width, &rng);
  auto dst = out->params();
  auto src = const_cast<LearnedLoss<S>*>(this)->params();
  for (size_t k = 0; k < src.size(); ++k) dst[k]->value = src[k]->value.template cast<T>();
}

template <typename S>
S LearnedLoss<S>::Loss(const Mat<S>& x, Mat<S>* dx) {
  ZSNAV_CHECK(x.rows() == steps && x.cols() == width) << "LearnedLoss::Loss(): window shape";
  const Mat<S> in = Eigen::Map<const Mat<S>>(x.data(), 1, x.size());  // channel-major: a row per step
  const auto relu = [](const Mat<S>& m) { return Mat<S>(m.cwiseMax(S(0))); };
  const auto mask = [](const Mat<S>& d, const Mat<S>& m) {
    return Mat<S>(d.cwiseProduct(m.unaryExpr([](S v) { return v > 0 ? S(1) : S(0); })));
  };
  typename TemporalConv1d<S>::Cache ca1, cb1, cr1, ca2, cb2, cr2;
  Mat<S> t, z1, z2, res, y1, w1, w2, y;
  a1.Forward(in, &t, &ca1), z1 = relu(t);
  b1.Forward(z1, &t, &cb1), z2 = relu(t);
  r1.Forward(in, &res, &cr1), y1 = relu(z2 + res);
  a2.Forward(y1, &t, &ca2), w1 = relu(t);
  b2.Forward(w1, &t, &cb2), w2 = relu(t);
  r2.Forward(y1, &res, &cr2), y = w2 + res;  // no ReLU on the output (see the header)
  const S loss = std::sqrt(y.squaredNorm() + S(1e-12));
  Mat<S> dsum = y / loss, d, dy1, dr, din;
  b2.Backward(mask(dsum, w2), cb2, &d);
  a2.Backward(mask(d, w1), ca2, &dy1);
  r2.Backward(dsum, cr2, &dr);
  dy1 += dr;
  Mat<S> dsum1 = mask(dy1, y1);
  b1.Backward(mask(dsum1, z2), cb1, &d);
  a1.Backward(mask(d, z1), ca1, &din);
  r1.Backward(dsum1, cr1, &dr);
  din += dr;
  if (dx) *dx = Eigen::Map<const Mat<S>>(din.data(), steps, width);
  return loss;
}

template <typename S>
S InnerLoss(LearnedLoss<S>* phi, const Mat<S>& h, const Mat<S>& w, const Mat<S>& b, Mat<S>* dw, Mat<S>* db,
            Mat<S>* dh) {
  Mat<S> logits = h * w.transpose();
  logits.rowwise() += b.row(0);
  Mat<S> pi = logits;
  for (Eigen::Index r = 0; r < pi.rows(); ++r) {
    const S m = pi.row(r).maxCoeff();
    pi.row(r) = (pi.row(r).array() - m).exp();
    pi.row(r) /= pi.row(r).sum();
  }
  Mat<S> x(h.rows(), h.cols() + pi.cols()), dx;
  x << h, pi;
  const S loss = phi->Loss(x, &dx);
  const Mat<S> dpi = dx.rightCols(pi.cols());
  const Mat<S> dl = pi.cwiseProduct(dpi - (dpi.cwiseProduct(pi).rowwise().sum()).replicate(1, pi.cols()));
  *dw = dl.transpose() * h;
  *db = dl.colwise().sum();
  if (dh) *dh = dx.leftCols(h.cols()) + dl * w;
  return loss;
}

template class LearnedLoss<float>;
template class LearnedLoss<double>;
template void LearnedLoss<float>::CopyTo(LearnedLoss<double>*) const;
template float InnerLoss(LearnedLoss<float>*, const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*,
                         Mat<float>*, Mat<float>*);
template double InnerLoss(LearnedLoss<double>*, const Mat<double>&, const Mat<double>&, const Mat<double>&,
                          Mat<double>*, Mat<double>*, Mat<double>*);

namespace {

// ‖εG‖ of the Hessian-vector differences: DARTS's 1e-2 is for float32;
// in double 1e-5 keeps the truncation error (and ReLU kinks crossed) small.
constexpr double kHvpStep = 1e-5;

struct InnerRecord {
  Mat<float> w, b, window;  // θ^(k) and the K hidden states it acted on
};

struct SavnSlot {
  Mat<float> w, b;  // the adapted actor θ_i
  std::vector<InnerRecord> records;
  Mat<float> window;  // (K, hidden): this segment's hidden states
  int win_len = 0, inner = 0;
  int64_t episode = -1, step = 0;
};

struct SavnState final : NavState {
  Mat<float> h, c;
  std::vector<SavnSlot> slot;
  int K = 1, inner_max = 1;
  int64_t slot_steps = 0, inner_steps = 0;
  double loss_sum = 0;
  int slots() const override { return int(slot.size()); }
  std::unique_ptr<NavState> Clone() const override { return std::make_unique<SavnState>(*this); }

  // A slot's row: w, b, inner_max records (w, b, window; zeros past the
  // taken ones), the window, then episode, step, inner, win_len.
  void Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const override {
    (*out)[prefix + "h"] = h, (*out)[prefix + "c"] = c;
    Mat<float> m(Eigen::Index(slot.size()), Width());
    for (size_t n = 0; n < slot.size(); ++n) {
      std::vector<float> v;
      auto put = [&](const Mat<float>& x) { v.insert(v.end(), x.data(), x.data() + x.size()); };
      const SavnSlot& s = slot[n];
      put(s.w), put(s.b);
      for (int k = 0; k < inner_max; ++k) {
        if (k < int(s.records.size())) {
          put(s.records[size_t(k)].w), put(s.records[size_t(k)].b), put(s.records[size_t(k)].window);
        } else {
          v.insert(v.end(), size_t(s.w.size() + s.b.size() + s.window.size()), 0.0f);
        }
      }
      put(s.window);
      for (double x : {double(s.episode), double(s.step), double(s.inner), double(s.win_len)}) v.push_back(float(x));
      m.row(Eigen::Index(n)) = Eigen::Map<const Vec<float>>(v.data(), Eigen::Index(v.size()));
    }
    (*out)[prefix + "slots"] = m;
  }
  Status Import(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                const std::string& where) override {
    ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "h", where, &h));
    ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "c", where, &c));
    Mat<float> m(Eigen::Index(slot.size()), Width());
    ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "slots", where, &m));
    for (size_t n = 0; n < slot.size(); ++n) {
      const float* v = m.row(Eigen::Index(n)).data();
      auto get = [&](Mat<float>* x) { std::copy(v, v + x->size(), x->data()), v += x->size(); };
      SavnSlot& s = slot[n];
      get(&s.w), get(&s.b);
      std::vector<InnerRecord> recs(size_t(inner_max), InnerRecord{s.w, s.b, s.window});
      for (auto& r : recs) get(&r.w), get(&r.b), get(&r.window);
      get(&s.window);
      s.episode = int64_t(v[0]), s.step = int64_t(v[1]), s.inner = int(v[2]), s.win_len = int(v[3]);
      if (s.inner < 0 || s.inner > inner_max || s.win_len < 0 || s.win_len > K)
        return Status::DataError(where + ": " + prefix + "slots: row " + std::to_string(n) +
                                 ": inner steps or window length out of range");
      s.records.assign(recs.begin(), recs.begin() + s.inner);
    }
    return Status::Ok();
  }

 private:
  Eigen::Index Width() const {
    const SavnSlot& s = slot.at(0);
    const Eigen::Index rec = s.w.size() + s.b.size() + s.window.size();
    return s.w.size() + s.b.size() + inner_max * rec + s.window.size() + 4;
  }
};

// One slot's episode as a rollout saw it: θ^(k) of every segment, the
// window of every inner step (those taken before the rollout included) and
// the rollout rows of each window's steps (-1: an earlier rollout's).
struct Trace {
  std::vector<Mat<float>> w, b, window;
  std::vector<std::vector<int>> window_rows;
  std::vector<int> open_rows;  // the rows of the window being filled
  int64_t episode = 0;
};

struct SavnRollout final : NavRollout {
  BaselineNet<float>::Rollout policy;
  int B = 0, T = 0, n = 0;
  std::vector<Trace> traces;
  std::vector<int> current;  // per slot: its trace, -1 before its first step
  std::vector<int> row_trace, row_seg;  // per row t·B + n
  int steps() const override { return n; }
};

}  // namespace

Json SavnConfigToJson(const SavnConfig& c) {
  return {{"policy", BaselineConfigToJson(c.policy)}, {"inner_every", c.inner_every}, {"inner_max", c.inner_max},
          {"inner_lr", c.inner_lr}};
}

pipeline::StatusOr<SavnConfig> SavnConfigFromJson(const Json& j, const std::string& where) {
  SavnConfig c;
  pipeline::JsonFields f(j, where);
  const Json* pol = f.Sub("policy");
  if (!pol) return Status::DataError(where + ": savn config: 'policy' missing");
  auto p = BaselineConfigFromJson(*pol, where + ": policy");
  if (!p.ok()) return p.status();
  c.policy = p.value();
  f.Get("inner_every", &c.inner_every), f.Get("inner_max", &c.inner_max), f.Get("inner_lr", &c.inner_lr);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  if (c.inner_every < 1 || c.inner_every > 64)
    return Status::InvalidArgument(where + ": savn.inner_every = " + std::to_string(c.inner_every) +
                                   ": expected [1, 64]");
  if (c.inner_max < 0 || c.inner_max > 64)
    return Status::InvalidArgument(where + ": savn.inner_max = " + std::to_string(c.inner_max) + ": expected [0, 64]");
  if (!(c.inner_lr >= 0 && c.inner_lr < 10))
    return Status::InvalidArgument(where + ": savn.inner_lr = " + std::to_string(c.inner_lr) + ": expected [0, 10)");
  if (c.policy.det_width != 0)
    return Status::InvalidArgument(where + ": savn: policy.det_width must be absent (the DETR rows)");
  return c;
}

Json SavnSettingsFor(const std::string& profile) {
  SavnConfig c;  // paper: SAVN's code (6 steps, 4 inner steps, lr 1e-4)
  // SAVN's 1e-4 moves every weight of its net; here only the actor's
  // 6 × (hidden + 1) move, so the small profiles step further.
  if (profile != "paper") c.inner_lr = 1e-2;
  return {{"policy", BaselineSettingsFor(profile)},
          {"inner_every", c.inner_every},
          {"inner_max", c.inner_max},
          {"inner_lr", c.inner_lr}};
}

SavnNet::SavnNet(const SavnConfig& c, pipeline::Rng* init)
    : c_(c), policy_(c.policy, init), loss_(c.inner_every, c.width(), init) {}

void SavnNet::VisitParameters(ParameterVisitor<float>* v) {
  policy_.VisitParameters(v, "policy");
  loss_.VisitParameters(v, "learned_loss");
}

std::unique_ptr<NavState> SavnNet::NewState(int B) const {
  auto s = std::make_unique<SavnState>();
  s->h = Mat<float>::Zero(B, c_.policy.hidden), s->c = s->h;
  s->K = c_.inner_every, s->inner_max = c_.inner_max;
  s->slot.resize(size_t(B));
  for (int n = 0; n < B; ++n) BeginEpisode(n, s.get());
  return s;
}

void SavnNet::BeginEpisode(int slot, NavState* state) const {
  auto* s = static_cast<SavnState*>(state);
  s->h.row(slot).setZero(), s->c.row(slot).setZero();
  SavnSlot& sl = s->slot[size_t(slot)];
  sl.w = policy_.actor.weight.value, sl.b = policy_.actor.bias.value;
  sl.records.clear();
  sl.window = Mat<float>::Zero(c_.inner_every, c_.policy.hidden);
  sl.win_len = 0, sl.inner = 0, sl.episode += 1, sl.step = 0;
}

std::vector<NavStat> SavnNet::TakeStats(NavState* state) const {
  auto* s = static_cast<SavnState*>(state);
  std::vector<NavStat> out = {{"learned_loss", s->loss_sum, s->inner_steps},
                              {"inner_rate", double(s->inner_steps), s->slot_steps}};
  s->loss_sum = 0, s->inner_steps = 0, s->slot_steps = 0;
  return out;
}

void SavnNet::Adapted(const NavState& state, int slot, Mat<float>* w, Mat<float>* b, int* inner) {
  const SavnSlot& sl = static_cast<const SavnState&>(state).slot[size_t(slot)];
  *w = sl.w, *b = sl.b, *inner = sl.inner;
}

std::unique_ptr<NavRollout> SavnNet::NewRollout() const { return std::make_unique<SavnRollout>(); }

void SavnNet::Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const {
  auto* R = static_cast<SavnRollout*>(r);
  policy_.Begin(B, T, &R->policy, same_weights ? &static_cast<const SavnRollout*>(same_weights)->policy : nullptr);
  R->B = B, R->T = T, R->n = 0;
  R->traces.clear(), R->current.assign(size_t(B), -1);
  R->row_trace.assign(size_t(T) * size_t(B), -1), R->row_seg.assign(size_t(T) * size_t(B), 0);
}

void SavnNet::Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const {
  auto* s = static_cast<SavnState*>(state);
  auto* R = static_cast<SavnRollout*>(r);
  const int B = R->B, t = R->n;
  ZSNAV_CHECK_LT(t, R->T) << "SavnNet::Step(): rollout full";
  for (int n = 0; n < B; ++n) {
    SavnSlot& sl = s->slot[size_t(n)];
    int& cur = R->current[size_t(n)];
    if (cur < 0 || R->traces[size_t(cur)].episode != sl.episode) {
      Trace tr;
      tr.episode = sl.episode;
      for (const InnerRecord& rec : sl.records) {
        tr.w.push_back(rec.w), tr.b.push_back(rec.b), tr.window.push_back(rec.window);
        tr.window_rows.push_back(std::vector<int>(size_t(c_.inner_every), -1));
      }
      tr.w.push_back(sl.w), tr.b.push_back(sl.b);
      tr.open_rows.assign(size_t(sl.win_len), -1);
      R->traces.push_back(std::move(tr));
      cur = int(R->traces.size()) - 1;
    }
    Trace& tr = R->traces[size_t(cur)];
    if (sl.win_len == c_.inner_every && sl.inner < c_.inner_max) {  // SAVN's inner step, before acting
      LearnedLoss<float> phi = loss_;
      Mat<float> dw, db;
      s->loss_sum += double(InnerLoss(&phi, sl.window, sl.w, sl.b, &dw, &db));
      s->inner_steps += 1;
      sl.records.push_back({sl.w, sl.b, sl.window});
      tr.window.push_back(sl.window), tr.window_rows.push_back(tr.open_rows), tr.open_rows.clear();
      sl.w -= float(c_.inner_lr) * dw, sl.b -= float(c_.inner_lr) * db;
      tr.w.push_back(sl.w), tr.b.push_back(sl.b);
      sl.inner += 1, sl.win_len = 0;
    }
    R->row_trace[size_t(t * B + n)] = cur;
    R->row_seg[size_t(t * B + n)] = int(tr.w.size()) - 1;
  }
  policy_.Step({in.maps, in.target, in.det, in.prev}, &s->h, &s->c, logits, values, &R->policy);
  for (int n = 0; n < B; ++n) {
    SavnSlot& sl = s->slot[size_t(n)];
    logits->row(n) = s->h.row(n) * sl.w.transpose() + sl.b;  // the adapted actor
    if (sl.inner < c_.inner_max && sl.win_len < c_.inner_every) {
      sl.window.row(sl.win_len++) = s->h.row(n);
      R->traces[size_t(R->current[size_t(n)])].open_rows.push_back(t * B + n);
    }
    sl.step += 1;
  }
  s->slot_steps += B;
  R->n += 1;
}

void SavnNet::Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                       const std::vector<std::vector<uint8_t>>& resets) {
  const auto& R = static_cast<const SavnRollout&>(r);
  const int B = R.B, T = R.n, H = c_.policy.hidden;
  const Eigen::Index rows = Eigen::Index(T) * B;
  const Mat<float>& W = policy_.actor.weight.value;
  // Each row acted with its slot's θ_i: dh through θ_i, not θ.
  Mat<float> dh_extra(rows, H);
  std::vector<std::vector<Mat<float>>> gw(R.traces.size()), gb(R.traces.size());
  for (size_t k = 0; k < R.traces.size(); ++k) {
    gw[k].assign(R.traces[k].w.size(), Mat<float>::Zero(W.rows(), W.cols()));
    gb[k].assign(R.traces[k].w.size(), Mat<float>::Zero(1, W.rows()));
  }
  for (Eigen::Index q = 0; q < rows; ++q) {
    const size_t k = size_t(R.row_trace[size_t(q)]), sg = size_t(R.row_seg[size_t(q)]);
    dh_extra.row(q) = dlogits.row(q) * (R.traces[k].w[sg] - W);
    gw[k][sg].noalias() += dlogits.row(q).transpose() * R.policy.h.row(q);
    gb[k][sg] += dlogits.row(q);
  }
  // Back through each episode's inner steps θ^(j+1) = θ^(j) − lr ∇_θ L_j:
  // G ← G − lr H G, φ and the window's h get −lr ∂(Gᵀ∇_θ L_j). The
  // Baseline's Backward adds Σ dlogitsᵀ h into θ (each θ_i as θ); the
  // chain's difference from that goes in beside it.
  auto phi_params = loss_.params();
  const double lr = c_.inner_lr;
  for (size_t k = 0; k < R.traces.size(); ++k) {
    const Trace& tr = R.traces[k];
    const int segs = int(tr.w.size());
    Mat<double> Gw = gw[k][size_t(segs - 1)].cast<double>(), Gb = gb[k][size_t(segs - 1)].cast<double>();
    Mat<double> sum_w = Gw, sum_b = Gb;
    for (int j = segs - 2; j >= 0; --j) {
      const double norm = std::sqrt(Gw.squaredNorm() + Gb.squaredNorm());
      if (norm > 0 && lr > 0) {
        const double eps = kHvpStep / norm;
        const Mat<double> hw = tr.window[size_t(j)].cast<double>(), w0 = tr.w[size_t(j)].cast<double>(),
                          b0 = tr.b[size_t(j)].cast<double>();
        LearnedLoss<double> plus, minus;
        loss_.CopyTo(&plus), loss_.CopyTo(&minus);
        Mat<double> dwp, dbp, dhp, dwm, dbm, dhm;
        InnerLoss(&plus, hw, Mat<double>(w0 + eps * Gw), Mat<double>(b0 + eps * Gb), &dwp, &dbp, &dhp);
        InnerLoss(&minus, hw, Mat<double>(w0 - eps * Gw), Mat<double>(b0 - eps * Gb), &dwm, &dbm, &dhm);
        const auto pp = plus.params(), pm = minus.params();
        for (size_t i = 0; i < phi_params.size(); ++i)
          phi_params[i]->grad -= (lr * (pp[i]->grad - pm[i]->grad) / (2 * eps)).cast<float>();
        const Mat<double> dh = -lr * (dhp - dhm) / (2 * eps);
        const std::vector<int>& wr = tr.window_rows[size_t(j)];
        for (size_t i = 0; i < wr.size(); ++i)
          if (wr[i] >= 0) dh_extra.row(wr[i]) += dh.row(Eigen::Index(i)).cast<float>();
        Gw -= lr * (dwp - dwm) / (2 * eps);
        Gb -= lr * (dbp - dbm) / (2 * eps);
      }
      Gw += gw[k][size_t(j)].cast<double>(), Gb += gb[k][size_t(j)].cast<double>();
      sum_w += gw[k][size_t(j)].cast<double>(), sum_b += gb[k][size_t(j)].cast<double>();
    }
    policy_.actor.weight.grad += (Gw - sum_w).cast<float>();
    policy_.actor.bias.grad += (Gb - sum_b).cast<float>();
  }
  policy_.Backward(R.policy, dlogits, dvalues, resets, nullptr, &dh_extra);
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeSavnNavNet(const Json& settings, const NavShape& shape,
                                                          pipeline::Rng* init, const std::string& where) {
  if (!settings.is_object() || !settings.contains("policy") || !settings["policy"].is_object())
    return Status::InvalidArgument(where + ": savn settings: expected an object with a 'policy' object, got " +
                                   settings.dump());
  for (const char* k : {"channels", "side", "classes", "attributes", "det_dim", "det_width"})
    if (settings["policy"].contains(k))
      return Status::InvalidArgument(where + ": savn settings: policy." + k +
                                     " is the world's observation size, not a setting");
  Json full = settings;
  full["policy"].update(shape.ToJson());
  auto c = SavnConfigFromJson(full, where);
  if (!c.ok()) return c.status();
  return std::unique_ptr<NavNet>(new SavnNet(c.value(), init));
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadSavnNavNet(const Json& model_config, const std::string& where) {
  auto c = SavnConfigFromJson(model_config, where);
  if (!c.ok()) return c.status();
  pipeline::Rng rng(0);
  return std::unique_ptr<NavNet>(new SavnNet(c.value(), &rng));
}

}  // namespace zsnav::models
