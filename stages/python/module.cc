// The zsnav Python module (pybind11): worlds, an environment with the
// Gymnasium signatures, the evaluator for a Python policy (or a trained
// checkpoint), and a reader of every HDF5 artifact. A front end like the
// CLI: every number comes from the same C++ paths (OfflineEnv, NavReader,
// RunEpisodes, Aggregate), so a policy scores here what `zsnav evaluate`
// would print.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "data/catalog/catalog.h"
#include "data/env/offline_env.h"
#include "data/world/world_config.h"
#include "pipeline/h5.h"
#include "pipeline/rng.h"
#include "stages/eval/evaluate.h"
#include "stages/nav/agent.h"
#include "stages/nav/run_files.h"
#include "stages/nav/train_settings.h"
#include "stages/python/artifact_reader.h"
#include "stages/world/world_stages.h"

namespace py = pybind11;

namespace zsnav::python {
namespace {

using pipeline::Json;
using stages::Loaded;

// A failed Status becomes a Python exception carrying its message.
template <class T>
T Take(pipeline::StatusOr<T> s) {
  if (!s.ok()) throw std::runtime_error(s.status().ToString());
  return s.take();
}
void Check(const pipeline::Status& s) {
  if (!s.ok()) throw std::runtime_error(s.ToString());
}

py::object ToPy(const Json& j) { return py::module_::import("json").attr("loads")(j.dump()); }

constexpr const char* kActions[] = {"MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Done"};
const std::set<std::string> kObservations = {"rgb", "depth", "map", "objects", "target", "uoi"};

class World {
 public:
  explicit World(std::string dir) : dir_(std::move(dir)), cfg_(Take(stages::LoadWorld(dir_))) {}
  const std::string& path() const { return dir_; }
  const data::WorldConfig& config() const { return cfg_; }
  py::object ConfigDict() const { return ToPy(cfg_.ToJson()); }
  std::vector<std::string> Scenes(const std::string& split) const {
    const int s = data::SplitIndex(split);
    if (s < 0) throw std::invalid_argument("split: expected train | val | test, got '" + split + "'");
    std::vector<std::string> out;
    for (const auto& spec : data::ListScenes(cfg_))
      if (spec.split == s) out.push_back(spec.name);
    return out;
  }
  py::list Episodes(const std::string& split) const {
    const Loaded l = Take(stages::LoadForEvaluation(dir_, cfg_, split, /*perceive=*/false));
    py::list out;
    for (size_t i = 0; i < l.list.size(); ++i) out.append(EpisodeDict(l, i));
    return out;
  }
  static py::dict EpisodeDict(const Loaded& l, size_t i) {
    const data::Episode& e = l.list[i];
    py::dict d;
    d["index"] = i;
    d["scene"] = l.world.names[size_t(e.scene)];
    d["scene_index"] = e.scene;
    d["start"] = e.start;
    d["target_class"] = e.target_class;
    d["target"] = data::Catalog::Embedded().cls(e.target_class).name;
    d["kind"] = stages::kKindNames[e.kind];
    d["lstar"] = e.lstar;
    d["max_steps"] = e.max_steps;
    return d;
  }

 private:
  std::string dir_;
  data::WorldConfig cfg_;
};

// Observations of one state, as NumPy arrays, for the kinds asked for.
class ObsBuilder {
 public:
  ObsBuilder(const World& w, const Loaded* l, std::vector<std::string> kinds)
      : dir_(w.path()), l_(l), kinds_(std::move(kinds)) {
    for (const auto& k : kinds_)
      if (!kObservations.count(k))
        throw std::invalid_argument("observations: expected some of rgb, depth, map, objects, target, uoi; got '" +
                                    k + "'");
    if (Perceived(kinds_)) reader_ = std::make_unique<stages::NavReader>(&l_->world);
  }
  static bool Perceived(const std::vector<std::string>& kinds) {
    for (const auto& k : kinds)
      if (k == "map" || k == "objects" || k == "target" || k == "uoi") return true;
    return false;
  }
  static bool WantsUoi(const std::vector<std::string>& kinds) {
    for (const auto& k : kinds)
      if (k == "uoi") return true;
    return false;
  }

  py::dict Build(int scene, int state, int target_class) {
    const stages::NavWorld& w = l_->world;
    py::dict obs;
    for (const auto& k : kinds_) {
      if (k == "rgb" || k == "depth") {
        pipeline::H5File& f = Frames(scene);
        const auto h = hsize_t(w.scenes[size_t(scene)].image_height), wd = hsize_t(w.scenes[size_t(scene)].image_width);
        if (k == "rgb") {
          py::array_t<uint8_t> a({py::ssize_t(h), py::ssize_t(wd), py::ssize_t(3)});
          Check(f.ReadBlock<uint8_t>("rgb", hsize_t(state), {1, h, wd, 3}, a.mutable_data()));
          obs["rgb"] = a;
        } else {
          std::vector<uint16_t> mm(size_t(h * wd));
          Check(f.ReadBlock<uint16_t>("depth", hsize_t(state), {1, h, wd}, mm.data()));
          py::array_t<float> a({py::ssize_t(h), py::ssize_t(wd)});
          float* p = a.mutable_data();
          for (size_t i = 0; i < mm.size(); ++i) p[i] = float(mm[i]) * 1e-3f;  // metres; 0 = no surface
          obs["depth"] = a;
        }
      } else if (k == "map") {
        py::array_t<float> a({py::ssize_t(w.channels), py::ssize_t(w.side), py::ssize_t(w.side)});
        Check(reader_->FillMap(scene, state, a.mutable_data()));
        obs["map"] = a;
      } else if (k == "objects") {
        py::array_t<float> a({py::ssize_t(w.classes), py::ssize_t(w.det_dim + 5)});
        Check(reader_->FillDetections(scene, state, a.mutable_data()));
        obs["objects"] = a;
      } else if (k == "target") {
        const auto& t = w.Target(target_class);
        obs["target"] = py::array_t<float>(py::ssize_t(t.size()), t.data());
      } else if (k == "uoi") {
        // A known target has no UOI row: CLS 0 and a zero f_t.
        py::array_t<float> ft(py::ssize_t(w.uoi_dim));
        float cls = 0;
        std::fill(ft.mutable_data(), ft.mutable_data() + w.uoi_dim, 0.0f);
        if (!w.IsKnown(target_class)) Check(reader_->FillUoi(scene, state, target_class, &cls, ft.mutable_data()));
        obs["uoi_cls"] = cls;
        obs["uoi_ft"] = ft;
      }
    }
    return obs;
  }

 private:
  pipeline::H5File& Frames(int scene) {
    auto it = frames_.find(scene);
    if (it == frames_.end())
      it = frames_
               .emplace(scene, Take(pipeline::H5File::Open(stages::WorldPaths{dir_}.frames(
                                   l_->world.names[size_t(scene)]))))
               .first;
    return it->second;
  }
  std::string dir_;
  const Loaded* l_;
  std::vector<std::string> kinds_;
  std::unique_ptr<stages::NavReader> reader_;
  std::map<int, pipeline::H5File> frames_;
};

// A trained checkpoint as a policy: policy(obs, info) -> action, greedy,
// its observation looked up from info (scene_index, state, target_class).
class CheckpointPolicy {
 public:
  CheckpointPolicy(std::shared_ptr<const Loaded> l, const std::string& path)
      : l_(std::move(l)), model_(Take(stages::LoadModel(path))) {
    Check(stages::CheckModelFitsWorld(model_, path, l_->world));
    agent_ = std::make_unique<stages::NetAgent>(&l_->world, model_);
  }
  void Reset(uint64_t seed) { agent_->Reset(seed); }
  int Act(const py::dict& info) {
    models::AgentInput in;
    in.step = info["step"].cast<int>();
    in.scene = info["scene_index"].cast<int>();
    in.state = info["state"].cast<int>();
    in.target_class = info["target_class"].cast<int>();
    return agent_->Act(in);
  }
  models::Agent* agent() { return agent_.get(); }
  const std::string& model() const { return model_.model; }

 private:
  std::shared_ptr<const Loaded> l_;
  stages::LoadedModel model_;
  std::unique_ptr<stages::NetAgent> agent_;
};

py::dict Info(const Loaded& l, size_t episode, int state, int step) {
  py::dict d = World::EpisodeDict(l, episode);
  d["episode"] = episode;
  d["state"] = state;
  d["step"] = step;
  return d;
}

// A Python callable (obs, info) -> action as an evaluation agent; its
// reset(seed), when it has one, is called at each episode's start.
class PyAgent : public models::Agent {
 public:
  PyAgent(py::object policy, ObsBuilder* obs, const Loaded* l) : policy_(std::move(policy)), obs_(obs), l_(l) {}
  void Reset(uint64_t seed) override {
    // RunEpisodes resets once per episode, in order, for each seed in turn.
    episode_ = (episode_ + 1) % long(l_->list.size());
    if (py::hasattr(policy_, "reset")) policy_.attr("reset")(seed);
  }
  int Act(const models::AgentInput& in) override {
    py::dict info = Info(*l_, size_t(episode_), in.state, in.step);
    const int a = policy_(obs_->Build(in.scene, in.state, in.target_class), info).cast<int>();
    if (a < 0 || a > 5) throw std::invalid_argument("policy: expected an action 0..5, got " + std::to_string(a));
    return a;
  }
 private:
  py::object policy_;
  ObsBuilder* obs_;
  const Loaded* l_;
  long episode_ = -1;
};

class NavEnv {
 public:
  NavEnv(const World& w, const std::string& split, std::vector<std::string> observations, const std::string& obs_store)
      : world_(w) {
    const bool perceive = ObsBuilder::Perceived(observations);
    l_ = std::make_shared<const Loaded>(Take(
        stages::LoadForEvaluation(w.path(), w.config(), split, perceive, obs_store,
                                  ObsBuilder::WantsUoi(observations) ? stages::UoiSource::kUoi : stages::UoiSource::kNone)));
    if (l_->list.empty()) throw std::runtime_error(w.path() + ": split " + split + " has no episode");
    split_ = split;
    obs_ = std::make_unique<ObsBuilder>(w, l_.get(), std::move(observations));
    env_ = std::make_unique<data::OfflineEnv>(&l_->world.scenes);
  }

  py::tuple Reset(std::optional<uint64_t> seed, std::optional<py::dict> options) {
    if (seed) rng_ = pipeline::Rng(pipeline::SplitSeed(*seed, "python-env", 0));
    if (options && options->contains("episode")) {
      const long i = (*options)["episode"].cast<long>();
      if (i < 0 || size_t(i) >= l_->list.size())
        throw std::out_of_range("options['episode']: expected 0.." + std::to_string(l_->list.size() - 1) + ", got " +
                                std::to_string(i));
      episode_ = size_t(i);
    } else {
      episode_ = size_t(rng_.Below(l_->list.size()));
    }
    env_->Reset(l_->list[episode_]);
    return py::make_tuple(Observe(), Info(*l_, episode_, env_->state(), 0));
  }

  py::tuple Step(int action) {
    if (env_->done()) throw std::runtime_error("step(): the episode is over; call reset()");
    if (action < 0 || action > 5) throw std::invalid_argument("step(): expected an action 0..5, got " +
                                                               std::to_string(action));
    const data::StepResult r = env_->Step(action);
    const bool terminated = action == 5;  // Done ends the episode, found or not
    const bool truncated = r.done && !terminated;
    py::dict info = Info(*l_, episode_, r.state, env_->steps());
    info["success"] = r.success;
    info["moved"] = r.moved;
    return py::make_tuple(Observe(), r.reward, terminated, truncated, info);
  }

  int OptimalAction() const { return env_->OptimalAction(); }
  std::shared_ptr<CheckpointPolicy> LoadPolicy(const std::string& path) {
    return std::make_shared<CheckpointPolicy>(l_, path);
  }

  // Every episode of the split, `seeds` times, as `zsnav evaluate` runs them.
  py::object Evaluate(py::object policy, int seeds, const std::string& name, const std::string& out) {
    if (seeds < 1) throw std::invalid_argument("seeds: expected >= 1, got " + std::to_string(seeds));
    stages::EvalOptions o;
    o.world = world_.path(), o.split = split_, o.seeds = seeds, o.agent = name;
    // A checkpoint runs in C++ (its NetAgent); anything else is called from here.
    std::unique_ptr<PyAgent> py_agent;
    models::Agent* agent = nullptr;
    if (py::isinstance<CheckpointPolicy>(policy)) {
      auto* cp = policy.cast<CheckpointPolicy*>();
      agent = cp->agent();
      if (name.empty()) o.agent = cp->model();
    } else {
      py_agent = std::make_unique<PyAgent>(policy, obs_.get(), l_.get());
      agent = py_agent.get();
      if (name.empty()) o.agent = "python";
    }
    const auto results = stages::EvaluateAgent(*l_, agent, seeds);
    const Json j = stages::ResultJson(o, world_.config(), stages::Aggregate(results), results, *l_);
    if (!out.empty()) Check(pipeline::WriteFileAtomic(out, j.dump(2) + "\n"));
    return ToPy(j);
  }

  size_t num_episodes() const { return l_->list.size(); }
  const std::string& split() const { return split_; }

 private:
  py::dict Observe() {
    const data::Episode& e = l_->list[episode_];
    return obs_->Build(e.scene, env_->state(), e.target_class);
  }
  const World& world_;
  std::string split_;
  std::shared_ptr<const Loaded> l_;
  std::unique_ptr<ObsBuilder> obs_;
  std::unique_ptr<data::OfflineEnv> env_;
  pipeline::Rng rng_{pipeline::SplitSeed(0, "python-env", 0)};
  size_t episode_ = 0;
};

}  // namespace
}  // namespace zsnav::python

PYBIND11_MODULE(zsnav, m) {
  using namespace zsnav::python;
  m.doc() = "zsnav: zero-shot object navigation worlds, environments, evaluation and artifacts";
  m.attr("ACTIONS") = std::vector<std::string>(std::begin(kActions), std::end(kActions));
  py::class_<World>(m, "World", "A zsnav world folder (zsnav world / make world)")
      .def(py::init<std::string>(), py::arg("path"))
      .def_property_readonly("path", &World::path)
      .def_property_readonly("config", &World::ConfigDict, "world.json as a dict")
      .def("scenes", &World::Scenes, py::arg("split"), "scene names of a split: train | val | test")
      .def("episodes", &World::Episodes, py::arg("split"),
           "a split's episodes as dicts (val/test: the episode file's; train: the evaluation draws)");
  py::class_<CheckpointPolicy, std::shared_ptr<CheckpointPolicy>>(m, "CheckpointPolicy",
                                                                  "a trained checkpoint, greedy: policy(obs, info)")
      .def("reset", &CheckpointPolicy::Reset, py::arg("seed") = 0)
      .def("__call__", [](CheckpointPolicy& p, const py::object&, const py::dict& info) { return p.Act(info); },
           py::arg("obs"), py::arg("info"))
      .def_property_readonly("model", &CheckpointPolicy::model);
  py::class_<NavEnv>(m, "NavEnv",
                     "the offline navigation environment of a world's split, with Gymnasium's reset and step")
      .def(py::init<const World&, const std::string&, std::vector<std::string>, const std::string&>(), py::arg("world"),
           py::arg("split") = "val", py::arg("observations") = std::vector<std::string>{"rgb", "depth"},
           py::arg("obs_store") = "auto", py::keep_alive<1, 2>())
      .def("reset", &NavEnv::Reset, py::arg("seed") = py::none(), py::arg("options") = py::none(),
           "-> (obs, info); options={'episode': i} picks the split's i-th episode, else one is drawn")
      .def("step", &NavEnv::Step, py::arg("action"), "-> (obs, reward, terminated, truncated, info)")
      .def("optimal_action", &NavEnv::OptimalAction, "the shortest-path action from the current state")
      .def("load_policy", &NavEnv::LoadPolicy, py::arg("checkpoint"), "a trained checkpoint as a policy")
      .def("evaluate", &NavEnv::Evaluate, py::arg("policy"), py::arg("seeds") = 1, py::arg("name") = "",
           py::arg("out") = "",
           "every episode of the split under policy(obs, info) -> action (its reset(seed) called per episode); "
           "the dict zsnav evaluate --out writes")
      .def_property_readonly("num_episodes", &NavEnv::num_episodes)
      .def_property_readonly("split", &NavEnv::split);
  m.def("read_artifact", &ReadArtifact, py::arg("path"),
        "every attribute and dataset of a zsnav HDF5 file: {'attrs': {...}, 'datasets': {'/name': ndarray}}");
}
