#include "models/baselines/baseline_net.h"

namespace zsnav::models {

pipeline::Json BaselineConfigToJson(const BaselineConfig& c) {
  return {{"channels", c.channels}, {"side", c.side},       {"classes", c.classes}, {"attributes", c.attributes},
          {"det_dim", c.det_dim},   {"img_emb", c.img_emb}, {"tgt_emb", c.tgt_emb}, {"det_emb", c.det_emb},
          {"act_emb", c.act_emb},   {"mix", c.mix},         {"hidden", c.hidden}};
}

pipeline::StatusOr<BaselineConfig> BaselineConfigFromJson(const pipeline::Json& j, const std::string& where) {
  BaselineConfig c;
  pipeline::JsonFields f(j, where);
  f.Get("channels", &c.channels), f.Get("side", &c.side), f.Get("classes", &c.classes);
  f.Get("attributes", &c.attributes), f.Get("det_dim", &c.det_dim), f.Get("img_emb", &c.img_emb);
  f.Get("tgt_emb", &c.tgt_emb), f.Get("det_emb", &c.det_emb), f.Get("act_emb", &c.act_emb);
  f.Get("mix", &c.mix), f.Get("hidden", &c.hidden);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  for (int v : {c.channels, c.side, c.classes, c.img_emb, c.tgt_emb, c.det_emb, c.act_emb, c.mix, c.hidden})
    if (v < 1) return pipeline::Status::DataError(where + ": model config: sizes must be >= 1, got " + j.dump());
  if (c.attributes < 0 || c.det_dim < 0)
    return pipeline::Status::DataError(where + ": model config: attributes and det_dim must be >= 0");
  return c;
}

}  // namespace zsnav::models
