#include "models/nav/registry.h"

#include <deque>
#include <mutex>

#include "models/baselines/baseline_nav.h"
#include "models/baselines/gman_net.h"
#include "models/baselines/savn_net.h"
#include "models/baselines/sp_net.h"
#include "models/lwmcm/lwmcm_net.h"

namespace zsnav::models {

using pipeline::Json;

Json NavShape::ToJson() const {
  return {{"channels", channels}, {"side", side}, {"classes", classes}, {"attributes", attributes},
          {"det_dim", det_dim}};
}

pipeline::Status NavNet::SetGemm(const std::string& gemm) {
  if (gemm == "fp32") return pipeline::Status::Ok();
  return pipeline::Status::InvalidArgument("--gemm: model " + name() + " supports fp32 only, got '" + gemm + "'");
}

pipeline::Status ImportStateMat(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                                const std::string& name, const std::string& where, Mat<float>* m) {
  auto it = in.find(prefix + name);
  if (it == in.end()) return pipeline::Status::DataError(where + ": " + prefix + name + " missing");
  if (it->second.rows() != m->rows() || it->second.cols() != m->cols())
    return pipeline::Status::DataError(where + ": " + prefix + name + ": expected (" + std::to_string(m->rows()) +
                                       ", " + std::to_string(m->cols()) + "), got (" +
                                       std::to_string(it->second.rows()) + ", " + std::to_string(it->second.cols()) +
                                       ")");
  *m = it->second;
  return pipeline::Status::Ok();
}

std::vector<Param<float>*> NavParams(NavNet* net) {
  std::vector<Param<float>*> out;
  LambdaVisitor<float> v([&](Param<float>* p) { out.push_back(p); });
  net->VisitParameters(&v);
  return out;
}

namespace {

std::deque<NavNetEntry>& Entries() {
  // One line per agent.
  static std::deque<NavNetEntry> entries = {
      {"baseline", "the paper's Baseline: image, target, DETR and action embeddings into an LSTM (A3C)",
       BaselineSettingsFor, MakeBaselineNavNet, LoadBaselineNavNet},
      {"lwmcm", "the paper's LWMCM: MCFM and MOGL (GCN, CCA-SSG) meta-learned per episode, the done reminder",
       LwmcmSettingsFor, MakeLwmcmNavNet, LoadLwmcmNavNet, {/*uoi=*/true, /*pose=*/true}, "known+unknown"},
      {"sp", "SP (Yang et al. 2018): a GCN over the training scenes' class co-visibility prior joins the Baseline",
       SpSettingsFor, MakeSpNavNet, LoadSpNavNet, {/*uoi=*/false, /*pose=*/false, /*class_prior=*/true}},
      {"savn", "SAVN (Wortsman et al. 2019): a learned TCN loss adapts the actor during each episode (second order)",
       SavnSettingsFor, MakeSavnNavNet, LoadSavnNavNet},
      {"gman", "GMAN (Zhang et al. 2022): a frozen attribute-to-feature generator and critic, SAVN's inner loop on the critic's loss",
       GmanSettingsFor, MakeGmanNavNet, LoadGmanNavNet, {}, "known", "gman", PretrainGmanNavNet},
  };
  return entries;
}

std::mutex& EntriesMu() {
  static std::mutex mu;
  return mu;
}

}  // namespace

NavNeeds NavNet::needs() const {
  const NavNetEntry* e = FindNavNet(name());
  return e ? e->needs : NavNeeds{};
}

const NavNetEntry* FindNavNet(const std::string& name) {
  std::lock_guard<std::mutex> g(EntriesMu());
  for (const auto& e : Entries())
    if (e.name == name) return &e;
  return nullptr;
}

std::string NavNetNames() {
  std::lock_guard<std::mutex> g(EntriesMu());
  std::string s;
  for (const auto& e : Entries()) s += (s.empty() ? "" : " | ") + e.name;
  return s;
}

void RegisterNavNet(NavNetEntry entry) {
  std::lock_guard<std::mutex> g(EntriesMu());
  for (auto& e : Entries())
    if (e.name == entry.name) {
      e = std::move(entry);
      return;
    }
  Entries().push_back(std::move(entry));
}

Json MergeSettings(Json defaults, const Json& overrides) {
  if (!overrides.is_object() || !defaults.is_object()) return overrides;
  for (auto it = overrides.begin(); it != overrides.end(); ++it) {
    if (defaults.contains(it.key()) && defaults[it.key()].is_object() && it.value().is_object())
      defaults[it.key()] = MergeSettings(defaults[it.key()], it.value());
    else
      defaults[it.key()] = it.value();
  }
  return defaults;
}

}  // namespace zsnav::models
