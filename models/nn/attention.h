// Attention: multi-head attention, DETR's transformer encoder and decoder
// layers (post-norm as DETR; pre-norm as an option), and DETR's sine
// positional embedding. Rows are tokens (L, d): one sequence per call, or
// several stacked (a batch), each attending only within its AttentionBlock,
// so that the projections and FFNs of the whole batch are single GEMMs.
#pragma once

#include <cmath>
#include <vector>

#include "models/nn/layers.h"

namespace zsnav::models {

// Query rows [q0, q0 + nq) attend to key rows [k0, k0 + nk) only, with an
// optional (nq, nk) mask added to their scores. The blocks of one call
// cover every query row once.
template <typename S>
struct AttentionBlock {
  Eigen::Index q0 = 0, nq = 0, k0 = 0, nk = 0;
  const Mat<S>* mask = nullptr;
};

template <typename S>
class MultiHeadAttention {
 public:
  struct Cache {
    typename Linear<S>::Cache cq, ck, cv, co;
    Mat<S> q, k, v;         // projections (L, d)
    std::vector<AttentionBlock<S>> blocks;
    std::vector<Mat<S>> p;  // per block and head (block·heads + head) attention weights (nq, nk)
  };
  MultiHeadAttention() = default;
  MultiHeadAttention(int d, int heads, pipeline::Rng* rng)
      : d_(d), h_(heads), wq_(d, d, rng), wk_(d, d, rng), wv_(d, d, rng), wo_(d, d, rng) {
    ZSNAV_CHECK_EQ(d % heads, 0) << "MultiHeadAttention: d must divide by heads";
  }
  // `mask` (Lq, Lk), optional, is added to the scores (-inf blocks). With
  // `blocks`, attention is within each block (their masks; `mask` unused).
  void Forward(const Mat<S>& qi, const Mat<S>& ki, const Mat<S>& vi, Mat<S>* out, Cache* c,
               const Mat<S>* mask = nullptr, const std::vector<AttentionBlock<S>>* blocks = nullptr) const {
    Cache local;
    Cache& k = c ? *c : local;
    wq_.Forward(qi, &k.q, &k.cq);
    wk_.Forward(ki, &k.k, &k.ck);
    wv_.Forward(vi, &k.v, &k.cv);
    if (blocks) {
      k.blocks = *blocks;
    } else {
      k.blocks.assign(1, AttentionBlock<S>{0, qi.rows(), 0, ki.rows(), mask});
    }
    const int dh = d_ / h_;
    const S scale = S(1) / std::sqrt(S(dh));
    Mat<S> o(qi.rows(), d_);
    k.p.resize(k.blocks.size() * size_t(h_));
    for (size_t b = 0; b < k.blocks.size(); ++b) {
      const AttentionBlock<S>& bl = k.blocks[b];
      for (int h = 0; h < h_; ++h) {
        Mat<S> s = k.q.block(bl.q0, h * dh, bl.nq, dh) * k.k.block(bl.k0, h * dh, bl.nk, dh).transpose() * scale;
        if (bl.mask) s += *bl.mask;
        for (Eigen::Index r = 0; r < s.rows(); ++r) {
          const S m = s.row(r).maxCoeff();
          s.row(r) = (s.row(r).array() - m).exp().matrix();
          s.row(r) /= s.row(r).sum();
        }
        o.block(bl.q0, h * dh, bl.nq, dh).noalias() = s * k.v.block(bl.k0, h * dh, bl.nk, dh);
        k.p[b * size_t(h_) + size_t(h)] = std::move(s);
      }
    }
    wo_.Forward(o, out, &k.co);
  }
  void Backward(const Mat<S>& dout, const Cache& k, Mat<S>* dq, Mat<S>* dk, Mat<S>* dv) {
    Mat<S> dO;
    wo_.Backward(dout, k.co, &dO);
    const int dh = d_ / h_;
    const S scale = S(1) / std::sqrt(S(dh));
    Mat<S> dQ(k.q.rows(), d_), dK, dV;
    dK.setZero(k.k.rows(), d_), dV.setZero(k.v.rows(), d_);
    for (size_t b = 0; b < k.blocks.size(); ++b) {
      const AttentionBlock<S>& bl = k.blocks[b];
      for (int h = 0; h < h_; ++h) {
        const Mat<S>& P = k.p[b * size_t(h_) + size_t(h)];
        auto dOh = dO.block(bl.q0, h * dh, bl.nq, dh);
        Mat<S> dP = dOh * k.v.block(bl.k0, h * dh, bl.nk, dh).transpose();
        dV.block(bl.k0, h * dh, bl.nk, dh).noalias() += P.transpose() * dOh;
        Mat<S> ds = P.cwiseProduct(dP);
        Vec<S> rs = ds.rowwise().sum().transpose();
        ds -= (P.array().colwise() * rs.transpose().array()).matrix();
        ds *= scale;
        dQ.block(bl.q0, h * dh, bl.nq, dh).noalias() = ds * k.k.block(bl.k0, h * dh, bl.nk, dh);
        dK.block(bl.k0, h * dh, bl.nk, dh).noalias() += ds.transpose() * k.q.block(bl.q0, h * dh, bl.nq, dh);
      }
    }
    wq_.Backward(dQ, k.cq, dq);
    wk_.Backward(dK, k.ck, dk);
    wv_.Backward(dV, k.cv, dv);
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    wq_.VisitParameters(v, Join(p, "q_proj"));
    wk_.VisitParameters(v, Join(p, "k_proj"));
    wv_.VisitParameters(v, Join(p, "v_proj"));
    wo_.VisitParameters(v, Join(p, "out_proj"));
  }

 private:
  int d_ = 0, h_ = 1;
  Linear<S> wq_, wk_, wv_, wo_;
};

// FFN: linear2(relu(linear1(x))).
template <typename S>
class FeedForward {
 public:
  struct Cache {
    typename Linear<S>::Cache c1, c2;
    Mat<S> pre;
  };
  FeedForward() = default;
  FeedForward(int d, int hidden, pipeline::Rng* rng) : l1_(d, hidden, rng), l2_(hidden, d, rng) {}
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* c) const {
    Cache local;
    Cache& k = c ? *c : local;
    l1_.Forward(x, &k.pre, &k.c1);
    Mat<S> r = k.pre.cwiseMax(S(0));
    l2_.Forward(r, y, &k.c2);
  }
  void Backward(const Mat<S>& dy, const Cache& k, Mat<S>* dx) {
    Mat<S> dr;
    l2_.Backward(dy, k.c2, &dr);
    dr = dr.cwiseProduct((k.pre.array() > S(0)).template cast<S>().matrix());
    l1_.Backward(dr, k.c1, dx);
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    l1_.VisitParameters(v, Join(p, "linear1"));
    l2_.VisitParameters(v, Join(p, "linear2"));
  }

 private:
  Linear<S> l1_, l2_;
};

// DETR's TransformerEncoderLayer: q = k = src + pos, v = src.
template <typename S>
class TransformerEncoderLayer {
 public:
  struct Cache {
    typename MultiHeadAttention<S>::Cache att;
    typename LayerNorm<S>::Cache n1, n2;
    typename FeedForward<S>::Cache ff;
  };
  TransformerEncoderLayer() = default;
  TransformerEncoderLayer(int d, int heads, int ffn, pipeline::Rng* rng, bool pre_norm = false)
      : att_(d, heads, rng), ff_(d, ffn, rng), n1_(d), n2_(d), pre_(pre_norm) {}

  // `blocks` (optional): the stacked sequences' self-attention blocks.
  void Forward(const Mat<S>& src, const Mat<S>& pos, Mat<S>* out, Cache* c,
               const std::vector<AttentionBlock<S>>* blocks = nullptr) const {
    Cache local;
    Cache& k = c ? *c : local;
    Mat<S> a, f;
    if (!pre_) {
      Mat<S> q = src + pos, x1;
      att_.Forward(q, q, src, &a, &k.att, nullptr, blocks);
      n1_.Forward(src + a, &x1, &k.n1);
      ff_.Forward(x1, &f, &k.ff);
      n2_.Forward(x1 + f, out, &k.n2);
    } else {
      Mat<S> s2, s3;
      n1_.Forward(src, &s2, &k.n1);
      Mat<S> q = s2 + pos;
      att_.Forward(q, q, s2, &a, &k.att, nullptr, blocks);
      Mat<S> x1 = src + a;
      n2_.Forward(x1, &s3, &k.n2);
      ff_.Forward(s3, &f, &k.ff);
      *out = x1 + f;
    }
  }
  void Backward(const Mat<S>& dout, const Cache& k, Mat<S>* dsrc) {
    Mat<S> dq, dk, dv;
    if (!pre_) {
      Mat<S> dsum2, df, dx1, dsum1;
      n2_.Backward(dout, k.n2, &dsum2);
      ff_.Backward(dsum2, k.ff, &df);
      dx1 = dsum2 + df;
      n1_.Backward(dx1, k.n1, &dsum1);
      att_.Backward(dsum1, k.att, &dq, &dk, &dv);
      *dsrc = dsum1 + dq + dk + dv;
    } else {
      Mat<S> df, ds3, ds2;
      ff_.Backward(dout, k.ff, &df);
      n2_.Backward(df, k.n2, &ds3);
      Mat<S> dx1 = dout + ds3;
      att_.Backward(dx1, k.att, &dq, &dk, &dv);
      Mat<S> dn = dq + dk + dv;
      n1_.Backward(dn, k.n1, &ds2);
      *dsrc = dx1 + ds2;
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    att_.VisitParameters(v, Join(p, "self_attn"));
    ff_.VisitParameters(v, p);
    n1_.VisitParameters(v, Join(p, "norm1"));
    n2_.VisitParameters(v, Join(p, "norm2"));
  }

 private:
  MultiHeadAttention<S> att_;
  FeedForward<S> ff_;
  LayerNorm<S> n1_, n2_;
  bool pre_ = false;
};

// DETR's TransformerDecoderLayer: self-attention over the queries
// (q = k = tgt + query_pos), cross-attention to the memory
// (q = tgt + query_pos, k = memory + pos, v = memory), FFN.
template <typename S>
class TransformerDecoderLayer {
 public:
  struct Cache {
    typename MultiHeadAttention<S>::Cache sa, ca;
    typename LayerNorm<S>::Cache n1, n2, n3;
    typename FeedForward<S>::Cache ff;
  };
  TransformerDecoderLayer() = default;
  TransformerDecoderLayer(int d, int heads, int ffn, pipeline::Rng* rng, bool pre_norm = false)
      : sa_(d, heads, rng), ca_(d, heads, rng), ff_(d, ffn, rng), n1_(d), n2_(d), n3_(d), pre_(pre_norm) {}

  // `self_mask` (Lq, Lq), optional, is added to the self-attention scores
  // (DN-DETR's mask between matching and denoising queries). Stacked
  // sequences: `self_blocks` among the queries (with their masks) and
  // `cross_blocks` from the queries to the memory rows.
  void Forward(const Mat<S>& tgt, const Mat<S>& memory, const Mat<S>& pos, const Mat<S>& query_pos, Mat<S>* out,
               Cache* c, const Mat<S>* self_mask = nullptr,
               const std::vector<AttentionBlock<S>>* self_blocks = nullptr,
               const std::vector<AttentionBlock<S>>* cross_blocks = nullptr) const {
    Cache local;
    Cache& k = c ? *c : local;
    Mat<S> a1, a2, f;
    const Mat<S> kmem = memory + pos;
    if (!pre_) {
      Mat<S> q = tgt + query_pos, t1, t2;
      sa_.Forward(q, q, tgt, &a1, &k.sa, self_mask, self_blocks);
      n1_.Forward(tgt + a1, &t1, &k.n1);
      ca_.Forward(t1 + query_pos, kmem, memory, &a2, &k.ca, nullptr, cross_blocks);
      n2_.Forward(t1 + a2, &t2, &k.n2);
      ff_.Forward(t2, &f, &k.ff);
      n3_.Forward(t2 + f, out, &k.n3);
    } else {
      Mat<S> s1, s2, s3;
      n1_.Forward(tgt, &s1, &k.n1);
      Mat<S> q = s1 + query_pos;
      sa_.Forward(q, q, s1, &a1, &k.sa, self_mask, self_blocks);
      Mat<S> t1 = tgt + a1;
      n2_.Forward(t1, &s2, &k.n2);
      ca_.Forward(s2 + query_pos, kmem, memory, &a2, &k.ca, nullptr, cross_blocks);
      Mat<S> t2 = t1 + a2;
      n3_.Forward(t2, &s3, &k.n3);
      ff_.Forward(s3, &f, &k.ff);
      *out = t2 + f;
    }
  }
  // `dquery_pos` (may be null) receives the gradient of the query positions
  // (DETR's learned query embedding).
  void Backward(const Mat<S>& dout, const Cache& k, Mat<S>* dtgt, Mat<S>* dmemory, Mat<S>* dquery_pos = nullptr) {
    Mat<S> dq, dk, dv, cq, ck, cv;
    if (!pre_) {
      Mat<S> ds3, df, dt2, ds2, dt1, ds1;
      n3_.Backward(dout, k.n3, &ds3);
      ff_.Backward(ds3, k.ff, &df);
      dt2 = ds3 + df;
      n2_.Backward(dt2, k.n2, &ds2);
      ca_.Backward(ds2, k.ca, &cq, &ck, &cv);
      dt1 = ds2 + cq;
      *dmemory = ck + cv;
      n1_.Backward(dt1, k.n1, &ds1);
      sa_.Backward(ds1, k.sa, &dq, &dk, &dv);
      *dtgt = ds1 + dq + dk + dv;
      if (dquery_pos) *dquery_pos = dq + dk + cq;
    } else {
      Mat<S> df, dn3, dn2, dn1;
      ff_.Backward(dout, k.ff, &df);
      n3_.Backward(df, k.n3, &dn3);
      Mat<S> dt2 = dout + dn3;
      ca_.Backward(dt2, k.ca, &cq, &ck, &cv);
      *dmemory = ck + cv;
      n2_.Backward(cq, k.n2, &dn2);
      Mat<S> dt1 = dt2 + dn2;
      sa_.Backward(dt1, k.sa, &dq, &dk, &dv);
      Mat<S> ds1 = dq + dk + dv;
      n1_.Backward(ds1, k.n1, &dn1);
      *dtgt = dt1 + dn1;
      if (dquery_pos) *dquery_pos = dq + dk + cq;
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    sa_.VisitParameters(v, Join(p, "self_attn"));
    ca_.VisitParameters(v, Join(p, "multihead_attn"));
    ff_.VisitParameters(v, p);
    n1_.VisitParameters(v, Join(p, "norm1"));
    n2_.VisitParameters(v, Join(p, "norm2"));
    n3_.VisitParameters(v, Join(p, "norm3"));
  }

 private:
  MultiHeadAttention<S> sa_, ca_;
  FeedForward<S> ff_;
  LayerNorm<S> n1_, n2_, n3_;
  bool pre_ = false;
};

// DETR's sine embedding of one point given its scaled coordinates
// (ye, xe in [0, 2π]): y's num_pos_feats values, then x's.
template <typename S, typename Row>
void SineEmbedPoint(double ye, double xe, int num_pos_feats, double temperature, Row&& out) {
  for (int i = 0; i < num_pos_feats; ++i) {
    const double dim_t = std::pow(temperature, 2.0 * (i / 2) / num_pos_feats);
    const double py = ye / dim_t, px = xe / dim_t;
    out(i) = static_cast<S>(i % 2 == 0 ? std::sin(py) : std::cos(py));
    out(num_pos_feats + i) = static_cast<S>(i % 2 == 0 ? std::sin(px) : std::cos(px));
  }
}

// DETR's PositionEmbeddingSine (normalize=True, scale 2π, temperature
// 10000) for an h x w map: (h*w, 2*num_pos_feats), row-major positions,
// features [pos_y, pos_x], each interleaving sin (even) and cos (odd).
template <typename S>
Mat<S> SinePositionEmbedding(int h, int w, int num_pos_feats = 128, double temperature = 10000.0) {
  const double eps = 1e-6, scale = 2 * M_PI;
  Mat<S> out(h * w, 2 * num_pos_feats);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      SineEmbedPoint<S>((y + 1) / (h + eps) * scale, (x + 1) / (w + eps) * scale, num_pos_feats, temperature,
                        out.row(y * w + x));
  return out;
}

}  // namespace zsnav::models
