#include "erlvlm/train/checkpoint_state.h"

#include <cmath>
#include <sstream>

#include "erlvlm/core/error.h"

namespace erlvlm::train {
using json = nlohmann::json;

StateField maybe_nan_field(const char* key, double& value) {
  return {key, [&value] { return std::isnan(value) ? json(nullptr) : json(value); },
          [&value](const json& j) { value = j.is_null() ? NAN : j.get<double>(); }};
}

StateField rng_field(const char* key, std::mt19937_64& rng) {
  return {key,
          [&rng] {
            std::ostringstream s;
            s << rng;
            return json(s.str());
          },
          [&rng](const json& j) {
            std::istringstream s(j.get<std::string>());
            s >> rng;
            if (!s) throw Error("checkpoint: unreadable RNG state");
          }};
}

json save_state(const std::vector<StateField>& fields) {
  json j = json::object();
  for (const auto& field : fields) j[field.key] = field.save();
  return j;
}

void load_state(const std::vector<StateField>& fields, const json& state, const std::string& file) {
  for (const auto& field : fields) {
    const std::string where = file + ": \"" + field.key + "\"";
    if (!state.contains(field.key)) {
      if (field.required) throw Error(where + " is missing (not a checkpoint of erlvlm?)");
      continue;
    }
    try {
      field.load(state[field.key]);
    } catch (const json::exception& e) {
      throw Error(where + " has the wrong type (" + e.what() + ")");
    }
  }
}

}  // namespace erlvlm::train
