// The extension erlvlm._erlvlm: exceptions, the shared conversions, and each module's bindings.
// The Python package (python/erlvlm) builds the public API (Gymnasium classes) on top of it.
#include <cstring>

#include "common.h"
#include "erlvlm/core/error.h"

namespace erlvlm::python {

Config config_from(const ConfigSchema& schema, const std::vector<std::string>& overrides) {
  return Config::resolve(schema, {}, overrides);
}

py::array_t<uint8_t> image_array(const Image& image) {
  py::array_t<uint8_t> out({static_cast<ssize_t>(image.height), static_cast<ssize_t>(image.width), ssize_t{3}});
  std::memcpy(out.mutable_data(), image.pixels.data(), image.pixels.size());
  return out;
}

void check_image_array(const U8Array& images, const std::string& what) {
  if (images.ndim() < 4 || images.shape(images.ndim() - 1) != 3)
    throw Error(what + ": expected uint8 images [N, ..., H, W, 3], got an array of shape " +
                std::string(py::str(py::tuple(py::cast(std::vector<ssize_t>(images.shape(), images.shape() + images.ndim()))))));
  const ssize_t h = images.shape(images.ndim() - 3), w = images.shape(images.ndim() - 2);
  if (h < 1 || w < 1) throw Error(what + ": images of " + std::to_string(h) + "x" + std::to_string(w) + " pixels");
}

std::vector<Image> images_of(const U8Array& images, const std::string& what, std::vector<ssize_t>* leading) {
  check_image_array(images, what);
  const ssize_t h = images.shape(images.ndim() - 3), w = images.shape(images.ndim() - 2);
  ssize_t count = 1;
  if (leading) leading->clear();
  for (ssize_t d = 0; d + 3 < images.ndim(); ++d) {
    count *= images.shape(d);
    if (leading) leading->push_back(images.shape(d));
  }
  std::vector<Image> out(static_cast<size_t>(count), Image(static_cast<int>(w), static_cast<int>(h)));
  const size_t bytes = static_cast<size_t>(h * w * 3);
  for (ssize_t i = 0; i < count; ++i) std::memcpy(out[i].pixels.data(), images.data() + i * bytes, bytes);
  return out;
}

SignalPoll::~SignalPoll() {
  if (!raised()) return;
  py::gil_scoped_acquire gil;
  Py_XDECREF(type_);
  Py_XDECREF(value_);
  Py_XDECREF(traceback_);
}

bool SignalPoll::poll() {
  if (raised()) return true;
  py::gil_scoped_acquire gil;
  if (PyErr_CheckSignals() == 0) return false;
  PyErr_Fetch(&type_, &value_, &traceback_);
  return true;
}

void SignalPoll::rethrow() {
  if (!raised()) return;
  PyErr_Restore(type_, value_, traceback_);
  type_ = value_ = traceback_ = nullptr;
  throw py::error_already_set();
}

}  // namespace erlvlm::python

PYBIND11_MODULE(_erlvlm, m) {
  namespace py = pybind11;
  m.doc() = "erlvlm's C++ core; use the erlvlm package, not this module";
  // erlvlm::Error is a one-line message about the user's input (a config key, a file, an
  // argument): Python code expects ValueError there. Everything else stays RuntimeError.
  py::register_exception<erlvlm::Error>(m, "Error", PyExc_ValueError);
  erlvlm::python::bind_env(m);
  erlvlm::python::bind_reward(m);
  erlvlm::python::bind_teacher(m);
  erlvlm::python::bind_train(m);
}
