#pragma once
// A reward model's folder (model.yaml, member_<i>.pt, config.yaml, fit_summary.json) on disk:
// where a model may be written, and writing it so that it appears whole or not at all.
#include <filesystem>
#include <functional>
#include <string>

namespace erlvlm::reward {

// A folder a model may be written to: absent, empty, or (with `replace`) one that holds a model.
// Anything else is the user's and is refused, as is a folder that holds (or lies above)
// `data_dir`. `name` starts each message ("--out runs/m"); `replace_hint` says how to replace
// ("pass --force"). Returns the absolute path without a trailing separator.
std::filesystem::path check_model_dir(const std::string& dir, bool replace, const std::string& name,
                                      const std::string& replace_hint, const std::string& data_dir = "");

// Writes a model with `write(scratch)` into a new folder beside `out`, then moves it to `out`; an
// old model there is moved aside first and removed only once the new one is in place. When
// `write` throws, the scratch folder is removed and `out` is as it was.
void write_model_dir(const std::filesystem::path& out, const std::function<void(const std::filesystem::path&)>& write);

}  // namespace erlvlm::reward
