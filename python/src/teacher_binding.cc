// erlvlm::teacher as _erlvlm.Teacher: make_teacher from settings, rate() of uint8 frames with
// the GIL released (a rating batch waits on the network). Answers are copied into Python dicts
// (rating, label, failure, error, analysis, cached, ok) so that the Python side does not depend
// on the C++ answer types' layout.
#include <memory>

#include "common.h"
#include "erlvlm/core/error.h"
#include "erlvlm/teacher/store.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::python {
namespace {

class PyTeacher {
 public:
  explicit PyTeacher(const std::vector<std::string>& overrides) {
    Config config = config_from(teacher::teacher_config_schema(), overrides);
    // As `erlvlm rate`: a VLM's answers go to the user's answer store unless a folder (or "",
    // none) is given.
    if (!config.is_set("teacher.cache_dir") && config.get_string("teacher.kind") != "synthetic")
      config.set("teacher.cache_dir", nlohmann::json(teacher::default_store_dir()).dump(), "default answer store");
    teacher_ = teacher::make_teacher(config);
  }

  // `images` uint8 [N, H, W, 3] (N one-frame segments) or [N, T, H, W, 3]; `progress` and
  // `success` ([N] or [N, T]) are the synthetic teacher's ground truth.
  py::list rate(const U8Array& images, const std::optional<F64Array>& progress,
                const std::optional<py::array_t<bool, py::array::c_style | py::array::forcecast>>& success) {
    std::vector<ssize_t> leading;
    std::vector<Image> frames = images_of(images, "rate(images)", &leading);
    if (leading.size() > 2) throw Error("rate(images): expected [N, H, W, 3] or [N, T, H, W, 3]");
    const size_t n = static_cast<size_t>(leading[0]);
    const size_t t = leading.size() == 2 ? static_cast<size_t>(leading[1]) : 1;
    if (progress && static_cast<size_t>(progress->size()) != n * t)
      throw Error("rate(progress): " + std::to_string(progress->size()) + " values for " + std::to_string(n * t) + " frames");
    if (success && static_cast<size_t>(success->size()) != n * t)
      throw Error("rate(success): " + std::to_string(success->size()) + " values for " + std::to_string(n * t) + " frames");
    std::vector<teacher::Segment> segments(n);
    for (size_t i = 0; i < n; ++i)
      for (size_t k = 0; k < t; ++k) {
        segments[i].frames.push_back(std::move(frames[i * t + k]));
        if (progress) segments[i].progress.push_back(progress->data()[i * t + k]);
        if (success) segments[i].success.push_back(success->data()[i * t + k]);
      }
    std::vector<teacher::RatingAnswer> answers;
    {
      py::gil_scoped_release release;
      answers = teacher_->rate(segments);
    }
    py::list out;
    for (const auto& a : answers) {
      py::dict d;
      d["rating"] = a.rating ? py::object(py::int_(*a.rating)) : py::object(py::none());
      d["label"] = a.rating && *a.rating >= 0 && *a.rating < teacher_->num_ratings()
                       ? py::object(py::str(teacher_->labels()[*a.rating]))
                       : py::object(py::none());
      d["failure"] = a.ok() ? py::object(py::none()) : py::object(py::str(teacher::failure_name(a.failure)));
      d["error"] = a.error;
      d["analysis"] = a.analysis();
      d["cached"] = a.cached;
      d["ok"] = a.ok();
      out.append(d);
    }
    return out;
  }

  teacher::Teacher& get() { return *teacher_; }

 private:
  std::unique_ptr<teacher::Teacher> teacher_;
};

}  // namespace

void bind_teacher(py::module_& m) {
  py::class_<PyTeacher>(m, "Teacher")
      .def(py::init<const std::vector<std::string>&>(), py::arg("overrides"))
      .def("rate", &PyTeacher::rate, py::arg("images"), py::arg("progress") = py::none(), py::arg("success") = py::none())
      .def_property_readonly("name", [](PyTeacher& t) { return t.get().name(); })
      .def_property_readonly("labels", [](PyTeacher& t) { return t.get().labels(); })
      .def_property_readonly("task_description", [](PyTeacher& t) { return t.get().task_description(); })
      .def_property_readonly("stats", [](PyTeacher& t) {
        const teacher::TeacherStats s = t.get().stats();
        py::dict d;
        d["queries"] = s.queries, d["cache_hits"] = s.cache_hits, d["requests"] = s.requests;
        d["retries"] = s.retries, d["budget_used"] = s.budget_used, d["failures"] = s.failures;
        return d;
      });
}

}  // namespace erlvlm::python
