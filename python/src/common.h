#pragma once
// What the binding files share: their registration functions and the numpy <-> C++ conversions.
// No libtorch here: only reward_binding.cc includes its headers.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/core/image.h"

namespace erlvlm::python {
namespace py = pybind11;

// uint8 arrays that numpy converts to C order on the way in (a view, when already so).
using U8Array = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>;
using F64Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

void bind_env(py::module_& m);
void bind_reward(py::module_& m);
void bind_teacher(py::module_& m);
void bind_train(py::module_& m);

// `schema`'s defaults, then `key=value` overrides (the Python side formats each value as the
// command line would write it).
Config config_from(const ConfigSchema& schema, const std::vector<std::string>& overrides);

// An image as a new uint8 [H, W, 3] array owned by Python.
py::array_t<uint8_t> image_array(const Image& image);

// Throws Error naming `what` unless `images` is [N, ..., H, W, 3] with H, W >= 1.
void check_image_array(const U8Array& images, const std::string& what);

// The images of a uint8 [N, ..., H, W, 3] array, in order (N times the middle dims), and the
// shape of its leading dims (N, ...). `what` names the argument in errors.
std::vector<Image> images_of(const U8Array& images, const std::string& what, std::vector<ssize_t>* leading);

// Lets long C++ work that runs without the GIL notice Ctrl-C: poll() takes the GIL and runs
// Python's signal handlers; once one raised (KeyboardInterrupt), poll() returns true and the
// exception is kept until rethrow(), which raises it (call with the GIL held).
class SignalPoll {
 public:
  SignalPoll() = default;
  SignalPoll(const SignalPoll&) = delete;
  SignalPoll& operator=(const SignalPoll&) = delete;
  ~SignalPoll();
  bool poll();
  bool raised() const { return type_ != nullptr; }
  void rethrow();

 private:
  PyObject *type_ = nullptr, *value_ = nullptr, *traceback_ = nullptr;
};

// Thrown through C++ code to abandon work once a SignalPoll raised.
struct Interrupted {};

}  // namespace erlvlm::python
