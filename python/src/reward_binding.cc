// erlvlm::reward as _erlvlm.RewardModel: fit a rating ensemble to numpy arrays, predict, and
// the model directory of `erlvlm reward fit` (model.yaml + member_<i>.pt, config.yaml,
// fit_summary.json). The one file of the extension that includes libtorch's headers.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>

#include "common.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/config.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/reward/model_dir.h"
#include "erlvlm/reward/trainer.h"

namespace erlvlm::python {
namespace {
namespace fs = std::filesystem;
using namespace erlvlm::reward;

// uint8 images [N, ..., H, W, 3] as the CNN's input, uint8 [N, ..., 3, S, S], each frame
// resized to S x S as `erlvlm reward fit` resizes a dataset's frames.
torch::Tensor image_tensor(const U8Array& images, int64_t size, const std::string& what) {
  check_image_array(images, what);
  const ssize_t h = images.shape(images.ndim() - 3), w = images.shape(images.ndim() - 2);
  const bool resize = h != size || w != size;
  std::vector<ssize_t> leading(images.shape(), images.shape() + images.ndim() - 3);
  std::vector<Image> frames;
  if (resize) frames = images_of(images, what, nullptr);
  std::vector<int64_t> shape(leading.begin(), leading.end());
  shape.insert(shape.end(), {3, size, size});
  auto out = torch::empty(shape, torch::kUInt8);
  const int64_t count = out.numel() / (3 * size * size), plane = size * size;
  uint8_t* dst = out.data_ptr<uint8_t>();
  const uint8_t* src = images.data();
  py::gil_scoped_release release;
  at::parallel_for(0, count, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) {
      Image resized;
      const uint8_t* p = src + i * plane * 3;
      if (resize) {
        resized = resize_image(frames[i], static_cast<int>(size), static_cast<int>(size));
        p = resized.pixels.data();
      }
      uint8_t* d = dst + i * plane * 3;
      for (int64_t k = 0; k < plane; ++k)
        for (int c = 0; c < 3; ++c) d[c * plane + k] = p[k * 3 + c];
    }
  });
  return out;
}

// State-action inputs float [N, D] or [N, T, D] as the MLP's, float [N, T, D].
torch::Tensor input_tensor(const py::array_t<float, py::array::c_style | py::array::forcecast>& inputs,
                           const std::string& what) {
  if (inputs.ndim() != 2 && inputs.ndim() != 3)
    throw Error(what + ": the MLP reward net takes float inputs [N, D] or [N, T, D], got " +
                std::to_string(inputs.ndim()) + " dims");
  const int64_t n = inputs.shape(0), t = inputs.ndim() == 3 ? inputs.shape(1) : 1, d = inputs.shape(inputs.ndim() - 1);
  auto out = torch::empty({n, t, d}, torch::kFloat32);
  std::memcpy(out.data_ptr<float>(), inputs.data(), static_cast<size_t>(n * t * d) * sizeof(float));
  return out;
}

py::array_t<float> float_array(const torch::Tensor& t) {
  auto c = t.contiguous().to(torch::kFloat32);
  std::vector<ssize_t> shape(c.sizes().begin(), c.sizes().end());
  py::array_t<float> out(shape);
  std::memcpy(out.mutable_data(), c.data_ptr<float>(), static_cast<size_t>(c.numel()) * sizeof(float));
  return out;
}

class PyRewardModel {
 public:
  PyRewardModel(RewardEnsemble ensemble, std::optional<Config> config, std::string summary)
      : ensemble_(std::move(ensemble)), config_(std::move(config)), summary_(std::move(summary)) {}

  static std::unique_ptr<PyRewardModel> fit(const py::array& frames, const std::vector<int64_t>& ratings,
                                            int64_t num_ratings, std::vector<std::string> labels,
                                            const std::vector<std::string>& overrides, bool progress) {
    Config config = config_from(reward_config_schema(), overrides);
    const FitSettings settings = fit_settings_from(config);
    NetSpec spec = net_spec_from(config);
    if (num_ratings < 2 || num_ratings > kMaxNumRatings)
      throw Error("num_ratings must be in 2.." + std::to_string(kMaxNumRatings) + ", got " + std::to_string(num_ratings));
    if (!labels.empty() && static_cast<int64_t>(labels.size()) != num_ratings)
      throw Error("rating_labels: " + std::to_string(labels.size()) + " labels for num_ratings=" + std::to_string(num_ratings));
    RatedSegments data;
    data.num_classes = num_ratings;
    data.labels = ratings;
    if (frames.ndim() < 1 || static_cast<size_t>(frames.shape(0)) != ratings.size())
      throw Error("fit: " + std::to_string(frames.ndim() ? frames.shape(0) : 0) + " segments but " +
                  std::to_string(ratings.size()) + " ratings");
    std::set<int64_t> classes;
    for (size_t i = 0; i < ratings.size(); ++i) {
      if (ratings[i] < 0 || ratings[i] >= num_ratings)
        throw Error("ratings[" + std::to_string(i) + "] = " + std::to_string(ratings[i]) + " is outside 0.." +
                    std::to_string(num_ratings - 1));
      classes.insert(ratings[i]);
    }
    if (classes.size() < 2) throw Error("fit: the ratings hold a single class; a rating model needs at least two");
    const int threads = compute_threads_from(config);
    compute::set_compute_threads(threads);
    if (spec.kind == NetKind::Cnn) {
      data.frames = image_tensor(frames.cast<U8Array>(), spec.image_size, "fit(images)");
      if (data.frames.dim() == 4) data.frames = data.frames.unsqueeze(1);  // one frame a segment
    } else {
      data.frames = input_tensor(frames.cast<py::array_t<float, py::array::c_style | py::array::forcecast>>(), "fit(inputs)");
      spec.input_dim = data.frames.size(2);
    }
    RewardEnsemble ensemble(spec, settings.seed);
    FitSummary summary;
    SignalPoll signals;
    try {
      py::gil_scoped_release release;
      RewardTrainer trainer(ensemble, settings);
      Progress bar("reward fit", settings.max_passes, progress);
      summary = trainer.fit(data, [&](int64_t pass, const PassStats& s) {
        char status[96];
        std::snprintf(status, sizeof status, "loss %.4f acc %.3f", s.loss, s.accuracy);
        bar.update(pass + 1, status);
        if (signals.poll()) throw Interrupted{};
      });
      bar.finish();
    } catch (const Interrupted&) {
      signals.rethrow();
    }
    // As a dataset.yaml without rating_labels reads.
    if (labels.empty())
      for (int64_t i = 0; i < num_ratings; ++i) labels.push_back(std::to_string(i));
    const auto& last = summary.last();
    std::vector<double> class_acc;
    for (double v : last.class_accuracy) class_acc.push_back(std::isnan(v) ? -1.0 : v);
    // fit_summary.json as `erlvlm reward fit` writes it; the data came from arrays, not a folder.
    nlohmann::json j{{"passes", summary.passes.size()}, {"stopped_early", summary.stopped_early},
                     {"loss", last.loss},          {"accuracy", last.accuracy},
                     {"class_counts", last.class_counts}, {"class_accuracy", class_acc},
                     {"dataset", "<numpy arrays>"}, {"num_ratings", num_ratings},
                     {"rating_labels", labels}};
    return std::make_unique<PyRewardModel>(std::move(ensemble), std::move(config), j.dump(2) + "\n");
  }

  static std::unique_ptr<PyRewardModel> load(const std::string& dir) {
    RewardEnsemble ensemble = RewardEnsemble::load(dir);
    std::optional<Config> config;
    if (fs::is_regular_file(fs::path(dir) / "config.yaml")) {
      config.emplace(reward_config_schema());
      config->apply_yaml_file((fs::path(dir) / "config.yaml").string());
    }
    std::string summary;
    if (fs::is_regular_file(fs::path(dir) / "fit_summary.json")) summary = read_file((fs::path(dir) / "fit_summary.json").string());
    return std::make_unique<PyRewardModel>(std::move(ensemble), std::move(config), summary);
  }

  // A new or empty folder, or (overwrite) one that holds a model: never a folder of the user's.
  // The model appears there whole or not at all.
  void save(const std::string& dir, bool overwrite) const {
    const fs::path out = check_model_dir(dir, overwrite, "save: " + dir, "pass overwrite=True to replace it");
    write_model_dir(out, [&](const fs::path& scratch) {
      if (config_) config_->save((scratch / "config.yaml").string());
      if (!summary_.empty()) write_file_atomic((scratch / "fit_summary.json").string(), summary_);
      ensemble_.save(scratch.string());
    });
  }

  py::array_t<float> predict(const py::array& frames, bool members, int64_t batch) {
    if (batch < 1) throw Error("predict: batch must be at least 1");
    torch::Tensor input;
    if (ensemble_.spec().kind == NetKind::Cnn) {
      input = image_tensor(frames.cast<U8Array>(), ensemble_.spec().image_size, "predict(images)");
      if (input.dim() != 4) throw Error("predict(images): expected uint8 images [N, H, W, 3]");
    } else {
      input = input_tensor(frames.cast<py::array_t<float, py::array::c_style | py::array::forcecast>>(), "predict(inputs)");
      if (input.size(2) != ensemble_.spec().input_dim)
        throw Error("predict(inputs): vectors of " + std::to_string(input.size(2)) + " numbers; the model takes " +
                    std::to_string(ensemble_.spec().input_dim));
      input = input.flatten(0, 1);
    }
    torch::Tensor rewards;
    {
      py::gil_scoped_release release;
      rewards = ensemble_.all_member_rewards(input, batch);
      if (!members) rewards = rewards.mean(0);
    }
    return float_array(rewards);
  }

  const NetSpec& spec() const { return ensemble_.spec(); }
  py::object summary() const {
    if (summary_.empty()) return py::none();
    return py::module_::import("json").attr("loads")(summary_);
  }
  py::object config_yaml() const { return config_ ? py::object(py::str(config_->to_yaml())) : py::object(py::none()); }

 private:
  RewardEnsemble ensemble_;
  std::optional<Config> config_;
  std::string summary_;
};

}  // namespace

void bind_reward(py::module_& m) {
  py::class_<PyRewardModel>(m, "RewardModel")
      .def_static("fit", &PyRewardModel::fit, py::arg("frames"), py::arg("ratings"), py::arg("num_ratings"),
                  py::arg("rating_labels"), py::arg("overrides"), py::arg("progress"))
      .def_static("load", &PyRewardModel::load, py::arg("dir"))
      .def("save", &PyRewardModel::save, py::arg("dir"), py::arg("overwrite") = false)
      .def("predict", &PyRewardModel::predict, py::arg("frames"), py::arg("members") = false, py::arg("batch") = 256)
      .def_property_readonly("net", [](const PyRewardModel& r) { return r.spec().kind == NetKind::Cnn ? "cnn" : "mlp"; })
      .def_property_readonly("image_size", [](const PyRewardModel& r) { return r.spec().image_size; })
      .def_property_readonly("input_dim", [](const PyRewardModel& r) { return r.spec().input_dim; })
      .def_property_readonly("ensemble_size", [](const PyRewardModel& r) { return r.spec().ensemble_size; })
      .def_property_readonly("summary", &PyRewardModel::summary)
      .def_property_readonly("config_yaml", &PyRewardModel::config_yaml);
}

}  // namespace erlvlm::python
