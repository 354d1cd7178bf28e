#include "models/baselines/baseline_nav.h"

#include "models/nn/bf16_gemm.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

void LstmNavState::Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const {
  (*out)[prefix + "h"] = h;
  (*out)[prefix + "c"] = c;
}

Status LstmNavState::Import(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                            const std::string& where) {
  ZSNAV_RETURN_IF_ERROR(ImportStateMat(in, prefix, "h", where, &h));
  return ImportStateMat(in, prefix, "c", where, &c);
}

namespace {

struct BaselineRollout final : NavRollout {
  BaselineNet<float>::Rollout r;
  int steps() const override { return r.steps; }
};

}  // namespace

Json BaselineSettingsFor(const std::string& profile) {
  BaselineConfig m;  // paper: SAVN's sizes, the struct's defaults
  if (profile == "tiny") {
    m.img_emb = 16, m.tgt_emb = 16, m.det_emb = 16, m.act_emb = 6, m.mix = 8, m.hidden = 64;
  } else if (profile == "default") {
    m.img_emb = 32, m.tgt_emb = 32, m.det_emb = 32, m.act_emb = 10, m.mix = 16, m.hidden = 256;
  }
  return {{"img_emb", m.img_emb}, {"tgt_emb", m.tgt_emb}, {"det_emb", m.det_emb},
          {"act_emb", m.act_emb}, {"mix", m.mix},         {"hidden", m.hidden}};
}

NavShape BaselineNavNet::shape() const { return ShapeOf(net_.config()); }

Status BaselineNavNet::SetGemm(const std::string& gemm) {
  if (gemm == "bf16" && !bf16::Supported())
    return Status::InvalidArgument("--gemm bf16: this CPU has no AVX512_BF16 (use fp32)");
  if (gemm != "bf16" && gemm != "fp32")
    return Status::InvalidArgument("--gemm: expected fp32 | bf16, got '" + gemm + "'");
  net_.lstm.bf16_gemm = gemm == "bf16";
  return Status::Ok();
}

double BaselineNavNet::TrainFlopsPerStep() const {
  // No input gradient into the frozen maps, the target indicator, the
  // detections or the previous action; elementwise work not counted.
  const BaselineConfig& m = net_.config();
  const double P = m.cells(), H = m.hidden;
  const double first = P * m.channels * m.img_emb + m.target_dim() * m.tgt_emb + m.det_input() * m.det_emb +
                       kNumActions * m.act_emb;
  const double rest = P * m.img_emb * m.mix + m.ctx_dim() * m.mix + (m.lstm_input() + H) * 4 * H +
                      H * (kNumActions + 1);
  return 2 * (first + rest) + 2 * (first + rest) + 2 * rest;
}

std::unique_ptr<NavState> BaselineNavNet::NewState(int B) const {
  return std::make_unique<LstmNavState>(B, net_.config().hidden);
}

void BaselineNavNet::BeginEpisode(int slot, NavState* state) const {
  static_cast<LstmNavState*>(state)->Zero(slot);
}

std::unique_ptr<NavRollout> BaselineNavNet::NewRollout() const { return std::make_unique<BaselineRollout>(); }

void BaselineNavNet::Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const {
  net_.Begin(B, T, &static_cast<BaselineRollout*>(r)->r,
             same_weights ? &static_cast<const BaselineRollout*>(same_weights)->r : nullptr);
}

void BaselineNavNet::Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values,
                          NavRollout* r) const {
  auto* s = static_cast<LstmNavState*>(state);
  net_.Step({in.maps, in.target, in.det, in.prev}, &s->h, &s->c, logits, values, &static_cast<BaselineRollout*>(r)->r);
}

void BaselineNavNet::Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                              const std::vector<std::vector<uint8_t>>& resets) {
  net_.Backward(static_cast<const BaselineRollout&>(r).r, dlogits, dvalues, resets);
}

pipeline::StatusOr<Json> WithPolicyShape(const Json& settings, const NavShape& shape, const std::string& model,
                                        const std::string& where) {
  if (!settings.is_object() || !settings.contains("policy") || !settings["policy"].is_object())
    return Status::InvalidArgument(where + ": " + model + " settings: expected an object with a 'policy' object, got " +
                                   settings.dump());
  for (const char* k : {"channels", "side", "classes", "attributes", "det_dim", "det_width"})
    if (settings["policy"].contains(k))
      return Status::InvalidArgument(where + ": " + model + " settings: policy." + k +
                                     " is the world's observation size, not a setting");
  Json full = settings;
  full["policy"].update(shape.ToJson());
  return full;
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeBaselineNavNet(const Json& settings, const NavShape& shape,
                                                              pipeline::Rng* init, const std::string& where) {
  if (!settings.is_object())
    return Status::InvalidArgument(where + ": baseline settings: expected an object, got " + settings.dump());
  for (const char* k : {"channels", "side", "classes", "attributes", "det_dim"})
    if (settings.contains(k))
      return Status::InvalidArgument(where + ": baseline settings: '" + k +
                                     "' is the world's observation size, not a setting");
  Json full = settings;
  full.update(shape.ToJson());
  auto c = BaselineConfigFromJson(full, where);
  if (!c.ok()) return c.status();
  return std::unique_ptr<NavNet>(new BaselineNavNet(BaselineNet<float>(c.value(), init)));
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadBaselineNavNet(const Json& model_config, const std::string& where) {
  auto c = BaselineConfigFromJson(model_config, where);
  if (!c.ok()) return c.status();
  pipeline::Rng rng(0);
  return std::unique_ptr<NavNet>(new BaselineNavNet(BaselineNet<float>(c.value(), &rng)));
}

}  // namespace zsnav::models
