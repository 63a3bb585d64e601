#pragma once
// Demonstration datasets on disk in robomimic's HDF5 layout, the format most robot-learning data
// comes in:
//
//   data/                      attrs: total (steps in all demos), env_args (a JSON string)
//     demo_0/                  attrs: num_samples (T), plus the demo's own attributes
//       actions    T x A float   rewards  T float   dones  T uint8
//       states     T x S float64 (optional: the simulator state, so a frame can be re-rendered)
//       obs/<key>  T x H x W x 3 uint8 (an image key) or T x D float (a state key)
//       <name>     T float (optional per-step arrays: progress, success, rewards_learned, ...)
//
// Row t of every array belongs to step t: the observation before action t, the reward and done
// after it. Reading checks the layout and names the file and the path inside it in every error.
//
// Reading also takes what robomimic and h5py write: float64 or float32 arrays, integer or float
// dones, state keys of shape T (read as T x 1), `next_obs`, `action_dict` and other groups inside a
// demo (ignored), a top-level `mask` group (ignored), and demo_N groups in any order (returned in
// numeric order: demo_10 after demo_9). `rewards` and `dones` may be missing (zeros; done at the
// last step); `num_samples` may be missing, but must match the arrays when present.
//
// Attributes (Dataset::attributes, Demo::attributes) are JSON values, stored as HDF5 attributes
// the way h5py stores the Python value: integers as int64 (uint64 above its range), other numbers as
// float64, strings as UTF-8 strings, booleans as h5py's bool enum; an object or array is stored as a
// string holding its JSON (as robomimic stores env_args), and a string attribute whose text is a
// JSON object or array is parsed back. null is refused. Numeric arrays h5py wrote come back as
// JSON arrays; attributes of other types are skipped.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace erlvlm::data {

// T rows of `dim` numbers, row-major (rows() * dim values).
template <class T>
struct Rows {
  int64_t dim = 1;
  std::vector<T> values;
  int64_t rows() const { return dim > 0 ? static_cast<int64_t>(values.size()) / dim : 0; }
  bool operator==(const Rows& other) const { return dim == other.dim && values == other.values; }
};
// A state key, or a per-step array with dim 1.
using FloatArray = Rows<float>;
// The simulator state: double, because set_state + render must reproduce the recorded frame
// exactly, and a state rounded to float does not.
using DoubleArray = Rows<double>;

// T RGB frames, top row first.
struct ImageArray {
  int height = 0, width = 0;
  std::vector<uint8_t> pixels;  // T x height x width x 3
  int64_t rows() const { return height * width > 0 ? static_cast<int64_t>(pixels.size()) / (height * width * 3) : 0; }
  bool operator==(const ImageArray& other) const {
    return height == other.height && width == other.width && pixels == other.pixels;
  }
};

// Default names: the observation keys and per-step arrays `erlvlm env collect` writes.
inline constexpr const char* kImageKey = "image";        // obs/image: the task camera's frames
inline constexpr const char* kStateKey = "state";        // obs/state: the env's observation vector
inline constexpr const char* kProgressKey = "progress";  // per_step: ground-truth progress after the step
inline constexpr const char* kSuccessKey = "success";    // per_step: 1 when the task succeeded at the step

// "demo_<index>", the name robomimic gives demo number `index`.
std::string demo_name(int64_t index);

// The most bytes one array of a file may declare: a small hostile (or corrupt) file can declare
// terabytes of unwritten chunks, which the reader refuses before allocating anything.
constexpr int64_t kMaxArrayBytes = int64_t{8} << 30;

struct Demo {
  std::string name;  // "demo_0": written in numeric order of its suffix
  int64_t action_dim = 0;
  std::vector<float> actions;  // steps() x action_dim
  std::vector<float> rewards;  // steps()
  std::vector<uint8_t> dones;  // steps(): 1 at the step that ended the episode
  DoubleArray sim_states;      // `states`; empty when the dataset has none (stored as float64)
  std::map<std::string, FloatArray> state_obs;  // obs/<key>, float
  std::map<std::string, ImageArray> image_obs;  // obs/<key>, uint8 images
  std::map<std::string, FloatArray> per_step;   // other T-long float arrays at the demo's top level
  nlohmann::json attributes = nlohmann::json::object();  // besides num_samples
  int64_t steps() const { return static_cast<int64_t>(rewards.size()); }
};

struct Dataset {
  nlohmann::json env_args = nlohmann::json::object();    // robomimic: env_name, type, env_kwargs
  nlohmann::json attributes = nlohmann::json::object();  // data/ attributes besides total, env_args
  std::vector<Demo> demos;
  int64_t total_steps() const;
};

// What to load: all keys by default; a reader that needs one image key skips the others.
struct ReadOptions {
  std::vector<std::string> obs_keys;  // empty: every obs/<key>
  bool sim_states = true;
  bool per_step = true;
};

// Throws Error "<path>: <group or dataset>: <what is wrong>" for a missing or malformed group, an
// obs key of the wrong shape or type, a demo without actions or of length 0, arrays of different
// lengths, and NaN or infinite actions or states.
Dataset read_hdf5(const std::string& path, const ReadOptions& options = {});

struct WriteOptions {
  // Image keys are chunked one frame a chunk (a reader loads single frames) and deflated at this
  // level: 0 stores them raw. 1 is the default: see docs/OFFLINE.md for the sizes and speeds.
  int image_gzip_level = 1;
};

// Checks the dataset as read_hdf5 would, then writes it to a temporary name beside `path`
// (path + ".tmp-XXXXXX") and renames it, so a failed or killed write leaves no half-written file
// (and an existing file untouched until the new one is complete). The folder must exist.
void write_hdf5(const Dataset& dataset, const std::string& path, const WriteOptions& options = {});

// The same checks read_hdf5 makes, on a dataset in memory; `origin` starts each message.
void validate(const Dataset& dataset, const std::string& origin);

}  // namespace erlvlm::data
