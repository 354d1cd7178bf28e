#include "models/baselines/adaptive_actor.h"

#include <cmath>

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

namespace {

// ‖εG‖ of the Hessian-vector differences: DARTS's 1e-2 is for float32;
// in double 1e-5 keeps the truncation error (and ReLU kinks crossed) small.
constexpr double kHvpStep = 1e-5;

struct InnerRecord {
  Mat<float> w, b, window;  // θ^(k) and the K hidden states it acted on
};

struct AdaptiveSlot {
  Mat<float> w, b;    // the adapted actor θ_i
  Mat<float> target;  // (1, target_dim) the episode's target row
  std::vector<InnerRecord> records;
  Mat<float> window;  // (K, hidden): this segment's hidden states
  int win_len = 0, inner = 0;
  int64_t episode = -1, step = 0;
};

struct AdaptiveState final : NavState {
  Mat<float> h, c;
  std::vector<AdaptiveSlot> slot;
  int inner_max = 1;
  int64_t slot_steps = 0, inner_steps = 0;
  double loss_sum = 0;
  int slots() const override { return int(slot.size()); }
  std::unique_ptr<NavState> Clone() const override { return std::make_unique<AdaptiveState>(*this); }

  // A slot's row: w, b, target, inner_max records (w, b, window; zeros past
  // the taken ones), the window, then episode, step, inner, win_len.
  void Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const override {
    (*out)[prefix + "h"] = h, (*out)[prefix + "c"] = c;
    Mat<float> m(Eigen::Index(slot.size()), Width());
    for (size_t n = 0; n < slot.size(); ++n) {
      std::vector<float> v;
      auto put = [&](const Mat<float>& x) { v.insert(v.end(), x.data(), x.data() + x.size()); };
      const AdaptiveSlot& s = slot[n];
      put(s.w), put(s.b), put(s.target);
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
      AdaptiveSlot& s = slot[n];
      get(&s.w), get(&s.b), get(&s.target);
      std::vector<InnerRecord> recs(size_t(inner_max), InnerRecord{s.w, s.b, s.window});
      for (auto& r : recs) get(&r.w), get(&r.b), get(&r.window);
      get(&s.window);
      s.episode = int64_t(v[0]), s.step = int64_t(v[1]), s.inner = int(v[2]), s.win_len = int(v[3]);
      if (s.inner < 0 || s.inner > inner_max || s.win_len < 0 || s.win_len > s.window.rows())
        return Status::DataError(where + ": " + prefix + "slots: row " + std::to_string(n) +
                                 ": inner steps or window length out of range");
      s.records.assign(recs.begin(), recs.begin() + s.inner);
    }
    return Status::Ok();
  }

 private:
  Eigen::Index Width() const {
    const AdaptiveSlot& s = slot.at(0);
    const Eigen::Index rec = s.w.size() + s.b.size() + s.window.size();
    return s.w.size() + s.b.size() + s.target.size() + inner_max * rec + s.window.size() + 4;
  }
};

// One slot's episode as a rollout saw it: θ^(k) of every segment, the
// window of every inner step (those taken before the rollout included) and
// the rollout rows of each window's steps (-1: an earlier rollout's).
struct Trace {
  std::vector<Mat<float>> w, b, window;
  std::vector<std::vector<int>> window_rows;
  std::vector<int> open_rows;  // the rows of the window being filled
  Mat<float> target;
  int64_t episode = 0;
};

struct AdaptiveRollout final : NavRollout {
  BaselineNet<float>::Rollout policy;
  int B = 0, T = 0, n = 0;
  std::vector<Trace> traces;
  std::vector<int> current;  // per slot: its trace, -1 before its first step
  std::vector<int> row_trace, row_seg;  // per row t·B + n
  int steps() const override { return n; }
};

}  // namespace

void AdaptiveToJson(const AdaptiveConfig& c, Json* j) {
  (*j)["policy"] = BaselineConfigToJson(c.policy);
  (*j)["inner_every"] = c.inner_every, (*j)["inner_max"] = c.inner_max, (*j)["inner_lr"] = c.inner_lr;
}

Status AdaptiveFromJson(pipeline::JsonFields* f, AdaptiveConfig* c, const std::string& where) {
  const Json* pol = f->Sub("policy");
  if (!pol) return Status::DataError(where + ": model config: 'policy' missing");
  auto p = BaselineConfigFromJson(*pol, where + ": policy");
  if (!p.ok()) return p.status();
  c->policy = p.value();
  f->Get("inner_every", &c->inner_every), f->Get("inner_max", &c->inner_max), f->Get("inner_lr", &c->inner_lr);
  if (c->inner_every < 1 || c->inner_every > 64)
    return Status::InvalidArgument(where + ": inner_every = " + std::to_string(c->inner_every) + ": expected [1, 64]");
  if (c->inner_max < 0 || c->inner_max > 64)
    return Status::InvalidArgument(where + ": inner_max = " + std::to_string(c->inner_max) + ": expected [0, 64]");
  if (!(c->inner_lr >= 0 && c->inner_lr < 10))
    return Status::InvalidArgument(where + ": inner_lr = " + std::to_string(c->inner_lr) + ": expected [0, 10)");
  return Status::Ok();
}

std::vector<Param<float>*> AdaptiveActorNet::MutableInnerParams() {
  std::vector<Param<float>*> out;
  for (const Param<float>* p : InnerParams()) out.push_back(const_cast<Param<float>*>(p));
  return out;
}

std::unique_ptr<NavState> AdaptiveActorNet::NewState(int B) const {
  auto s = std::make_unique<AdaptiveState>();
  s->h = Mat<float>::Zero(B, a_.policy.hidden), s->c = s->h;
  s->inner_max = a_.inner_max;
  s->slot.resize(size_t(B));
  for (int n = 0; n < B; ++n) BeginEpisode(n, s.get());
  return s;
}

void AdaptiveActorNet::BeginEpisode(int slot, NavState* state) const {
  auto* s = static_cast<AdaptiveState*>(state);
  s->h.row(slot).setZero(), s->c.row(slot).setZero();
  AdaptiveSlot& sl = s->slot[size_t(slot)];
  sl.w = policy_.actor.weight.value, sl.b = policy_.actor.bias.value;
  sl.target = Mat<float>::Zero(1, a_.policy.target_dim());
  sl.records.clear();
  sl.window = Mat<float>::Zero(a_.inner_every, a_.policy.hidden);
  sl.win_len = 0, sl.inner = 0, sl.episode += 1, sl.step = 0;
}

std::vector<NavStat> AdaptiveActorNet::TakeStats(NavState* state) const {
  auto* s = static_cast<AdaptiveState*>(state);
  std::vector<NavStat> out = {{"inner_loss", s->loss_sum, s->inner_steps},
                              {"inner_rate", double(s->inner_steps), s->slot_steps}};
  s->loss_sum = 0, s->inner_steps = 0, s->slot_steps = 0;
  return out;
}

void AdaptiveActorNet::Adapted(const NavState& state, int slot, Mat<float>* w, Mat<float>* b, int* inner) {
  const AdaptiveSlot& sl = static_cast<const AdaptiveState&>(state).slot[size_t(slot)];
  *w = sl.w, *b = sl.b, *inner = sl.inner;
}

std::unique_ptr<NavRollout> AdaptiveActorNet::NewRollout() const { return std::make_unique<AdaptiveRollout>(); }

void AdaptiveActorNet::Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const {
  auto* R = static_cast<AdaptiveRollout*>(r);
  policy_.Begin(B, T, &R->policy,
                same_weights ? &static_cast<const AdaptiveRollout*>(same_weights)->policy : nullptr);
  R->B = B, R->T = T, R->n = 0;
  R->traces.clear(), R->current.assign(size_t(B), -1);
  R->row_trace.assign(size_t(T) * size_t(B), -1), R->row_seg.assign(size_t(T) * size_t(B), 0);
}

void AdaptiveActorNet::Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values,
                            NavRollout* r) const {
  auto* s = static_cast<AdaptiveState*>(state);
  auto* R = static_cast<AdaptiveRollout*>(r);
  const int B = R->B, t = R->n;
  ZSNAV_CHECK_LT(t, R->T) << "AdaptiveActorNet::Step(): rollout full";
  for (int n = 0; n < B; ++n) {
    AdaptiveSlot& sl = s->slot[size_t(n)];
    if (sl.step == 0) sl.target = in.target->row(n);
    int& cur = R->current[size_t(n)];
    if (cur < 0 || R->traces[size_t(cur)].episode != sl.episode) {
      Trace tr;
      tr.episode = sl.episode, tr.target = sl.target;
      for (const InnerRecord& rec : sl.records) {
        tr.w.push_back(rec.w), tr.b.push_back(rec.b), tr.window.push_back(rec.window);
        tr.window_rows.push_back(std::vector<int>(size_t(a_.inner_every), -1));
      }
      tr.w.push_back(sl.w), tr.b.push_back(sl.b);
      tr.open_rows.assign(size_t(sl.win_len), -1);
      R->traces.push_back(std::move(tr));
      cur = int(R->traces.size()) - 1;
    }
    Trace& tr = R->traces[size_t(cur)];
    if (sl.win_len == a_.inner_every && sl.inner < a_.inner_max) {  // the inner step, before acting
      Mat<double> dw, db;
      s->loss_sum += InnerLoss(sl.target.cast<double>(), sl.window.cast<double>(), sl.w.cast<double>(),
                               sl.b.cast<double>(), &dw, &db, nullptr, nullptr);
      s->inner_steps += 1;
      sl.records.push_back({sl.w, sl.b, sl.window});
      tr.window.push_back(sl.window), tr.window_rows.push_back(tr.open_rows), tr.open_rows.clear();
      sl.w -= (a_.inner_lr * dw).cast<float>(), sl.b -= (a_.inner_lr * db).cast<float>();
      tr.w.push_back(sl.w), tr.b.push_back(sl.b);
      sl.inner += 1, sl.win_len = 0;
    }
    R->row_trace[size_t(t * B + n)] = cur;
    R->row_seg[size_t(t * B + n)] = int(tr.w.size()) - 1;
  }
  Mat<float> det;
  DetInput(in, &det);
  policy_.Step({in.maps, in.target, &det, in.prev}, &s->h, &s->c, logits, values, &R->policy);
  for (int n = 0; n < B; ++n) {
    AdaptiveSlot& sl = s->slot[size_t(n)];
    logits->row(n) = s->h.row(n) * sl.w.transpose() + sl.b;  // the adapted actor
    if (sl.inner < a_.inner_max && sl.win_len < a_.inner_every) {
      sl.window.row(sl.win_len++) = s->h.row(n);
      R->traces[size_t(R->current[size_t(n)])].open_rows.push_back(t * B + n);
    }
    sl.step += 1;
  }
  s->slot_steps += B;
  R->n += 1;
}

void AdaptiveActorNet::Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                                const std::vector<std::vector<uint8_t>>& resets) {
  const auto& R = static_cast<const AdaptiveRollout&>(r);
  const int B = R.B, T = R.n, H = a_.policy.hidden;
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
  // G ← G − lr H G; φ and the window's h get −lr ∂(Gᵀ∇_θ L_j). The
  // Baseline's Backward adds Σ dlogitsᵀ h into θ (each θ_i as θ); the
  // chain's difference from that goes in beside it.
  std::vector<Param<float>*> phi = MutableInnerParams();
  const double lr = a_.inner_lr;
  for (size_t k = 0; k < R.traces.size(); ++k) {
    const Trace& tr = R.traces[k];
    const int segs = int(tr.w.size());
    const Mat<double> target = tr.target.cast<double>();
    Mat<double> Gw = gw[k][size_t(segs - 1)].cast<double>(), Gb = gb[k][size_t(segs - 1)].cast<double>();
    Mat<double> sum_w = Gw, sum_b = Gb;
    for (int j = segs - 2; j >= 0; --j) {
      const double norm = std::sqrt(Gw.squaredNorm() + Gb.squaredNorm());
      if (norm > 0 && lr > 0) {
        const double eps = kHvpStep / norm;
        const Mat<double> hw = tr.window[size_t(j)].cast<double>(), w0 = tr.w[size_t(j)].cast<double>(),
                          b0 = tr.b[size_t(j)].cast<double>();
        std::vector<Mat<double>> pp, pm;
        for (const Param<float>* p : phi) {
          pp.push_back(Mat<double>::Zero(p->value.rows(), p->value.cols()));
          pm.push_back(pp.back());
        }
        Mat<double> dwp, dbp, dhp, dwm, dbm, dhm;
        InnerLoss(target, hw, w0 + eps * Gw, b0 + eps * Gb, &dwp, &dbp, &dhp, &pp);
        InnerLoss(target, hw, w0 - eps * Gw, b0 - eps * Gb, &dwm, &dbm, &dhm, &pm);
        for (size_t i = 0; i < phi.size(); ++i) phi[i]->grad -= (lr * (pp[i] - pm[i]) / (2 * eps)).cast<float>();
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

}  // namespace zsnav::models
