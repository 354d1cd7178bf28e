#include "data/catalog/catalog.h"

#include "pipeline/check.h"
#include "pipeline/hash.h"

namespace zsnav::data {

using pipeline::Json;
using pipeline::JsonFields;

extern const char* kEmbeddedCatalogJson;  // catalog_embedded.cc (generated)

const char* TargetKindName(TargetKind k) {
  switch (k) {
    case TargetKind::kKnown:
      return "known";
    case TargetKind::kUnknown:
      return "unknown";
    case TargetKind::kUnseen:
      return "unseen";
    default:
      return "none";
  }
}

int Catalog::FindClass(const std::string& name) const {
  auto it = class_index_.find(name);
  return it == class_index_.end() ? -1 : it->second;
}
int Catalog::FindAttribute(const std::string& name) const {
  for (size_t i = 0; i < attribute_names_.size(); ++i)
    if (attribute_names_[i] == name) return static_cast<int>(i);
  return -1;
}
int Catalog::FindRoomType(const std::string& name) const {
  for (size_t i = 0; i < room_types_.size(); ++i)
    if (room_types_[i] == name) return static_cast<int>(i);
  return -1;
}

TargetKind Catalog::Kind(const std::string& family, int class_id) const {
  auto it = splits_.find(family);
  if (it == splits_.end()) return TargetKind::kNone;
  for (int k = 0; k < 3; ++k)
    for (int c : it->second[static_cast<size_t>(k)])
      if (c == class_id) return static_cast<TargetKind>(k);
  return TargetKind::kNone;
}

const std::vector<int>& Catalog::Targets(const std::string& family, TargetKind kind) const {
  static const std::vector<int> empty;
  auto it = splits_.find(family);
  if (it == splits_.end() || kind == TargetKind::kNone) return empty;
  return it->second[static_cast<size_t>(kind)];
}

StatusOr<Catalog> Catalog::FromJson(const Json& j, const std::string& where) {
  Catalog c;
  c.hash_ = pipeline::HashHex(pipeline::Fnv1a(j.dump()));
  JsonFields f(j, where);
  int64_t version = 0;
  std::string comment;
  f.Get("schema_version", &version);
  f.Get("comment", &comment);
  f.Get("attributes", &c.attribute_names_);
  f.Get("room_types", &c.room_types_);
  const Json* classes = j.contains("classes") ? &j["classes"] : nullptr;
  f.Allow("classes");  // its type is checked below
  const Json* splits = f.Sub("splits");
  const Json* recipes = f.Sub("room_recipes");
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  if (version != 1) return Status::DataError(where + ": schema_version: expected 1, got " + std::to_string(version));
  if (!classes || !classes->is_array())
    return Status::DataError(where + ": field 'classes': expected an array of class objects");
  if (c.attribute_names_.empty()) return Status::DataError(where + ": field 'attributes': expected a non-empty list");

  // Pass 1: names, so `near` may refer forward.
  for (size_t i = 0; i < classes->size(); ++i) {
    const Json& cj = (*classes)[i];
    if (!cj.is_object() || !cj.contains("name") || !cj["name"].is_string())
      return Status::DataError(where + ": classes[" + std::to_string(i) + "]: expected an object with a string 'name'");
    std::string name = cj["name"].get<std::string>();
    if (c.class_index_.count(name))
      return Status::DataError(where + ": classes[" + std::to_string(i) + "]: class '" + name + "' defined twice");
    c.class_index_[name] = static_cast<int>(i);
  }
  const int size_attrs[] = {c.FindAttribute("size_tiny"), c.FindAttribute("size_small"), c.FindAttribute("size_medium"),
                            c.FindAttribute("size_large"), c.FindAttribute("size_huge")};
  for (size_t i = 0; i < classes->size(); ++i) {
    const Json& cj = (*classes)[i];
    ClassDef d;
    d.id = static_cast<int>(i);
    std::string w = where + ": classes[" + std::to_string(i) + "]";
    JsonFields cf(cj, w);
    std::vector<std::string> attrs, near;
    std::string placement;
    std::vector<double> dims;
    cf.Get("name", &d.name);
    cf.Get("kind", &d.kind);
    cf.Get("attributes", &attrs);
    cf.Get("placement", &placement);
    cf.Get("parents", &d.parents);
    cf.Get("rooms", &d.rooms);
    cf.Get("near", &near);
    cf.Get("surface", &d.surface);
    w = where + ": class '" + d.name + "'";
    if (cj.contains("dims")) {
      if (!cj["dims"].is_array() || cj["dims"].size() != 3)
        return Status::DataError(w + ": field 'dims': expected [width, depth, height] in metres, got " +
                                 cj["dims"].dump());
      for (int k = 0; k < 3; ++k) {
        if (!cj["dims"][k].is_number()) return Status::DataError(w + ": field 'dims': expected numbers");
        d.dims[k] = cj["dims"][k].get<float>();
      }
    }
    cf.Allow("dims");
    ZSNAV_RETURN_IF_ERROR(cf.Finish());
    if (d.kind != "furniture" && d.kind != "object" && d.kind != "structure")
      return Status::DataError(w + ": field 'kind': expected furniture|object|structure, got '" + d.kind + "'");
    static const std::map<std::string, Placement> kPlace = {{"wall", Placement::kWall},
                                                            {"free", Placement::kFree},
                                                            {"wall_mount", Placement::kWallMount},
                                                            {"surface", Placement::kSurface},
                                                            {"structure", Placement::kStructure}};
    auto pit = kPlace.find(placement);
    if (pit == kPlace.end())
      return Status::DataError(w + ": field 'placement': expected wall|free|wall_mount|surface|structure, got '" +
                               placement + "'");
    d.placement = pit->second;
    d.attributes.assign(c.attribute_names_.size(), 0);
    for (const auto& a : attrs) {
      int ai = c.FindAttribute(a);
      if (ai < 0) return Status::DataError(w + ": attribute '" + a + "' is not in the catalog's attribute list");
      d.attributes[static_cast<size_t>(ai)] = 1;
    }
    int nsize = 0;
    for (int s : size_attrs) nsize += d.Has(s);
    if (nsize != 1)
      return Status::DataError(w + ": expected exactly one size_* attribute, got " + std::to_string(nsize));
    for (const auto& n : near) {
      int ni = c.FindClass(n);
      if (ni < 0) return Status::DataError(w + ": field 'near': unknown class '" + n + "'");
      d.near.push_back(ni);
    }
    for (const auto& r : d.rooms)
      if (c.FindRoomType(r) < 0) return Status::DataError(w + ": field 'rooms': unknown room type '" + r + "'");
    if (d.placement == Placement::kSurface && d.parents.empty())
      return Status::DataError(w + ": placement 'surface' needs a non-empty 'parents' list");
    c.classes_.push_back(std::move(d));
  }

  // Splits: every class exists, is in at most one split of a family.
  if (!splits) return Status::DataError(where + ": field 'splits' missing");
  for (auto it = splits->begin(); it != splits->end(); ++it) {
    std::string fw = where + ": splits." + it.key();
    JsonFields sf(it.value(), fw);
    std::vector<std::string> names[3];
    sf.Get("known", &names[0]);
    sf.Get("unknown", &names[1]);
    sf.Get("unseen", &names[2]);
    ZSNAV_RETURN_IF_ERROR(sf.Finish());
    std::vector<std::vector<int>> ids(3);
    std::map<int, int> seen;
    for (int k = 0; k < 3; ++k) {
      for (const auto& n : names[k]) {
        int id = c.FindClass(n);
        if (id < 0) return Status::DataError(fw + ": unknown class '" + n + "'");
        if (seen.count(id))
          return Status::DataError(fw + ": class '" + n + "' is in two splits (" +
                                   TargetKindName(TargetKind(seen[id])) + " and " + TargetKindName(TargetKind(k)) +
                                   "); expected each class in one split");
        seen[id] = k;
        ids[static_cast<size_t>(k)].push_back(id);
      }
    }
    c.splits_[it.key()] = ids;
  }

  // Recipes: one per room type.
  if (!recipes) return Status::DataError(where + ": field 'room_recipes' missing");
  c.recipes_.resize(c.room_types_.size());
  for (size_t r = 0; r < c.room_types_.size(); ++r) {
    const std::string& rt = c.room_types_[r];
    if (!recipes->contains(rt)) return Status::DataError(where + ": room_recipes: room type '" + rt + "' missing");
    const Json& rj = (*recipes)[rt];
    JsonFields rf(rj, where + ": room_recipes." + rt);
    rf.Get("objects", &c.recipes_[r].object_probability);
    const Json* furn = rj.contains("furniture") ? &rj["furniture"] : nullptr;
    rf.Allow("furniture");
    if (furn && furn->is_array()) {
      for (const auto& item : *furn) {
        if (!item.is_array() || item.size() != 3 || !item[0].is_string() || !item[1].is_number_integer() ||
            !item[2].is_number_integer())
          return Status::DataError(where + ": room_recipes." + rt + ".furniture: expected [class, min, max], got " +
                                   item.dump());
        int id = c.FindClass(item[0].get<std::string>());
        if (id < 0) return Status::DataError(where + ": room_recipes." + rt + ": unknown class " + item[0].dump());
        c.recipes_[r].furniture.push_back({id, item[1].get<int>(), item[2].get<int>()});
      }
    }
    ZSNAV_RETURN_IF_ERROR(rf.Finish());
  }
  return c;
}

StatusOr<Catalog> Catalog::FromFile(const std::string& path) {
  auto j = pipeline::ReadJsonFile(path);
  if (!j.ok()) return j.status();
  return FromJson(j.value(), path);
}

const std::string& Catalog::EmbeddedText() {
  static const std::string text = kEmbeddedCatalogJson;
  return text;
}

const Catalog& Catalog::Embedded() {
  static const Catalog c = [] {
    auto r = FromJson(Json::parse(EmbeddedText()), "embedded catalog.json");
    ZSNAV_CHECK(r.ok()) << r.status().ToString();
    return r.take();
  }();
  return c;
}

}  // namespace zsnav::data
