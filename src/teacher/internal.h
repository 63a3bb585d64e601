#pragma once
// Constructors behind make_teacher, and small helpers shared by the teacher's files (internal).
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher {

std::unique_ptr<Teacher> make_synthetic_teacher(const Config& config);
std::unique_ptr<Teacher> make_vlm_teacher(const Config& config);  // gemini, openai

// "0.5", "120": a setting's value as the user wrote it, for error texts.
inline std::string format_number(double v) { return nlohmann::json(v).dump(); }

}  // namespace erlvlm::teacher
