#include "erlvlm/similarity/model_info.h"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>

#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"

namespace erlvlm::similarity {
namespace fs = std::filesystem;

namespace {

// model.yaml's values, each refused in one line naming the file and the key.
class Reader {
 public:
  Reader(const YAML::Node& root, std::string file) : root_(root), file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& why) const {
    throw Error(file_ + ": " + key + ": " + why);
  }
  YAML::Node need(const std::string& key, const std::string& what) const {
    const YAML::Node n = root_[key];
    if (!n) fail(key, "missing (" + what + ")");
    return n;
  }
  std::string text(const std::string& key, const std::string& what, bool required) const {
    if (!required && !root_[key]) return "";
    const YAML::Node n = need(key, what);
    if (!n.IsScalar()) fail(key, "must be text (" + what + ")");
    return n.Scalar();
  }
  int64_t positive_int(const std::string& key, const std::string& what) const {
    const YAML::Node n = need(key, what);
    int64_t v = 0;
    if (!n.IsScalar() || !YAML::convert<int64_t>::decode(n, v) || v < 1)
      fail(key, "must be a positive integer (" + what + "), got " + (n.IsScalar() ? n.Scalar() : "a list or map"));
    return v;
  }
  std::array<float, 3> three_floats(const std::string& key, const std::string& what, bool positive) const {
    const YAML::Node n = need(key, what);
    if (!n.IsSequence() || n.size() != 3) fail(key, "must be a list of 3 numbers (" + what + ")");
    std::array<float, 3> out{};
    for (size_t i = 0; i < 3; ++i) {
      double v = 0;
      if (!n[i].IsScalar() || !YAML::convert<double>::decode(n[i], v) || !std::isfinite(v) || (positive && v <= 0))
        fail(key, std::string("must be a list of 3 ") + (positive ? "positive " : "") + "numbers (" + what + ")");
      out[i] = static_cast<float>(v);
    }
    return out;
  }
  bool has(const std::string& key) const { return static_cast<bool>(root_[key]); }

 private:
  const YAML::Node& root_;
  std::string file_;
};

}  // namespace

ModelInfo read_model_info(const std::string& dir, ModelKind kind) {
  const std::string file = (fs::path(dir) / "model.yaml").string();
  const char* exporter = kind == ModelKind::Image ? "scripts/export_clip.py" : "scripts/export_roboclip.py";
  if (!fs::is_directory(dir)) throw Error(dir + ": no such folder (write one with " + exporter + ")");
  if (!fs::exists(file)) throw Error(file + ": no such file (write the folder with " + exporter + ")");
  const YAML::Node root = load_yaml_file(file, "model.yaml");
  if (!root.IsMap()) throw Error(file + ": not a map of keys (name, input_size, mean, std, embed_dim)");
  const Reader r(root, file);
  ModelInfo info;
  info.name = r.text("name", "the model's name", true);
  info.input_size = r.positive_int("input_size", "the encoder's frame size S");
  info.mean = r.three_floats("mean", "per-channel normalisation mean", false);
  info.std = r.three_floats("std", "per-channel normalisation std", true);
  info.embed_dim = r.positive_int("embed_dim", "the embedding's size");
  info.text = r.text("text", "the description embedded", false);
  if (kind == ModelKind::Video) {
    info.clip_frames = r.positive_int("clip_frames", "the video encoder's frames per clip; is this an image model's folder?");
  } else if (r.has("clip_frames")) {
    r.fail("clip_frames", "this is a video model's folder (roboclip.model_dir), not an image model's (clip.model_dir)");
  }
  return info;
}

}  // namespace erlvlm::similarity
