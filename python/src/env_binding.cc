// erlvlm::env as _erlvlm.Env and _erlvlm.VecEnv: arrays in, new arrays out (Python owns every
// observation and frame it is given). The Gymnasium classes are Python (erlvlm/envs.py).
#include <cmath>
#include <cstring>
#include <memory>
#include <optional>

#include "common.h"
#include "erlvlm/core/error.h"
#include "erlvlm/env/env.h"
#include "vec_env.h"

namespace erlvlm::python {
namespace {

py::array_t<double> vector_array(const std::vector<double>& v) {
  py::array_t<double> out(static_cast<ssize_t>(v.size()));
  std::memcpy(out.mutable_data(), v.data(), v.size() * sizeof(double));
  return out;
}

// Copies a 1-d array of `size` numbers into `out`, or says which argument is wrong.
void read_vector(const F64Array& a, size_t size, const char* what, std::vector<double>& out) {
  if (a.ndim() != 1 || static_cast<size_t>(a.shape(0)) != size)
    throw Error(std::string(what) + ": expected " + std::to_string(size) + " numbers, got an array of " +
                std::to_string(a.size()) + " in " + std::to_string(a.ndim()) + " dims");
  out.assign(a.data(), a.data() + size);
}

// StepInfo's numbers, in the order and with the names the Python info dicts use.
struct InfoField {
  const char* name;
  double env::StepInfo::*member;
};
constexpr InfoField kInfoFields[] = {
    {"progress", &env::StepInfo::progress},           {"near_object", &env::StepInfo::near_object},
    {"grasp_success", &env::StepInfo::grasp_success}, {"grasp_reward", &env::StepInfo::grasp_reward},
    {"in_place_reward", &env::StepInfo::in_place_reward}, {"obj_to_target", &env::StepInfo::obj_to_target},
    {"unscaled_reward", &env::StepInfo::unscaled_reward}};
constexpr size_t kNumInfoFields = sizeof kInfoFields / sizeof kInfoFields[0];

py::tuple space_arrays(const env::Space& s) { return py::make_tuple(vector_array(s.low), vector_array(s.high)); }

class PyEnv {
 public:
  explicit PyEnv(const std::vector<std::string>& overrides)
      : config_(config_from(env::env_config_schema(), overrides)), env_(env::make_env(config_)) {}

  env::Env& env() { return *env_; }
  int64_t image_size() const { return config_.get_int("image_size"); }

  py::array_t<double> reset(std::optional<uint64_t> seed) { return vector_array(env_->reset(seed)); }

  py::tuple step(const F64Array& action) {
    read_vector(action, env_->action_space().size(), "step(action)", action_);
    const env::StepResult& r = env_->step(action_);
    py::dict info;
    info["success"] = r.info.success;
    for (const auto& f : kInfoFields) info[f.name] = r.info.*f.member;
    return py::make_tuple(vector_array(r.observation), r.reward, r.terminated, r.truncated, info);
  }

  py::array_t<uint8_t> render() {
    Image frame;
    {
      py::gil_scoped_release release;
      frame = env_->render();
    }
    return image_array(frame);
  }

  py::array_t<double> expert_action(const F64Array& observation) {
    std::vector<double> obs;
    read_vector(observation, env_->observation_space().size(), "expert_action(observation)", obs);
    return vector_array(env_->expert_action(obs));
  }

  void set_state(const F64Array& state) {
    std::vector<double> s(state.data(), state.data() + state.size());
    env_->set_state(s);
  }

 private:
  Config config_;
  std::unique_ptr<env::Env> env_;
  std::vector<double> action_;
};

// Gymnasium 1.x's vector semantics (autoreset mode NEXT_STEP): the step after an env's episode
// ended resets that env instead, returning its first observation with reward 0, not terminated,
// not truncated, and its info entries masked out (the `_name` arrays are False there).
class PyVecEnv {
 public:
  PyVecEnv(const std::vector<std::string>& overrides, int num_envs, int threads)
      : config_(config_from(env::env_config_schema(), overrides)) {
    if (num_envs < 1) throw Error("num_envs must be at least 1, got " + std::to_string(num_envs));
    std::vector<std::unique_ptr<env::Env>> envs;
    for (int i = 0; i < num_envs; ++i) envs.push_back(env::make_env(config_));
    obs_dim_ = envs[0]->observation_space().size();
    act_dim_ = envs[0]->action_space().size();
    pool_ = std::make_unique<EnvPool>(std::move(envs), threads);
    autoreset_.assign(pool_->size(), false);
    action_buffers_.resize(pool_->size());
  }

  env::Env& first() { return pool_->at(0); }
  size_t num_envs() const { return pool_->size(); }
  int threads() const { return pool_->threads(); }

  py::array_t<double> reset(const std::vector<std::optional<uint64_t>>& seeds) {
    if (seeds.size() != num_envs())
      throw Error("reset: " + std::to_string(seeds.size()) + " seeds for " + std::to_string(num_envs()) + " envs");
    py::array_t<double> obs({static_cast<ssize_t>(num_envs()), static_cast<ssize_t>(obs_dim_)});
    double* out = obs.mutable_data();
    {
      py::gil_scoped_release release;
      pool_->run([&](size_t i) {
        const auto& o = pool_->at(i).reset(seeds[i]);
        std::memcpy(out + i * obs_dim_, o.data(), obs_dim_ * sizeof(double));
      });
    }
    autoreset_.assign(num_envs(), false);
    return obs;
  }

  py::tuple step(const F64Array& actions) {
    const size_t n = num_envs();
    if (actions.ndim() != 2 || static_cast<size_t>(actions.shape(0)) != n || static_cast<size_t>(actions.shape(1)) != act_dim_)
      throw Error("step(actions): expected an array of shape (" + std::to_string(n) + ", " + std::to_string(act_dim_) +
                  "), got " + std::to_string(actions.size()) + " numbers in " + std::to_string(actions.ndim()) + " dims");
    const auto N = static_cast<ssize_t>(n);
    py::array_t<double> obs({N, static_cast<ssize_t>(obs_dim_)}), rewards(N);
    py::array_t<bool> terminated(N), truncated(N), success(N), mask(N);
    std::vector<py::array_t<double>> fields;
    for (size_t f = 0; f < kNumInfoFields; ++f) fields.emplace_back(N);
    double* o = obs.mutable_data();
    double* r = rewards.mutable_data();
    bool *term = terminated.mutable_data(), *trunc = truncated.mutable_data();
    bool *succ = success.mutable_data(), *valid = mask.mutable_data();
    std::vector<double*> field_data;
    for (auto& a : fields) field_data.push_back(a.mutable_data());
    const double* in = actions.data();
    {
      py::gil_scoped_release release;
      pool_->run([&](size_t i) {
        env::Env& e = pool_->at(i);
        const std::vector<double>* observation;
        if (autoreset_[i]) {
          observation = &e.reset();
          r[i] = 0, term[i] = trunc[i] = succ[i] = valid[i] = false;
          for (size_t f = 0; f < kNumInfoFields; ++f) field_data[f][i] = 0;
          autoreset_[i] = false;
        } else {
          std::vector<double>& a = action_buffers_[i];
          a.assign(in + i * act_dim_, in + (i + 1) * act_dim_);
          const env::StepResult& s = e.step(a);
          observation = &s.observation;
          r[i] = s.reward, term[i] = s.terminated, trunc[i] = s.truncated;
          succ[i] = s.info.success, valid[i] = true;
          for (size_t f = 0; f < kNumInfoFields; ++f) field_data[f][i] = s.info.*kInfoFields[f].member;
          autoreset_[i] = s.terminated || s.truncated;
        }
        std::memcpy(o + i * obs_dim_, observation->data(), obs_dim_ * sizeof(double));
      });
    }
    py::dict info;
    info["success"] = success;
    info["_success"] = mask;
    for (size_t f = 0; f < kNumInfoFields; ++f) {
      info[kInfoFields[f].name] = fields[f];
      info[(std::string("_") + kInfoFields[f].name).c_str()] = mask;
    }
    return py::make_tuple(obs, rewards, terminated, truncated, info);
  }

  // Every env's current frame, uint8 [N, H, W, 3], rendered on the calling thread: the
  // renderer's one EGL context stays current on the thread that last rendered, so another
  // thread cannot take it (EGL_BAD_ACCESS), and renders are serialised anyway.
  py::array_t<uint8_t> render() {
    const auto size = static_cast<ssize_t>(config_.get_int("image_size"));
    py::array_t<uint8_t> frames({static_cast<ssize_t>(num_envs()), size, size, ssize_t{3}});
    uint8_t* out = frames.mutable_data();
    const size_t bytes = static_cast<size_t>(size * size * 3);
    {
      py::gil_scoped_release release;
      for (size_t i = 0; i < num_envs(); ++i) {
        Image frame = pool_->at(i).render();
        if (frame.pixels.size() != bytes) throw Error("render: a frame of unexpected size");
        std::memcpy(out + i * bytes, frame.pixels.data(), bytes);
      }
    }
    return frames;
  }

  py::array_t<double> expert_actions(const F64Array& observations) {
    const size_t n = num_envs();
    if (observations.ndim() != 2 || static_cast<size_t>(observations.shape(0)) != n ||
        static_cast<size_t>(observations.shape(1)) != obs_dim_)
      throw Error("expert_actions(observations): expected an array of shape (" + std::to_string(n) + ", " +
                  std::to_string(obs_dim_) + ")");
    py::array_t<double> out({static_cast<ssize_t>(n), static_cast<ssize_t>(act_dim_)});
    for (size_t i = 0; i < n; ++i) {
      std::vector<double> obs(observations.data() + i * obs_dim_, observations.data() + (i + 1) * obs_dim_);
      auto a = pool_->at(i).expert_action(obs);
      std::memcpy(out.mutable_data() + i * act_dim_, a.data(), act_dim_ * sizeof(double));
    }
    return out;
  }

 private:
  Config config_;
  std::unique_ptr<EnvPool> pool_;
  size_t obs_dim_ = 0, act_dim_ = 0;
  std::vector<char> autoreset_;  // char, not bool: written from several threads
  std::vector<std::vector<double>> action_buffers_;  // one per env: no allocation per step
};

}  // namespace

void bind_env(py::module_& m) {
  m.def("task_names", &env::task_names);
  m.def("canonical_task_name", &env::canonical_task_name);

  py::class_<PyEnv>(m, "Env")
      .def(py::init<const std::vector<std::string>&>(), py::arg("overrides"))
      .def_property_readonly("task", [](PyEnv& e) { return e.env().task(); })
      .def_property_readonly("observation_bounds", [](PyEnv& e) { return space_arrays(e.env().observation_space()); })
      .def_property_readonly("action_bounds", [](PyEnv& e) { return space_arrays(e.env().action_space()); })
      .def_property_readonly("max_episode_steps", [](PyEnv& e) { return e.env().max_episode_steps(); })
      .def_property_readonly("elapsed_steps", [](PyEnv& e) { return e.env().elapsed_steps(); })
      .def_property_readonly("image_size", &PyEnv::image_size)
      .def("reset", &PyEnv::reset, py::arg("seed") = py::none())
      .def("step", &PyEnv::step, py::arg("action"))
      .def("render", &PyEnv::render)
      .def("state", [](PyEnv& e) { return vector_array(e.env().state()); })
      .def("set_state", &PyEnv::set_state, py::arg("state"))
      .def("expert_action", &PyEnv::expert_action, py::arg("observation"));

  py::class_<PyVecEnv>(m, "VecEnv")
      .def(py::init<const std::vector<std::string>&, int, int>(), py::arg("overrides"), py::arg("num_envs"),
           py::arg("threads") = 0)
      .def_property_readonly("num_envs", &PyVecEnv::num_envs)
      .def_property_readonly("threads", &PyVecEnv::threads)
      .def_property_readonly("observation_bounds", [](PyVecEnv& e) { return space_arrays(e.first().observation_space()); })
      .def_property_readonly("action_bounds", [](PyVecEnv& e) { return space_arrays(e.first().action_space()); })
      .def_property_readonly("max_episode_steps", [](PyVecEnv& e) { return e.first().max_episode_steps(); })
      .def("reset", &PyVecEnv::reset, py::arg("seeds"))
      .def("step", &PyVecEnv::step, py::arg("actions"))
      .def("render", &PyVecEnv::render)
      .def("expert_actions", &PyVecEnv::expert_actions, py::arg("observations"));
}

}  // namespace erlvlm::python
