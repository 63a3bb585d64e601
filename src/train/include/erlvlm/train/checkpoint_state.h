#pragma once
// A checkpoint's state.json: the loop's counters, running sums and random streams, each listed
// once as a StateField that both the save and the load walk.
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

namespace erlvlm::train {

struct StateField {
  const char* key;
  std::function<nlohmann::json()> save;
  std::function<void(const nlohmann::json&)> load;
  bool required = true;  // false: absent from older checkpoints, which keep the default
};
constexpr bool kOptionalField = false;

template <typename T>
StateField plain_field(const char* key, T& value, bool required = true) {
  return {key, [&value] { return nlohmann::json(value); }, [&value](const nlohmann::json& j) { value = j.get<T>(); },
          required};
}

// Several values as one JSON array, in order (older checkpoints wrote them so).
template <typename... T>
StateField array_field(const char* key, bool required, T&... values) {
  return {key, [&values...] { return nlohmann::json::array({nlohmann::json(values)...}); },
          [&values...](const nlohmann::json& j) {
            size_t i = 0;
            ((values = j.at(i++).template get<T>()), ...);
          },
          required};
}

// A double that may be NaN (JSON null).
StateField maybe_nan_field(const char* key, double& value);
StateField rng_field(const char* key, std::mt19937_64& rng);

nlohmann::json save_state(const std::vector<StateField>& fields);
// Throws Error naming `file` and the key for a missing required field or a wrong type.
void load_state(const std::vector<StateField>& fields, const nlohmann::json& state, const std::string& file);

}  // namespace erlvlm::train
