#include "stages/perception/perception_settings.h"

#include "pipeline/settings_check.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

namespace {

using Checker = pipeline::RangeCheck;

template <typename S>
pipeline::StatusOr<S> Resolve(S s, const std::string& config_path, const char* what) {
  ZSNAV_RETURN_IF_ERROR(pipeline::MergeJsonFile(&s, config_path));
  std::string err;
  if (!s.Validate(&err)) return Status::InvalidArgument(std::string(what) + " settings: " + err);
  return s;
}

}  // namespace

BackboneSettings BackboneSettings::ForProfile(const std::string& profile) {
  BackboneSettings s;
  if (profile == "paper") {  // ResNet-18 at 224² (frames resized from 300²)
    s.input = 224, s.width = 64, s.steps = 20000, s.batch = 32, s.lr_drop = 0.75, s.cell_head = true;
  } else if (profile == "default") {
    // The 96² frames as they are, no max-pool (6×6 maps), cell heads on the
    // map and on layer3; why each setting: docs/notebook/2026-12-17-perception.md.
    // 8,000 steps: the Baseline's val SR over 3 seeds 51.69 against 51.98 at
    // 9,600, 2 min less (docs/notebook/2026-12-23-demo-speed.md).
    s.input = 96, s.width = 16, s.stem_pool = false, s.steps = 8000, s.batch = 16, s.lr_drop = 0.75, s.cell_head = true,
    s.flip = true, s.fine_cell_head = true, s.weight_decay = 0.05;
  } else {  // tiny: 60 steps, too few to anneal; with the cell head the tiny detector found nothing
    s.input = 64, s.width = 8, s.steps = 60, s.batch = 8;
  }
  return s;
}

Status BackboneSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of backbone settings");
  pipeline::JsonFields f(j, where);
  f.Get("input", &input), f.Get("width", &width), f.Get("steps", &steps), f.Get("batch", &batch);
  f.Get("stem_pool", &stem_pool), f.Get("cell_head", &cell_head), f.Get("fine_cell_head", &fine_cell_head);
  f.Get("fine_layer", &fine_layer), f.Get("threads", &threads), f.Get("lr", &lr), f.Get("lr_drop", &lr_drop);
  f.Get("flip", &flip), f.Get("crop_min", &crop_min), f.Get("jitter", &jitter);
  f.Get("weight_decay", &weight_decay), f.Get("low_input", &low_input), f.Get("low_fraction", &low_fraction);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json BackboneSettings::ToJson() const {
  return {{"input", input},         {"width", width},
          {"steps", steps},         {"batch", batch},
          {"stem_pool", stem_pool}, {"cell_head", cell_head},
          {"fine_cell_head", fine_cell_head}, {"fine_layer", fine_layer},
          {"threads", threads},     {"lr", lr},
          {"lr_drop", lr_drop},     {"flip", flip},
          {"crop_min", crop_min},   {"jitter", jitter},
          {"weight_decay", weight_decay}, {"low_input", low_input},
          {"low_fraction", low_fraction}};
}

bool BackboneSettings::Validate(std::string* e) const {
  Checker c{e};
  c.Range("input", input, 8, 1024);
  c.Range("width", width, 1, 512);
  c.Range("steps", steps, 0, 100000000);
  c.Range("batch", batch, 1, 4096);
  if (c.ok && fine_layer != 2 && fine_layer != 3) c.Fail("fine_layer: expected 2 or 3, got " + std::to_string(fine_layer));
  c.Range("threads", threads, 1, 256);
  c.Open("lr", lr, 0, 1);
  c.Open("lr_drop", lr_drop, 0, 1);
  c.Open("crop_min", crop_min, 0, 1);
  c.Range("jitter", jitter, 0.0, 0.99);
  c.Range("weight_decay", weight_decay, 0.0, 1.0);
  if (low_input != 0) c.Range("low_input", low_input, 8, input);
  c.Range("low_fraction", low_fraction, 0.0, 0.99);
  return c.ok;
}

DetectorSettings DetectorSettings::ForProfile(const std::string& profile) {
  DetectorSettings s;
  auto& n = s.net;
  if (profile == "paper") {  // DETR's own: lr 1e-4, clip 0.1, weight decay 1e-4, the drop at 2/3
    n.d = 256, n.heads = 8, n.ffn = 2048, n.enc_layers = 6, n.dec_layers = 6, n.queries = 100, n.dn_groups = 5;
    s.steps = 60000, s.batch = 32, s.min_pixels = 100, s.lr = 1e-4, s.clip = 0.1, s.lr_drop = 2.0 / 3;
    s.weight_decay = 1e-4;
  } else if (profile == "default") {
    // d 128, the focal head, the finer map in the last two decoder layers,
    // repeat factor sampling; each setting's measurements:
    // docs/notebook/2026-12-17-perception.md and 2026-12-18-perception.md.
    n.d = 128, n.heads = 8, n.ffn = 256, n.enc_layers = 2, n.dec_layers = 3, n.queries = 16;
    n.dn_groups = 3, n.focal = true, n.fine_layers = 2;
    s.steps = 32000, s.batch = 16, s.min_pixels = 100, s.lr = 5e-4, s.clip = 1.0, s.lr_drop = 0.75;
    s.present_threshold = 0.3, s.weight_decay = 0.05, s.repeat_threshold = 0.1;
  } else {  // tiny; its scores stay low as the default's do, so present from 0.3
    n.d = 64, n.heads = 4, n.ffn = 128, n.enc_layers = 1, n.dec_layers = 2, n.queries = 12, n.dn_groups = 2;
    s.steps = 800, s.batch = 8, s.min_pixels = 8, s.lr = 5e-4, s.clip = 1.0, s.lr_drop = 0.75;
    s.present_threshold = 0.3;
  }
  return s;
}

Status DetectorSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of detector settings");
  pipeline::JsonFields f(j, where);
  if (const Json* nj = f.Sub("net")) {
    if (!nj->is_object()) return Status::InvalidArgument(where + ": net: expected an object, got " + nj->dump());
    pipeline::JsonFields g(*nj, where + ": net");
    g.Get("d", &net.d), g.Get("heads", &net.heads), g.Get("ffn", &net.ffn), g.Get("enc_layers", &net.enc_layers);
    g.Get("dec_layers", &net.dec_layers), g.Get("queries", &net.queries), g.Get("anchors", &net.anchors);
    g.Get("dn_groups", &net.dn_groups), g.Get("dn_box_noise", &net.dn_box_noise);
    g.Get("dn_label_noise", &net.dn_label_noise), g.Get("focal", &net.focal), g.Get("fine_layers", &net.fine_layers);
    g.Get("refine", &net.refine), g.Get("refine_detach", &net.refine_detach);
    ZSNAV_RETURN_IF_ERROR(g.Finish());
  }
  f.Get("steps", &steps), f.Get("batch", &batch), f.Get("threads", &threads), f.Get("lr", &lr), f.Get("clip", &clip);
  f.Get("lr_drop", &lr_drop), f.Get("min_pixels", &min_pixels), f.Get("present_threshold", &present_threshold);
  f.Get("input_dropout", &input_dropout), f.Get("weight_decay", &weight_decay);
  f.Get("repeat_threshold", &repeat_threshold);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json DetectorSettings::ToJson() const {
  const Json n{{"d", net.d},
               {"heads", net.heads},
               {"ffn", net.ffn},
               {"enc_layers", net.enc_layers},
               {"dec_layers", net.dec_layers},
               {"queries", net.queries},
               {"anchors", net.anchors},
               {"dn_groups", net.dn_groups},
               {"dn_box_noise", net.dn_box_noise},
               {"dn_label_noise", net.dn_label_noise},
               {"focal", net.focal},
               {"fine_layers", net.fine_layers},
               {"refine", net.refine},
               {"refine_detach", net.refine_detach}};
  return {{"net", n},
          {"steps", steps},
          {"batch", batch},
          {"threads", threads},
          {"lr", lr},
          {"clip", clip},
          {"lr_drop", lr_drop},
          {"min_pixels", min_pixels},
          {"present_threshold", present_threshold},
          {"input_dropout", input_dropout},
          {"weight_decay", weight_decay},
          {"repeat_threshold", repeat_threshold}};
}

bool DetectorSettings::Validate(std::string* e) const {
  Checker c{e};
  c.Range("net.d", net.d, 1, 4096);
  c.Range("net.heads", net.heads, 1, net.d);
  if (c.ok && net.d % net.heads != 0)
    c.Fail("net.heads: expected a divisor of net.d " + std::to_string(net.d) + ", got " + std::to_string(net.heads));
  c.Range("net.ffn", net.ffn, 1, 65536);
  c.Range("net.enc_layers", net.enc_layers, 0, 64);
  c.Range("net.dec_layers", net.dec_layers, 1, 64);
  c.Range("net.queries", net.queries, 1, 10000);
  c.Range("net.dn_groups", net.dn_groups, 0, 100);
  c.Range("net.dn_box_noise", net.dn_box_noise, 0.0, 1.0);
  c.Range("net.dn_label_noise", net.dn_label_noise, 0.0, 1.0);
  c.Range("net.fine_layers", net.fine_layers, 0, net.dec_layers);
  c.Range("steps", steps, 0, 100000000);
  c.Range("batch", batch, 1, 4096);
  c.Range("threads", threads, 1, 256);
  c.Open("lr", lr, 0, 1);
  c.Open("clip", clip, 0, 1e9);
  c.Open("lr_drop", lr_drop, 0, 1);
  c.Range("min_pixels", min_pixels, 1, 1 << 24);
  c.Range("present_threshold", present_threshold, 0.0, 1.0);
  c.Range("input_dropout", input_dropout, 0.0, 0.99);
  c.Range("weight_decay", weight_decay, 0.0, 1.0);
  c.Range("repeat_threshold", repeat_threshold, 0.0, 1.0);
  return c.ok;
}

pipeline::StatusOr<BackboneSettings> ResolveBackboneSettings(const data::WorldConfig& cfg,
                                                             const std::string& config_path) {
  return Resolve(BackboneFor(cfg), config_path, "backbone");
}

pipeline::StatusOr<DetectorSettings> ResolveDetectorSettings(const data::WorldConfig& cfg,
                                                             const std::string& config_path) {
  return Resolve(DetectorFor(cfg), config_path, "detector");
}

}  // namespace zsnav::stages
