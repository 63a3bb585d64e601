#pragma once
// Constructors behind make_teacher (internal).
#include <memory>

#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher {

std::unique_ptr<Teacher> make_synthetic_teacher(const Config& config);
std::unique_ptr<Teacher> make_vlm_teacher(const Config& config);  // gemini, openai

}  // namespace erlvlm::teacher
