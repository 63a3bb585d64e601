// _fake_vlm: the teacher tests' local OpenAI-compatible server (tests/teacher/fake_vlm.h) for the
// Python tests. It answers the analysis stage (the request with the image) with `analysis` and
// the rating stage with `rating`, and counts requests.
#include <pybind11/pybind11.h>

#include <memory>
#include <string>

#include "../teacher/fake_vlm.h"

namespace py = pybind11;
using erlvlm::teacher::testing::FakeVlm;
using erlvlm::teacher::testing::openai_text;
using erlvlm::teacher::testing::Recorded;

PYBIND11_MODULE(_fake_vlm, m) {
  py::class_<FakeVlm>(m, "FakeVlm")
      .def(py::init([](const std::string& analysis, const std::string& rating) {
             return std::make_unique<FakeVlm>([analysis, rating](const Recorded& r, int) {
               return openai_text(r.has_image ? analysis : rating);
             });
           }),
           py::arg("analysis"), py::arg("rating"))
      .def_property_readonly("url", &FakeVlm::url)
      .def_property_readonly("count", &FakeVlm::count);
}
