// The object catalog: classes with AI2-THOR-style binary attributes (the
// paper's attribute embedding), geometry, placement rules, room recipes and
// the paper's class splits per world family. Shipped as
// data/catalog/catalog.json and embedded in the binary.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::data {

using pipeline::Status;
using pipeline::StatusOr;

// What a target class is to the agent in one family (paper, Task Definition).
enum class TargetKind : int { kNone = -1, kKnown = 0, kUnknown = 1, kUnseen = 2 };
const char* TargetKindName(TargetKind k);  // "known", "unknown", "unseen", "none"

enum class Placement { kWall, kFree, kWallMount, kSurface, kStructure };

struct ClassDef {
  int id = -1;
  std::string name;
  std::string kind;                 // "furniture", "object", "structure"
  std::vector<uint8_t> attributes;  // one 0/1 per Catalog::attribute_names
  float dims[3] = {0, 0, 0};        // width (x), depth (z), height (y), metres
  Placement placement = Placement::kFree;
  std::vector<std::string> parents;  // surface kinds it may rest on
  std::vector<std::string> rooms;    // room types it appears in
  std::vector<int> near;             // classes it is placed near
  std::string surface;               // surface kind it offers ("" = none)
  bool Has(int attribute) const { return attribute >= 0 && attributes[attribute]; }
};

struct RoomRecipe {
  struct Item {
    int class_id;
    int min, max;
  };
  std::vector<Item> furniture;
  double object_probability = 0.7;  // per candidate surface class
};

class Catalog {
 public:
  // Parses and validates; `where` names the source in messages.
  static StatusOr<Catalog> FromJson(const pipeline::Json& j, const std::string& where);
  static StatusOr<Catalog> FromFile(const std::string& path);
  // The catalog compiled into the binary (data/catalog/catalog.json).
  static const Catalog& Embedded();
  static const std::string& EmbeddedText();

  const std::vector<ClassDef>& classes() const { return classes_; }
  const ClassDef& cls(int id) const { return classes_[static_cast<size_t>(id)]; }
  const std::vector<std::string>& attribute_names() const { return attribute_names_; }
  const std::vector<std::string>& room_types() const { return room_types_; }
  int num_attributes() const { return static_cast<int>(attribute_names_.size()); }
  // -1 when absent.
  int FindClass(const std::string& name) const;
  int FindAttribute(const std::string& name) const;
  int FindRoomType(const std::string& name) const;
  bool HasFamily(const std::string& family) const { return splits_.count(family) > 0; }
  // The kind of `class_id` in `family` (kNone: not a target there).
  TargetKind Kind(const std::string& family, int class_id) const;
  // Target classes of one kind in a family, in the table's order.
  const std::vector<int>& Targets(const std::string& family, TargetKind kind) const;
  const RoomRecipe& recipe(int room_type) const { return recipes_[static_cast<size_t>(room_type)]; }
  // Hash of the canonical JSON it was read from.
  const std::string& hash() const { return hash_; }

 private:
  std::vector<ClassDef> classes_;
  std::vector<std::string> attribute_names_, room_types_;
  std::map<std::string, int> class_index_;
  std::map<std::string, std::vector<std::vector<int>>> splits_;  // family -> [known, unknown, unseen]
  std::vector<RoomRecipe> recipes_;
  std::string hash_;
};

}  // namespace zsnav::data
