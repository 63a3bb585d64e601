#include "erlvlm/reward/model_dir.h"

#include <unistd.h>

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::reward {
namespace fs = std::filesystem;

namespace {

// A scratch folder beside `out` that did not exist before (so removing it removes nothing of
// the user's).
fs::path new_scratch_dir(const fs::path& out) {
  for (int i = 0;; ++i) {
    fs::path scratch = out;
    scratch += ".partial-" + std::to_string(::getpid()) + (i ? "-" + std::to_string(i) : std::string());
    std::error_code ec;
    if (fs::create_directory(scratch, ec)) return scratch;
    if (ec) throw Error("cannot create " + scratch.string() + ": " + ec.message());
  }
}

}  // namespace

fs::path check_model_dir(const std::string& dir, bool replace, const std::string& name, const std::string& replace_hint,
                         const std::string& data_dir) {
  fs::path out = fs::absolute(dir).lexically_normal();
  if (out.filename().empty()) out = out.parent_path();  // no trailing separator: the scratch lies beside it
  if (out == out.root_path()) throw Error(name + ": a model needs a folder of its own");
  if (!data_dir.empty()) {
    std::error_code ec;
    const fs::path data_real = fs::weakly_canonical(fs::absolute(data_dir), ec);
    const fs::path out_real = fs::weakly_canonical(out, ec);
    const auto [end, _] = std::mismatch(out_real.begin(), out_real.end(), data_real.begin(), data_real.end());
    if (end == out_real.end()) throw Error(name + " holds the dataset " + data_dir + ": choose another folder");
  }
  if (!fs::exists(out)) return out;
  if (!fs::is_directory(out)) throw Error(name + " exists and is not a folder");
  if (fs::exists(out / "model.yaml")) {
    if (!replace) throw Error(name + " already holds a model; " + replace_hint);
    return out;
  }
  if (!fs::is_empty(out))
    throw Error(name + " is not empty and holds no model: choose a new or empty folder (nothing in it was changed)");
  return out;
}

// An empty folder at `out` is replaced by the rename itself.
void write_model_dir(const fs::path& out, const std::function<void(const fs::path&)>& write) {
  const fs::path scratch = new_scratch_dir(out);
  std::error_code ec;
  try {
    write(scratch);
  } catch (...) {
    fs::remove_all(scratch, ec);
    throw;
  }
  fs::path old;
  if (fs::exists(out / "model.yaml")) {
    old = new_scratch_dir(out.string() + ".old");
    fs::remove(old);
    fs::rename(out, old, ec);
    if (ec) {
      fs::remove_all(scratch, ec);
      throw Error("cannot move the old model " + out.string() + " aside: " + ec.message());
    }
  }
  fs::rename(scratch, out, ec);
  if (ec) {
    const std::string why = ec.message();
    if (!old.empty()) fs::rename(old, out, ec);
    fs::remove_all(scratch, ec);
    throw Error("cannot move the model into " + out.string() + ": " + why);
  }
  if (!old.empty()) fs::remove_all(old, ec);
}

}  // namespace erlvlm::reward
