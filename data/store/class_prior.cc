#include "data/store/class_prior.h"

#include <algorithm>
#include <map>

namespace zsnav::data {

pipeline::StatusOr<ClassPrior> BuildClassPrior(const std::vector<NavData>& scenes) {
  ClassPrior p;
  for (const NavData& d : scenes) {
    if (d.split != 0)
      return pipeline::Status::InvalidArgument("class prior: scene " + d.scene + " is of split " +
                                               std::to_string(d.split) + ", expected 0 (training only)");
    for (int t = 0; t < d.num_targets(); ++t) {
      const int cls = d.targets[size_t(2 * t)], kind = d.targets[size_t(2 * t + 1)];
      if (kind != 0 && kind != 1)
        return pipeline::Status::DataError("class prior: training scene " + d.scene + " lists target class " +
                                           std::to_string(cls) + " of kind " + std::to_string(kind) +
                                           ", expected known (0) or unknown (1)");
      p.classes.push_back(cls);
    }
  }
  std::sort(p.classes.begin(), p.classes.end());
  p.classes.erase(std::unique(p.classes.begin(), p.classes.end()), p.classes.end());
  std::map<int, int> index;
  for (size_t k = 0; k < p.classes.size(); ++k) index[p.classes[k]] = int(k);
  const size_t n = p.classes.size();
  p.seen.assign(n, 0);
  p.co.assign(n, std::vector<int64_t>(n, 0));
  std::vector<int> in_view;
  for (const NavData& d : scenes) {
    if (d.visible_offsets.size() != size_t(d.num_states()) + 1 ||
        size_t(d.visible_offsets.back()) != d.visible_instances.size())
      return pipeline::Status::DataError("class prior: scene " + d.scene + ": visible_offsets: expected " +
                                         std::to_string(d.num_states() + 1) + " offsets ending at " +
                                         std::to_string(d.visible_instances.size()) + ", got " +
                                         std::to_string(d.visible_offsets.size()));
    for (int32_t inst : d.visible_instances)
      if (inst < 0 || size_t(inst) >= d.instance_class.size())
        return pipeline::Status::DataError("class prior: scene " + d.scene + ": visible instance " +
                                           std::to_string(inst) + " outside instance_class (" +
                                           std::to_string(d.instance_class.size()) + ")");
  }
  for (const NavData& d : scenes) {
    for (int s = 0; s < d.num_states(); ++s) {
      in_view.clear();
      for (int32_t v = d.visible_offsets[size_t(s)]; v < d.visible_offsets[size_t(s) + 1]; ++v) {
        const int cls = d.instance_class[size_t(d.visible_instances[size_t(v)])];
        auto it = index.find(cls);
        if (it != index.end()) in_view.push_back(it->second);
      }
      std::sort(in_view.begin(), in_view.end());
      in_view.erase(std::unique(in_view.begin(), in_view.end()), in_view.end());
      for (size_t a = 0; a < in_view.size(); ++a) {
        p.seen[size_t(in_view[a])] += 1;
        for (size_t b = a + 1; b < in_view.size(); ++b) {
          p.co[size_t(in_view[a])][size_t(in_view[b])] += 1;
          p.co[size_t(in_view[b])][size_t(in_view[a])] += 1;
        }
      }
    }
  }
  return p;
}

}  // namespace zsnav::data
