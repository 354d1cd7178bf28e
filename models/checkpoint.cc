#include "models/checkpoint.h"

#include <cstdio>

#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "pipeline/json_config.h"

namespace zsnav::models {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;
using pipeline::Status;

namespace {
constexpr int64_t kSchema = 1;

Status WriteMat(H5File* f, const std::string& name, const Mat<float>& m) {
  return f->Write(name, Dims{hsize_t(m.rows()), hsize_t(m.cols())}, m.data());
}

Status ReadMat(const H5File& f, const std::string& name, const Mat<float>& like, Mat<float>* out) {
  auto shape = f.Shape<float>(name);
  if (!shape.ok()) return shape.status();
  const Dims d = shape.value();
  if (d.size() != 2 || d[0] != hsize_t(like.rows()) || d[1] != hsize_t(like.cols()))
    return Status::DataError(f.path() + ":" + name + ": shape " + pipeline::DimsString(d) + " in the checkpoint, (" +
                             std::to_string(like.rows()) + "," + std::to_string(like.cols()) +
                             ") in the model. Hint: a checkpoint of another architecture?");
  std::vector<float> v;
  ZSNAV_RETURN_IF_ERROR(f.Read(name, &v));
  *out = Eigen::Map<Mat<float>>(v.data(), like.rows(), like.cols());
  return Status::Ok();
}
}  // namespace

Status WriteCheckpoint(H5File* file, const std::vector<Param<float>*>& params, Adam<float>* adam,
                       const CheckpointExtras& extras) {
  H5File& h = *file;
  {
    std::map<std::string, int> seen;
    for (size_t i = 0; i < params.size(); ++i) {
      const Param<float>* p = params[i];
      if (seen.count(p->name)) return Status::Internal("SaveCheckpoint(): parameter name '" + p->name + "' twice");
      seen[p->name] = 1;
      ZSNAV_RETURN_IF_ERROR(WriteMat(&h, "/params/" + p->name, p->value));
      if (adam) {
        const auto& s = adam->state()[i];
        ZSNAV_RETURN_IF_ERROR(WriteMat(&h, "/adam/" + p->name + "/m", s.m));
        ZSNAV_RETURN_IF_ERROR(WriteMat(&h, "/adam/" + p->name + "/v", s.v));
        ZSNAV_RETURN_IF_ERROR(WriteMat(&h, "/adam/" + p->name + "/vmax", s.vmax));
      }
    }
    for (const auto& [name, m] : extras.buffers) ZSNAV_RETURN_IF_ERROR(WriteMat(&h, "/buffers/" + name, m));
    ZSNAV_RETURN_IF_ERROR(h.SetAttr("/", "zsnav_checkpoint_schema", kSchema));
    ZSNAV_RETURN_IF_ERROR(h.SetAttr("/", "adam_step", int64_t{adam ? adam->step() : -1}));
    ZSNAV_RETURN_IF_ERROR(h.SetAttr("/", "counters", Json(extras.counters).dump()));
    ZSNAV_RETURN_IF_ERROR(h.SetAttr("/", "rng", Json(extras.rng_state).dump()));
  }
  return Status::Ok();
}

Status SaveCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                      const CheckpointExtras& extras) {
  return SaveCheckpoint(path, params, adam, extras, nullptr);
}

Status SaveCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                      const CheckpointExtras& extras, const std::function<Status(H5File*)>& more) {
  const std::string partial = path + ".partial";
  {
    auto f = H5File::Create(partial);
    if (!f.ok()) return f.status();
    ZSNAV_RETURN_IF_ERROR(WriteCheckpoint(&f.value(), params, adam, extras));
    if (more) ZSNAV_RETURN_IF_ERROR(more(&f.value()));
    ZSNAV_RETURN_IF_ERROR(f.value().SetAttr("/", "zsnav_complete", int64_t{1}));
    ZSNAV_RETURN_IF_ERROR(f.value().Close());
  }
  if (std::rename(partial.c_str(), path.c_str()) != 0)
    return Status::IoError("SaveCheckpoint(): cannot rename '" + partial + "' to '" + path + "'");
  return Status::Ok();
}

Status LoadCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                      CheckpointExtras* extras) {
  auto f = H5File::Open(path);
  if (!f.ok()) return f.status();
  return ReadCheckpoint(f.value(), params, adam, extras);
}

Status ReadCheckpoint(const H5File& h, const std::vector<Param<float>*>& params, Adam<float>* adam,
                      CheckpointExtras* extras) {
  const std::string& path = h.path();
  auto schema = h.GetAttrInt("/", "zsnav_checkpoint_schema");
  if (!schema.ok()) return Status::DataError(path + ": not a zsnav checkpoint (no zsnav_checkpoint_schema)");
  if (schema.value() != kSchema)
    return Status::DataError(path + ": zsnav_checkpoint_schema: expected " + std::to_string(kSchema) + ", got " +
                             std::to_string(schema.value()));
  auto complete = h.GetAttrInt("/", "zsnav_complete");
  if (!complete.ok() || complete.value() != 1) return Status::DataError(path + ": checkpoint is incomplete");
  // Read everything first; assign only when all of it checks out.
  std::vector<Mat<float>> values(params.size()), m(params.size()), v(params.size()), vmax(params.size());
  for (size_t i = 0; i < params.size(); ++i) {
    const std::string name = "/params/" + params[i]->name;
    if (!h.Exists(name))
      return Status::DataError(path + ": parameter '" + params[i]->name + "' missing from the checkpoint");
    ZSNAV_RETURN_IF_ERROR(ReadMat(h, name, params[i]->value, &values[i]));
    if (adam) {
      const std::string a = "/adam/" + params[i]->name;
      if (!h.Exists(a + "/m"))
        return Status::DataError(path + ": optimizer state of '" + params[i]->name + "' missing");
      ZSNAV_RETURN_IF_ERROR(ReadMat(h, a + "/m", params[i]->value, &m[i]));
      ZSNAV_RETURN_IF_ERROR(ReadMat(h, a + "/v", params[i]->value, &v[i]));
      ZSNAV_RETURN_IF_ERROR(ReadMat(h, a + "/vmax", params[i]->value, &vmax[i]));
    }
  }
  std::map<std::string, Mat<float>> buffers;
  if (extras)
    for (const auto& [name, like] : extras->buffers) {
      if (!h.Exists("/buffers/" + name))
        return Status::DataError(path + ": buffer '" + name + "' missing from the checkpoint");
      ZSNAV_RETURN_IF_ERROR(ReadMat(h, "/buffers/" + name, like, &buffers[name]));
    }
  auto step = h.GetAttrInt("/", "adam_step");
  auto counters = h.GetAttrString("/", "counters");
  auto rng = h.GetAttrString("/", "rng");
  if (!step.ok() || !counters.ok() || !rng.ok()) return Status::DataError(path + ": checkpoint attributes missing");
  Json cj = Json::parse(counters.value(), nullptr, false), rj = Json::parse(rng.value(), nullptr, false);
  if (!cj.is_object() || !rj.is_array()) return Status::DataError(path + ": counters/rng attributes are not JSON");
  for (size_t i = 0; i < params.size(); ++i) {
    params[i]->value = std::move(values[i]);
    if (adam) {
      adam->state()[i].m = std::move(m[i]);
      adam->state()[i].v = std::move(v[i]);
      adam->state()[i].vmax = std::move(vmax[i]);
    }
  }
  if (adam) adam->set_step(step.value());
  if (extras) {
    extras->counters = cj.get<std::map<std::string, int64_t>>();
    extras->rng_state = rj.get<std::vector<uint64_t>>();
    extras->buffers = std::move(buffers);
  }
  return Status::Ok();
}

}  // namespace zsnav::models
