#include "models/lwmcm/lwmcm_net.h"

#include <deque>

#include "models/baselines/baseline_nav.h"
#include "models/lwmcm/object_graph.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

namespace {

constexpr int kDone = 5;

// One environment slot: its episode buffer, adapted α_i and β_i, and the
// window of graphs its L_cca reads.
struct Slot {
  Mat<float> sum, last_pose;  // (I, d), (I, 4)
  std::vector<float> count;   // per class, observations this episode
  Mcfm<float> alpha;          // α_i (values) and the inner step's gradients
  Mat<float> beta;            // β_i: W_G (g, d)
  std::deque<Mat<float>> win_adj, win_v;
  int64_t episode = 0, step = 0;
};

struct LwmcmState final : NavState {
  Mat<float> h, c;
  std::vector<Slot> slot;
  InnerStats stats;
  // Reptile: Σ (α − α_i) of the episodes finished since the last step, and their count.
  std::vector<Mat<float>> reptile;
  int64_t reptile_n = 0;
  int slots() const override { return int(slot.size()); }
  std::unique_ptr<NavState> Clone() const override { return std::make_unique<LwmcmState>(*this); }

  // Every slot as one float row: sum, last_pose, count, α_i, β_i, the
  // window (padded to its capacity), episode, step, window length.
  void Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const override {
    (*out)[prefix + "h"] = h, (*out)[prefix + "c"] = c;
    std::vector<std::vector<float>> rows;
    for (const Slot& s : slot) rows.push_back(Flatten(s));
    Mat<float> m(Eigen::Index(rows.size()), rows.empty() ? 0 : Eigen::Index(rows[0].size()));
    for (size_t n = 0; n < rows.size(); ++n)
      m.row(Eigen::Index(n)) = Eigen::Map<const Vec<float>>(rows[n].data(), Eigen::Index(rows[n].size()));
    (*out)[prefix + "slots"] = m;
  }
  Status Import(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                const std::string& where) override {
    ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "h", where, &h));
    ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "c", where, &c));
    auto it = in.find(prefix + "slots");
    const Eigen::Index width = slot.empty() ? 0 : Eigen::Index(Flatten(slot[0]).size());
    if (it == in.end() || it->second.rows() != Eigen::Index(slot.size()) || it->second.cols() != width)
      return Status::DataError(where + ": " + prefix + "slots: expected (" + std::to_string(slot.size()) + ", " +
                               std::to_string(width) + ")");
    for (size_t n = 0; n < slot.size(); ++n) Unflatten(it->second.row(Eigen::Index(n)).data(), &slot[n]);
    return Status::Ok();
  }

  int window = 1;  // the window's capacity

 private:
  std::vector<float> Flatten(const Slot& s) const {
    std::vector<float> v;
    auto put = [&](const Mat<float>& m) { v.insert(v.end(), m.data(), m.data() + m.size()); };
    put(s.sum), put(s.last_pose);
    v.insert(v.end(), s.count.begin(), s.count.end());
    for (const auto* p : s.alpha.weights()) put(p->value);
    put(s.beta);
    const Eigen::Index n = s.sum.rows() + 1;
    for (int k = 0; k < window; ++k) {
      if (k < int(s.win_adj.size())) {
        put(s.win_adj[size_t(k)]), put(s.win_v[size_t(k)]);
      } else {
        v.insert(v.end(), size_t(n * n + n * s.sum.cols()), 0.0f);
      }
    }
    v.push_back(float(s.episode)), v.push_back(float(s.step)), v.push_back(float(s.win_adj.size()));
    return v;
  }
  void Unflatten(const float* v, Slot* s) const {
    auto get = [&](Mat<float>* m) { std::copy(v, v + m->size(), m->data()), v += m->size(); };
    get(&s->sum), get(&s->last_pose);
    std::copy(v, v + s->count.size(), s->count.begin()), v += s->count.size();
    for (auto* p : s->alpha.weights()) get(&p->value);
    get(&s->beta);
    const Eigen::Index n = s->sum.rows() + 1;
    std::vector<Mat<float>> adj(size_t(window), Mat<float>(n, n)), feat(size_t(window), Mat<float>(n, s->sum.cols()));
    for (int k = 0; k < window; ++k) get(&adj[size_t(k)]), get(&feat[size_t(k)]);
    s->episode = int64_t(v[0]), s->step = int64_t(v[1]);
    const int len = int(v[2]);
    s->win_adj.assign(adj.begin(), adj.begin() + len), s->win_v.assign(feat.begin(), feat.begin() + len);
  }
};

// A non-meta ablation's inner loss, recomputed on the shared weights.
struct McfmRecord {
  Mat<float> fk, p, ft;
  std::vector<int> present, absent;
};
struct CcaRecord {
  std::deque<Mat<float>> adj, feat;
  uint64_t seed = 0;
};

struct LwmcmRollout final : NavRollout {
  BaselineNet<float>::Rollout policy;
  int B = 0, T = 0, n = 0;
  std::vector<graph::SpMat> a;  // per step: Â of the B slots' graphs, block-diagonal
  std::vector<Mat<float>> v, pre;  // per step: (B(I+1), d) nodes, (B(I+1), g) before the ReLU
  std::vector<Mat<float>> beta, w3;  // per step and slot: β_i, α_i's W_R3
  Mat<float> ft, attrs;  // (T·B, d) f_t, (T·B, attributes) for tfg_uoi false
  std::vector<uint8_t> unlabeled;  // per step and slot
  std::vector<McfmRecord> mcfm;
  std::vector<CcaRecord> cca;
  std::vector<Mat<float>> reptile;  // Σ (α − α_i) over the episodes that ended in it
  int steps() const override { return n; }
};

uint64_t AugmentSeed(uint64_t seed, int slot, int64_t episode, int64_t step) {
  return pipeline::SplitSeed(seed, "lwmcm-cca",
                             (uint64_t(slot) << 48) ^ (uint64_t(episode) << 16) ^ uint64_t(step));
}

}  // namespace

Json LwmcmConfigToJson(const LwmcmConfig& c) {
  return {{"policy", BaselineConfigToJson(c.policy)},
          {"gcn_out", c.gcn_out},
          {"proximity", c.proximity},
          {"cca_window", c.cca_window},
          {"edge_drop", c.edge_drop},
          {"feature_mask", c.feature_mask},
          {"eta", c.eta},
          {"lambda1", c.lambda1},
          {"lambda2", c.lambda2},
          {"cls_threshold", c.cls_threshold},
          {"done_reminder", c.done_reminder},
          {"mcfm", c.mcfm},
          {"mogl", c.mogl},
          {"l_mcfm", c.l_mcfm},
          {"l_cca", c.l_cca},
          {"meta_mcfm", c.meta_mcfm},
          {"meta_mogl", c.meta_mogl},
          {"tfg_uoi", c.tfg_uoi},
          {"alpha_outer", c.alpha_outer},
          {"seed", c.seed}};
}

pipeline::StatusOr<LwmcmConfig> LwmcmConfigFromJson(const Json& j, const std::string& where) {
  LwmcmConfig c;
  pipeline::JsonFields f(j, where);
  const Json* pol = f.Sub("policy");
  if (!pol) return Status::DataError(where + ": lwmcm config: 'policy' missing");
  auto p = BaselineConfigFromJson(*pol, where + ": policy");
  if (!p.ok()) return p.status();
  c.policy = p.value();
  f.Get("gcn_out", &c.gcn_out), f.Get("proximity", &c.proximity), f.Get("cca_window", &c.cca_window);
  f.Get("edge_drop", &c.edge_drop), f.Get("feature_mask", &c.feature_mask), f.Get("eta", &c.eta);
  f.Get("lambda1", &c.lambda1), f.Get("lambda2", &c.lambda2), f.Get("cls_threshold", &c.cls_threshold);
  f.Get("done_reminder", &c.done_reminder), f.Get("mcfm", &c.mcfm), f.Get("mogl", &c.mogl);
  f.Get("l_mcfm", &c.l_mcfm), f.Get("l_cca", &c.l_cca), f.Get("meta_mcfm", &c.meta_mcfm);
  f.Get("meta_mogl", &c.meta_mogl), f.Get("tfg_uoi", &c.tfg_uoi), f.Get("seed", &c.seed);
  f.Get("alpha_outer", &c.alpha_outer);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  auto bad = [&](const std::string& field, const std::string& value, const std::string& range) {
    return Status::InvalidArgument(where + ": lwmcm." + field + " = " + value + ": expected " + range);
  };
  if (c.alpha_outer != "none" && c.alpha_outer != "reptile")
    return bad("alpha_outer", "'" + c.alpha_outer + "'", "none | reptile");
  if (c.gcn_out < 1) return bad("gcn_out", std::to_string(c.gcn_out), ">= 1");
  if (c.cca_window < 1) return bad("cca_window", std::to_string(c.cca_window), ">= 1");
  if (!(c.proximity >= 0)) return bad("proximity", std::to_string(c.proximity), ">= 0 (m)");
  for (auto [k, v] : {std::pair{"edge_drop", c.edge_drop}, std::pair{"feature_mask", c.feature_mask},
                      std::pair{"cls_threshold", c.cls_threshold}})
    if (!(v >= 0 && v < 1)) return bad(k, std::to_string(v), "[0, 1)");
  for (auto [k, v] : {std::pair{"eta", c.eta}, std::pair{"lambda1", c.lambda1}, std::pair{"lambda2", c.lambda2},
                      std::pair{"done_reminder", c.done_reminder}})
    if (!(v >= 0 && v < 1e3)) return bad(k, std::to_string(v), "[0, 1000)");
  if (c.policy.det_dim < 1) return bad("policy.det_dim", std::to_string(c.policy.det_dim), ">= 1 (a detector)");
  if (c.policy.det_width == 0) c.policy.det_width = c.relation_width();  // a fresh net: derived
  if (c.policy.det_width != c.relation_width())
    return bad("policy.det_width", std::to_string(c.policy.det_width),
               std::to_string(c.relation_width()) + " ((classes + 1) × node width)");
  return c;
}

Json LwmcmSettingsFor(const std::string& profile) {
  Json pol = BaselineSettingsFor(profile);
  LwmcmConfig c;  // paper: λ1 = λ2 = 1e-4 as the paper's Algorithm 1
  if (profile == "tiny") {
    c.gcn_out = 8, c.cca_window = 4, c.lambda1 = 1e-3, c.lambda2 = 1e-3;
  } else if (profile == "default") {
    c.gcn_out = 16, c.cca_window = 8, c.lambda1 = 1e-3, c.lambda2 = 1e-3;
  } else {
    c.gcn_out = 64;
  }
  Json j = LwmcmConfigToJson(c);
  j["policy"] = pol;
  return j;
}

LwmcmNet::LwmcmNet(const LwmcmConfig& c, pipeline::Rng* init)
    : c_(c),
      policy_(c.policy, init),
      mcfm_(c.dim(), kPosDim, init),
      w_g_(c.dim(), c.gcn_out, init, /*bias=*/false),
      attr_(std::max(1, c.policy.attributes), c.dim(), init) {}

NavShape LwmcmNet::shape() const { return ShapeOf(c_.policy); }

void LwmcmNet::VisitParameters(ParameterVisitor<float>* v) {
  policy_.VisitParameters(v, "policy");
  mcfm_.VisitParameters(v, "mcfm");
  if (c_.mogl) w_g_.VisitParameters(v, "mogl.w_g");
  if (!c_.tfg_uoi) attr_.VisitParameters(v, "attribute_target");
}

std::unique_ptr<NavState> LwmcmNet::NewState(int B) const {
  auto s = std::make_unique<LwmcmState>();
  s->h = Mat<float>::Zero(B, c_.policy.hidden), s->c = s->h;
  s->window = c_.cca_window;
  s->slot.resize(size_t(B));
  for (int n = 0; n < B; ++n) {
    s->slot[size_t(n)].episode = -1;
    BeginEpisode(n, s.get());
  }
  return s;
}

void LwmcmNet::BeginEpisode(int slot, NavState* state) const {
  auto* s = static_cast<LwmcmState*>(state);
  s->h.row(slot).setZero(), s->c.row(slot).setZero();
  Slot& sl = s->slot[size_t(slot)];
  const int I = c_.classes(), d = c_.dim();
  if (c_.alpha_outer == "reptile" && sl.episode >= 0) {  // the episode that ends: its α − α_i
    const auto a = mcfm_.weights();
    const auto ai = sl.alpha.weights();
    if (s->reptile.empty())
      for (const auto* p : a) s->reptile.push_back(Mat<float>::Zero(p->value.rows(), p->value.cols()));
    for (size_t k = 0; k < a.size(); ++k) s->reptile[k] += a[k]->value - ai[k]->value;
    s->reptile_n += 1;
  }
  sl.sum = Mat<float>::Zero(I, d), sl.last_pose = Mat<float>::Zero(I, 4);
  sl.count.assign(size_t(I), 0.0f);
  sl.alpha = mcfm_;
  sl.beta = w_g_.weight.value;
  sl.win_adj.clear(), sl.win_v.clear();
  sl.episode += 1, sl.step = 0;
}

std::unique_ptr<NavRollout> LwmcmNet::NewRollout() const { return std::make_unique<LwmcmRollout>(); }

void LwmcmNet::Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const {
  auto* R = static_cast<LwmcmRollout*>(r);
  policy_.Begin(B, T, &R->policy, same_weights ? &static_cast<const LwmcmRollout*>(same_weights)->policy : nullptr);
  R->B = B, R->T = T, R->n = 0;
  R->a.assign(size_t(T), graph::SpMat()), R->v.assign(size_t(T), Mat<float>()), R->pre.assign(size_t(T), Mat<float>());
  R->beta.assign(size_t(T) * size_t(B), Mat<float>()), R->w3.assign(size_t(T) * size_t(B), Mat<float>());
  R->ft = Mat<float>::Zero(Eigen::Index(T) * B, c_.dim());
  R->attrs = Mat<float>::Zero(Eigen::Index(T) * B, std::max(1, c_.policy.attributes));
  R->unlabeled.assign(size_t(T) * size_t(B), 0);
  R->mcfm.clear(), R->cca.clear(), R->reptile.clear();
}

void LwmcmNet::Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const {
  auto* s = static_cast<LwmcmState*>(state);
  auto* R = static_cast<LwmcmRollout*>(r);
  const int B = R->B, I = c_.classes(), d = c_.dim(), t = R->n, dr = d + 5, N = I + 1;
  ZSNAV_CHECK_LT(t, R->T) << "LwmcmNet::Step(): rollout full";
  ZSNAV_CHECK(in.pose && (in.uoi || !c_.tfg_uoi)) << "LwmcmNet::Step(): needs the pose and the UOI buffers";
  ZSNAV_CHECK(in.det->cols() == I * dr && in.det->rows() == B) << "LwmcmNet::Step(): detections shape";
  // Episodes that ended before this step (always right before it: a
  // checkpoint, between rollouts, never holds one).
  if (s->reptile_n > 0) {
    if (R->reptile.empty()) {
      R->reptile = s->reptile;
    } else {
      for (size_t k = 0; k < R->reptile.size(); ++k) R->reptile[k] += s->reptile[k];
    }
    s->reptile.clear(), s->reptile_n = 0;
  }
  Mat<float> v(Eigen::Index(B) * N, d), xw(c_.mogl ? Eigen::Index(B) * N : 0, c_.gcn_out);
  std::vector<graph::SpMat> blocks(static_cast<size_t>(B));
  std::vector<float> score(size_t(B), 0.0f);
  const int A = c_.policy.attributes;
  for (int n = 0; n < B; ++n) {
    Slot& sl = s->slot[size_t(n)];
    const float* det = in.det->row(n).data();
    const float* pose = in.pose->row(n).data();
    std::vector<uint8_t> in_view(static_cast<size_t>(I)), seen(static_cast<size_t>(I));
    for (int c = 0; c < I; ++c) {
      in_view[size_t(c)] = det[c * dr + d + 4] > 0;
      if (in_view[size_t(c)]) {
        sl.sum.row(c) += Eigen::Map<const Vec<float>>(det + c * dr, d);
        sl.count[size_t(c)] += 1;
        sl.last_pose.row(c) = Eigen::Map<const Vec<float>>(pose, 4);
      }
      seen[size_t(c)] = sl.count[size_t(c)] > 0;
    }
    Mat<float> fk = Mat<float>::Zero(I, d), p = Mat<float>::Zero(I, kPosDim);
    std::vector<int> present, absent;
    for (int c = 0; c < I; ++c) {
      if (!seen[size_t(c)]) continue;
      fk.row(c) = sl.sum.row(c) / sl.count[size_t(c)];
      EgocentricPosition(pose, sl.last_pose.row(c).data(), p.row(c).data());
      (in_view[size_t(c)] ? present : absent).push_back(c);
    }
    const int q = t * B + n;
    const bool unlabeled = (*in.target)(n, I) > 0.5f;
    R->unlabeled[size_t(q)] = unlabeled;
    Mat<float> ft = Mat<float>::Zero(1, d);
    float cls = 0;
    if (unlabeled && c_.tfg_uoi) {
      cls = (*in.uoi)(n, 0);
      ft = in.uoi->row(n).tail(d);
    } else if (unlabeled) {
      Mat<float> a = A > 0 ? Mat<float>(in.target->row(n).tail(A)) : Mat<float>::Zero(1, 1);
      R->attrs.row(q) = a;
      attr_.Forward(a, &ft, nullptr);
    }
    R->ft.row(q) = ft;
    const bool cls1 = unlabeled && c_.tfg_uoi && cls >= float(c_.cls_threshold);
    if (c_.mcfm && c_.l_mcfm && cls1 && !present.empty() && !absent.empty()) {
      const auto ps = sl.alpha.weights();
      for (auto* pp : ps) pp->ZeroGrad();
      Mat<float> dft;
      s->stats.mcfm_loss += double(sl.alpha.Loss(fk, p, ft, present, absent, &dft));
      s->stats.mcfm_steps += 1;
      if (c_.meta_mcfm) {
        for (auto* pp : ps) pp->value -= float(c_.lambda1) * pp->grad;
      } else {
        R->mcfm.push_back({fk, p, ft, present, absent});
      }
    }
    Mat<float> ftp = ft;
    if (c_.mcfm) {
      sl.alpha.Modify(ft, &ftp);
      if (!c_.tfg_uoi && unlabeled) R->w3[size_t(q)] = sl.alpha.weights()[2]->value;  // for the attribute path
    }
    auto vn = v.middleRows(Eigen::Index(n) * N, N);
    vn.topRows(I) = fk, vn.row(I) = ftp;
    if (c_.mogl) {
      const Mat<float> adj = ObjectAdjacency(p, seen, in_view, cls1, c_.proximity);
      blocks[size_t(n)] = graph::NormalizedFromDense(adj);
      sl.win_adj.push_back(adj), sl.win_v.push_back(vn);
      if (int(sl.win_adj.size()) > c_.cca_window) sl.win_adj.pop_front(), sl.win_v.pop_front();
      if (c_.l_cca) {
        const uint64_t seed = AugmentSeed(c_.seed, n, sl.episode, sl.step);
        pipeline::Rng rng(seed);
        const CcaStep st = CcaSsgStep(sl.win_adj, sl.win_v, sl.beta, c_.edge_drop, c_.feature_mask, c_.eta, &rng);
        if (st.taken) {
          s->stats.cca_loss += st.loss, s->stats.cca_steps += 1;
          if (c_.meta_mogl)
            sl.beta -= float(c_.lambda2) * st.grad;
          else
            R->cca.push_back({sl.win_adj, sl.win_v, seed});
        }
      }
      xw.middleRows(Eigen::Index(n) * N, N).noalias() = vn * sl.beta.transpose();
      R->beta[size_t(q)] = sl.beta;
    }
    if (unlabeled) {
      score[size_t(n)] = cls;
    } else {
      Eigen::Index k = 0;
      in.target->row(n).head(I).maxCoeff(&k);
      score[size_t(n)] = det[k * dr + d + 4];
    }
    sl.step += 1;
    s->stats.slot_steps += 1;
  }
  Mat<float> rel(B, c_.relation_width());
  if (c_.mogl) {
    R->a[size_t(t)] = graph::BlockDiagonal(blocks);
    Mat<float> pre;
    graph::Propagate(R->a[size_t(t)], xw, &pre);
    const Mat<float> f = pre.cwiseMax(0.0f);
    rel = Eigen::Map<const Mat<float>>(f.data(), B, c_.relation_width());
    R->pre[size_t(t)] = std::move(pre);
  } else {
    rel = Eigen::Map<const Mat<float>>(v.data(), B, c_.relation_width());
  }
  R->v[size_t(t)] = std::move(v);
  policy_.Step({in.maps, in.target, &rel, in.prev}, &s->h, &s->c, logits, values, &R->policy);
  for (int n = 0; n < B; ++n) (*logits)(n, kDone) += float(c_.done_reminder) * score[size_t(n)];
  R->n += 1;
}

void LwmcmNet::Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                        const std::vector<std::vector<uint8_t>>& resets) {
  const auto& R = static_cast<const LwmcmRollout&>(r);
  const int B = R.B, T = R.n, I = c_.classes(), d = c_.dim(), N = I + 1, g = c_.gcn_out;
  const Eigen::Index rows = Eigen::Index(T) * B;
  Mat<float> ddet;
  policy_.Backward(R.policy, dlogits, dvalues, resets, &ddet);
  // The gradient of each step's target node f_t' when something upstream learns from it.
  const bool need_dft = c_.mcfm ? (!c_.meta_mcfm || !c_.tfg_uoi) : !c_.tfg_uoi;
  Mat<float> dftp = Mat<float>::Zero(rows, d);
  if (c_.mogl) {
    Mat<float> y(rows * N, g), vall(rows * N, d), yt;
    for (int t = 0; t < T; ++t) {
      const auto& pre = R.pre[size_t(t)];
      const Eigen::Index r0 = Eigen::Index(t) * B * N, n = Eigen::Index(B) * N;
      const Mat<float> dpre =
          Eigen::Map<const Mat<float>>(ddet.middleRows(Eigen::Index(t) * B, B).eval().data(), n, g)
              .cwiseProduct(pre.unaryExpr([](float x) { return x > 0 ? 1.0f : 0.0f; }));
      // Âᵀ = Â. One product per step over its B graphs: a stack of every
      // step's graphs measured slower (its build and product against these;
      // `zsnav bench nn`, docs/benchmarks.md).
      graph::Propagate(R.a[size_t(t)], dpre, &yt);
      y.middleRows(r0, n) = yt;
      vall.middleRows(r0, n) = R.v[size_t(t)];
    }
    w_g_.weight.grad.noalias() += y.transpose() * vall;  // first order: Σ over the adapted β_i
    if (need_dft)
      for (Eigen::Index q = 0; q < rows; ++q) dftp.row(q) = y.row(q * N + I) * R.beta[size_t(q)];
  } else if (need_dft) {
    for (Eigen::Index q = 0; q < rows; ++q) dftp.row(q) = ddet.row(q).segment(Eigen::Index(I) * d, d);
  }
  const auto alpha = mcfm_.weights();
  if (c_.mcfm && !c_.meta_mcfm)  // W_R3 learns from the outer loss when MCFM is not meta-learned
    alpha[2]->grad.noalias() += dftp.transpose() * R.ft;
  if (!c_.tfg_uoi) {
    Mat<float> dft = dftp;
    for (Eigen::Index q = 0; q < rows; ++q) {
      if (!R.unlabeled[size_t(q)]) {
        dft.row(q).setZero();
      } else if (c_.mcfm) {
        dft.row(q) += dftp.row(q) * R.w3[size_t(q)];
      }
    }
    typename Linear<float>::Cache cache{R.attrs};
    attr_.Backward(dft, cache, nullptr);
  }
  // Non-meta ablations: the inner losses train the shared α, β (weighted
  // like the A3C loss, a mean over the slots). L_cca's window nodes are
  // constants here (no gradient into W_R3 through f_t').
  if (!R.mcfm.empty()) {  // every record's gradient at the shared α, summed in one copy
    Mcfm<float> at = mcfm_;
    for (auto* p : at.weights()) p->ZeroGrad();
    Mat<float> dft;
    for (const McfmRecord& m : R.mcfm) at.Loss(m.fk, m.p, m.ft, m.present, m.absent, &dft);
    for (size_t k = 0; k < alpha.size(); ++k) alpha[k]->grad += at.weights()[k]->grad / float(B);
  }
  for (size_t k = 0; k < R.reptile.size(); ++k) alpha[k]->grad += R.reptile[k] / float(B);
  for (const CcaRecord& c : R.cca) {
    pipeline::Rng rng(c.seed);
    const CcaStep st = CcaSsgStep(c.adj, c.feat, w_g_.weight.value, c_.edge_drop, c_.feature_mask, c_.eta, &rng);
    if (st.taken) w_g_.weight.grad += st.grad / float(B);
  }
}

InnerStats LwmcmNet::TakeInner(NavState* state) {
  auto* s = static_cast<LwmcmState*>(state);
  InnerStats out = s->stats;
  s->stats = InnerStats{};
  return out;
}

std::vector<NavStat> LwmcmNet::TakeStats(NavState* state) const {
  const InnerStats st = TakeInner(state);
  return {{"mcfm_loss", st.mcfm_loss, st.mcfm_steps},
          {"cca_loss", st.cca_loss, st.cca_steps},
          {"mcfm_rate", double(st.mcfm_steps), st.slot_steps},
          {"cca_rate", double(st.cca_steps), st.slot_steps}};
}

void LwmcmNet::Adapted(const NavState& state, int slot, std::vector<Mat<float>>* alpha, Mat<float>* beta) {
  const Slot& sl = static_cast<const LwmcmState&>(state).slot[size_t(slot)];
  alpha->clear();
  for (const auto* p : sl.alpha.weights()) alpha->push_back(p->value);
  *beta = sl.beta;
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeLwmcmNavNet(const Json& settings, const NavShape& shape,
                                                            pipeline::Rng* init, const std::string& where) {
  auto full = WithPolicyShape(settings, shape, "lwmcm", where);
  if (!full.ok()) return full.status();
  return BuildNavNet<LwmcmNet>(full.value(), where, LwmcmConfigFromJson, init);
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadLwmcmNavNet(const Json& model_config, const std::string& where) {
  return BuildNavNet<LwmcmNet>(model_config, where, LwmcmConfigFromJson);
}

}  // namespace zsnav::models
