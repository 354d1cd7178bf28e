#include "models/baselines/sp_net.h"

#include <algorithm>
#include <numeric>

#include "graph/sparse_ops.h"
#include "models/baselines/baseline_nav.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

namespace {

struct SpRollout final : NavRollout {
  BaselineNet<float>::Rollout policy;
  int B = 0, T = 0, n = 0;
  std::vector<graph::SpMat> a;  // per step: the B slots' Â, block-diagonal
  std::vector<GcnLayer<float>::Cache> c0, c1, c2;  // per step
  Mat<float> o;  // (T·B, N) the node scalars
  int steps() const override { return n; }
};

Propagate<float> By(const graph::SpMat& a) {
  return [&a](const Mat<float>& x, Mat<float>* y) { graph::Propagate(a, x, y); };
}

}  // namespace

Json SpConfigToJson(const SpConfig& c) {
  Json attrs = Json::array();
  for (Eigen::Index r = 0; r < c.prior_attributes.rows(); ++r) {
    std::vector<float> row(c.prior_attributes.row(r).data(), c.prior_attributes.row(r).data() + c.prior_attributes.cols());
    attrs.push_back(row);
  }
  return {{"policy", BaselineConfigToJson(c.policy)},
          {"gcn_hidden", c.gcn_hidden},
          {"sp_emb", c.sp_emb},
          {"join_k", c.join_k},
          {"min_fraction", c.min_fraction},
          {"prior", {{"classes", c.prior_classes}, {"attributes", attrs}, {"seen", c.seen}, {"co", c.co}}}};
}

pipeline::StatusOr<SpConfig> SpConfigFromJson(const Json& j, const std::string& where) {
  SpConfig c;
  pipeline::JsonFields f(j, where);
  const Json* pol = f.Sub("policy");
  if (!pol) return Status::DataError(where + ": sp config: 'policy' missing");
  auto p = BaselineConfigFromJson(*pol, where + ": policy");
  if (!p.ok()) return p.status();
  c.policy = p.value();
  f.Get("gcn_hidden", &c.gcn_hidden), f.Get("sp_emb", &c.sp_emb), f.Get("join_k", &c.join_k);
  f.Get("min_fraction", &c.min_fraction);
  const Json* prior = f.Sub("prior");
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  auto bad = [&](const std::string& field, const std::string& value, const std::string& range) {
    return Status::InvalidArgument(where + ": sp." + field + " = " + value + ": expected " + range);
  };
  if (c.gcn_hidden < 1) return bad("gcn_hidden", std::to_string(c.gcn_hidden), ">= 1");
  if (c.sp_emb < 1) return bad("sp_emb", std::to_string(c.sp_emb), ">= 1");
  if (c.join_k < 1) return bad("join_k", std::to_string(c.join_k), ">= 1");
  if (!(c.min_fraction > 0 && c.min_fraction <= 1)) return bad("min_fraction", std::to_string(c.min_fraction), "(0, 1]");
  if (c.policy.det_dim < 1) return bad("policy.det_dim", std::to_string(c.policy.det_dim), ">= 1 (a detector)");
  if (!prior || !prior->is_object())
    return Status::DataError(where + ": sp config: 'prior' (the training scenes' class co-visibility) missing");
  try {
    c.prior_classes = prior->at("classes").get<std::vector<int>>();
    c.seen = prior->at("seen").get<std::vector<int64_t>>();
    c.co = prior->at("co").get<std::vector<std::vector<int64_t>>>();
    const auto attrs = prior->at("attributes").get<std::vector<std::vector<float>>>();
    const size_t P = c.prior_classes.size(), A = size_t(c.policy.attributes);
    if (P == 0) return Status::DataError(where + ": sp.prior.classes: empty (no training target class)");
    if (c.seen.size() != P || c.co.size() != P || attrs.size() != P)
      return Status::DataError(where + ": sp.prior: classes, seen, co and attributes must have " + std::to_string(P) +
                               " rows each");
    c.prior_attributes.resize(Eigen::Index(P), Eigen::Index(A));
    for (size_t k = 0; k < P; ++k) {
      if (c.co[k].size() != P || attrs[k].size() != A)
        return Status::DataError(where + ": sp.prior: row " + std::to_string(k) + ": expected " + std::to_string(P) +
                                 " co-visibility counts and " + std::to_string(A) + " attributes, got " +
                                 std::to_string(c.co[k].size()) + " and " + std::to_string(attrs[k].size()));
      for (size_t a = 0; a < A; ++a) c.prior_attributes(Eigen::Index(k), Eigen::Index(a)) = attrs[k][a];
    }
  } catch (const std::exception& e) {
    return Status::DataError(where + ": sp.prior: " + e.what());
  }
  if (c.policy.det_width == 0) c.policy.det_width = c.det_width();
  if (c.policy.det_width != c.det_width())
    return bad("policy.det_width", std::to_string(c.policy.det_width),
               std::to_string(c.det_width()) + " (classes · (det_dim + 5) + sp_emb)");
  return c;
}

Json SpSettingsFor(const std::string& profile) {
  SpConfig c;  // paper: SAVN's gcn.py widths
  if (profile == "tiny") {
    c.gcn_hidden = 8, c.sp_emb = 8;
  } else if (profile == "paper") {
    c.gcn_hidden = 1024, c.sp_emb = 512;
  }
  return {{"policy", BaselineSettingsFor(profile)},
          {"gcn_hidden", c.gcn_hidden},
          {"sp_emb", c.sp_emb},
          {"join_k", c.join_k},
          {"min_fraction", c.min_fraction}};
}

SpNet::SpNet(const SpConfig& c, pipeline::Rng* init)
    : c_(c),
      policy_(c.policy, init),
      g0_(c.node_input(), c.gcn_hidden, init),
      g1_(c.gcn_hidden, c.gcn_hidden, init),
      g2_(c.gcn_hidden, 1, init),
      out_(c.nodes(), c.sp_emb, init) {
  const int P = c.nodes() - 1;
  related_ = Mat<float>::Zero(P, P);
  for (int i = 0; i < P; ++i)
    for (int j = 0; j < P; ++j) {
      const int64_t rarer = std::min(c.seen[size_t(i)], c.seen[size_t(j)]);
      related_(i, j) = i != j && rarer > 0 && double(c.co[size_t(i)][size_t(j)]) >= c.min_fraction * double(rarer);
    }
}

NavShape SpNet::shape() const { return ShapeOf(c_.policy); }

void SpNet::VisitParameters(ParameterVisitor<float>* v) {
  policy_.VisitParameters(v, "policy");
  g0_.VisitParameters(v, "gcn.0");
  g1_.VisitParameters(v, "gcn.1");
  g2_.VisitParameters(v, "gcn.2");
  out_.VisitParameters(v, "gcn.out");
}

Mat<float> SpNet::Adjacency(const float* target_attributes) const {
  const int P = c_.nodes() - 1, A = c_.policy.attributes;
  Mat<float> adj = Mat<float>::Zero(P + 1, P + 1);
  adj.topLeftCorner(P, P) = related_;
  const Eigen::Map<const Vec<float>> at(target_attributes, A);
  std::vector<double> sim(static_cast<size_t>(P), 0.0);
  for (int j = 0; j < P; ++j) {
    const double den = double(at.norm()) * double(c_.prior_attributes.row(j).norm());
    sim[size_t(j)] = den > 0 ? double(at.dot(c_.prior_attributes.row(j))) / den : 0.0;
  }
  std::vector<int> order(static_cast<size_t>(P));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return sim[size_t(a)] > sim[size_t(b)]; });
  for (int k = 0; k < std::min(c_.join_k, P); ++k) {
    const int j = order[size_t(k)];
    adj(P, j) = adj(j, P) = 1;
    for (int i = 0; i < P; ++i)
      if (related_(j, i) != 0) adj(P, i) = adj(i, P) = 1;
  }
  return adj;
}

std::unique_ptr<NavState> SpNet::NewState(int B) const {
  return std::make_unique<LstmNavState>(B, c_.policy.hidden);
}

void SpNet::BeginEpisode(int slot, NavState* state) const { static_cast<LstmNavState*>(state)->Zero(slot); }

std::unique_ptr<NavRollout> SpNet::NewRollout() const { return std::make_unique<SpRollout>(); }

void SpNet::Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const {
  auto* R = static_cast<SpRollout*>(r);
  policy_.Begin(B, T, &R->policy, same_weights ? &static_cast<const SpRollout*>(same_weights)->policy : nullptr);
  R->B = B, R->T = T, R->n = 0;
  R->a.assign(size_t(T), graph::SpMat());
  R->c0.assign(size_t(T), {}), R->c1.assign(size_t(T), {}), R->c2.assign(size_t(T), {});
  R->o.resize(Eigen::Index(T) * B, c_.nodes());
}

void SpNet::Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const {
  auto* s = static_cast<LstmNavState*>(state);
  auto* R = static_cast<SpRollout*>(r);
  const int B = R->B, t = R->n, I = c_.policy.classes, A = c_.policy.attributes, N = c_.nodes(), P = N - 1;
  const int dr = c_.policy.det_row(), W = c_.node_input();
  ZSNAV_CHECK_LT(t, R->T) << "SpNet::Step(): rollout full";
  ZSNAV_CHECK(in.det->rows() == B && in.det->cols() == I * dr) << "SpNet::Step(): detections shape";
  Mat<float> x = Mat<float>::Zero(Eigen::Index(B) * N, W);
  std::vector<graph::SpMat> blocks(static_cast<size_t>(B));
  for (int n = 0; n < B; ++n) {
    auto xn = x.middleRows(Eigen::Index(n) * N, N);
    for (int c = 0; c < I; ++c) xn.col(c).setConstant((*in.det)(n, c * dr + dr - 1));
    xn.block(0, I, P, A) = c_.prior_attributes;
    const float* at = in.target->row(n).data() + I + 1;
    xn.block(P, I, 1, A) = Eigen::Map<const Vec<float>>(at, A);
    xn(P, W - 1) = 1;
    blocks[size_t(n)] = graph::NormalizedFromDense(Adjacency(at));
  }
  R->a[size_t(t)] = graph::BlockDiagonal(blocks);
  const Propagate<float> prop = By(R->a[size_t(t)]);
  Mat<float> h1, h2, o;
  g0_.Forward(prop, x, &h1, &R->c0[size_t(t)]);
  g1_.Forward(prop, h1, &h2, &R->c1[size_t(t)]);
  g2_.Forward(prop, h2, &o, &R->c2[size_t(t)]);
  R->o.middleRows(Eigen::Index(t) * B, B) = Eigen::Map<const Mat<float>>(o.data(), B, N);
  Mat<float> z;
  out_.Forward(R->o.middleRows(Eigen::Index(t) * B, B), &z, nullptr);
  Mat<float> det(B, c_.policy.det_width);
  det.leftCols(I * dr) = *in.det, det.rightCols(c_.sp_emb) = z;
  policy_.Step({in.maps, in.target, &det, in.prev}, &s->h, &s->c, logits, values, &R->policy);
  R->n += 1;
}

void SpNet::Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                     const std::vector<std::vector<uint8_t>>& resets) {
  const auto& R = static_cast<const SpRollout&>(r);
  const int B = R.B, T = R.n, N = c_.nodes();
  const Eigen::Index rows = Eigen::Index(T) * B;
  Mat<float> ddet;
  policy_.Backward(R.policy, dlogits, dvalues, resets, &ddet);
  Mat<float> dout;
  out_.Backward(ddet.rightCols(c_.sp_emb), typename Linear<float>::Cache{R.o.topRows(rows)}, &dout);
  for (int t = 0; t < T; ++t) {
    const Propagate<float> prop = By(R.a[size_t(t)]);  // Âᵀ = Â
    const Mat<float> d2 = Eigen::Map<const Mat<float>>(dout.middleRows(Eigen::Index(t) * B, B).eval().data(),
                                                       Eigen::Index(B) * N, 1);
    Mat<float> dh2, dh1;
    g2_.Backward(prop, d2, R.c2[size_t(t)], &dh2);
    g1_.Backward(prop, dh2, R.c1[size_t(t)], &dh1);
    g0_.Backward(prop, dh1, R.c0[size_t(t)], nullptr);
  }
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeSpNavNet(const Json& settings, const NavShape& shape,
                                                         pipeline::Rng* init, const std::string& where) {
  auto full = WithPolicyShape(settings, shape, "sp", where);
  if (!full.ok()) return full.status();
  return BuildNavNet<SpNet>(full.value(), where, SpConfigFromJson, init);
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadSpNavNet(const Json& model_config, const std::string& where) {
  return BuildNavNet<SpNet>(model_config, where, SpConfigFromJson);
}

}  // namespace zsnav::models
