// robomimic-layout HDF5 (and Minari's layout, read only) through the HDF5 C API. Every call into
// the library runs under one mutex: Debian's serial HDF5 is not thread-safe.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <limits>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <unistd.h>

#include "erlvlm/core/error.h"
#include "erlvlm/data/demonstrations.h"

namespace erlvlm::data {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::mutex& hdf5_mutex() {
  static std::mutex m;
  return m;
}

// HDF5 prints its whole error stack to stderr by default; our one-line Error says it instead.
void silence_hdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// The innermost message on HDF5's error stack ("" when empty), then clears the stack.
std::string hdf5_reason() {
  std::string reason;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_DOWNWARD,
      [](unsigned, const H5E_error2_t* e, void* out) -> herr_t {
        if (e->desc && *e->desc) *static_cast<std::string*>(out) = e->desc;
        return 0;
      },
      &reason);
  H5Eclear2(H5E_DEFAULT);
  // A failed system call's message spans lines and lists buffers; its errno text is what matters.
  const std::string marker = "error message = '";
  const size_t at = reason.find(marker);
  if (at != std::string::npos) {
    const size_t start = at + marker.size();
    reason = reason.substr(start, reason.find('\'', start) - start);
  }
  std::replace(reason.begin(), reason.end(), '\n', ' ');
  return reason;
}

[[noreturn]] void fail(const std::string& file, const std::string& where, const std::string& what) {
  throw Error(file + ": " + where + ": " + what);
}

// Owns one HDF5 identifier and closes it with the matching H5?close.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      close_ = o.close_;
      o.id_ = -1;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  // Closes now and reports whether closing worked (closing a file flushes it).
  bool close() {
    if (id_ < 0) return true;
    const herr_t status = close_(id_);
    id_ = -1;
    return status >= 0;
  }

 private:
  void reset() {
    if (id_ >= 0) close_(id_);
    id_ = -1;
  }
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

// ---------------------------------------------------------------------------------------------
// Names

bool is_demo_name(const std::string& name, uint64_t* number = nullptr) {
  const std::string prefix = "demo_";
  if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0 || name.size() > prefix.size() + 18)
    return false;
  uint64_t n = 0;
  for (size_t i = prefix.size(); i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9') return false;
    n = n * 10 + static_cast<uint64_t>(name[i] - '0');
  }
  if (number) *number = n;
  return true;
}

// Why `name` cannot be an HDF5 link name in a group, or "".
std::string name_problem(const std::string& name) {
  if (name.empty()) return "an empty name";
  if (name == ".") return "the name '.'";
  if (name.find('/') != std::string::npos) return "a '/' in the name";
  if (name.find('\0') != std::string::npos) return "a NUL byte in the name";
  return "";
}

const std::set<std::string>& demo_reserved_names() {
  static const std::set<std::string> names = {"actions", "rewards", "dones", "states", "obs", "next_obs"};
  return names;
}

// ---------------------------------------------------------------------------------------------
// Validation (shared by validate() and read_hdf5)

template <class T>
void check_finite(const std::vector<T>& values, int64_t dim, const std::string& origin, const std::string& where) {
  for (size_t i = 0; i < values.size(); ++i)
    if (!std::isfinite(values[i]))
      fail(origin, where,
           std::string(std::isnan(values[i]) ? "NaN" : "infinite value") + " at row " + std::to_string(i / dim) +
               ", column " + std::to_string(i % dim));
}

template <class T>
void check_rows(const Rows<T>& a, int64_t steps, const std::string& origin, const std::string& where) {
  if (a.dim < 1) fail(origin, where, "dim must be at least 1, got " + std::to_string(a.dim));
  if (a.values.size() % static_cast<size_t>(a.dim) != 0)
    fail(origin, where, std::to_string(a.values.size()) + " values are not whole rows of " + std::to_string(a.dim));
  if (a.rows() != steps)
    fail(origin, where, std::to_string(a.rows()) + " rows, but actions has " + std::to_string(steps));
  check_finite(a.values, a.dim, origin, where);
}

void check_attributes(const json& attributes, const std::set<std::string>& reserved, const std::string& origin,
                      const std::string& where) {
  if (!attributes.is_object()) fail(origin, where, "attributes must be a JSON object");
  for (const auto& [key, value] : attributes.items()) {
    const std::string problem = name_problem(key);
    if (!problem.empty()) fail(origin, where, "attribute with " + problem);
    if (reserved.count(key)) fail(origin, where, "attribute '" + key + "' is set by the format itself");
    if (value.is_null()) fail(origin, where, "attribute '" + key + "' is null (HDF5 attributes hold values)");
  }
}

void validate_demo(const Demo& demo, const std::string& origin) {
  const std::string where = "/data/" + demo.name;
  if (demo.action_dim < 1) fail(origin, where + "/actions", "action_dim must be at least 1");
  if (demo.actions.size() % static_cast<size_t>(demo.action_dim) != 0)
    fail(origin, where + "/actions", "not whole rows of " + std::to_string(demo.action_dim));
  const int64_t steps = static_cast<int64_t>(demo.actions.size()) / demo.action_dim;
  if (steps == 0) fail(origin, where, "length 0 (no actions)");
  check_finite(demo.actions, demo.action_dim, origin, where + "/actions");
  auto check_length = [&](size_t n, const std::string& name) {
    if (static_cast<int64_t>(n) != steps)
      fail(origin, where + "/" + name, std::to_string(n) + " rows, but actions has " + std::to_string(steps));
  };
  check_length(demo.rewards.size(), "rewards");
  check_finite(demo.rewards, 1, origin, where + "/rewards");
  check_length(demo.dones.size(), "dones");
  if (!demo.sim_states.values.empty()) check_rows(demo.sim_states, steps, origin, where + "/states");
  for (const auto& [key, a] : demo.state_obs) {
    const std::string problem = name_problem(key);
    if (!problem.empty()) fail(origin, where + "/obs", "obs key with " + problem);
    if (demo.image_obs.count(key)) fail(origin, where + "/obs/" + key, "both a state key and an image key");
    check_rows(a, steps, origin, where + "/obs/" + key);
  }
  for (const auto& [key, image] : demo.image_obs) {
    const std::string at = where + "/obs/" + key;
    const std::string problem = name_problem(key);
    if (!problem.empty()) fail(origin, where + "/obs", "obs key with " + problem);
    if (image.height < 1 || image.width < 1)
      fail(origin, at, "image size " + std::to_string(image.width) + "x" + std::to_string(image.height));
    const size_t frame = static_cast<size_t>(image.height) * image.width * 3;
    if (image.pixels.size() % frame != 0) fail(origin, at, "pixels are not whole H x W x 3 frames");
    check_length(image.pixels.size() / frame, "obs/" + key);
  }
  for (const auto& [name, a] : demo.per_step) {
    const std::string problem = name_problem(name);
    if (!problem.empty()) fail(origin, where, "per-step array with " + problem);
    if (demo_reserved_names().count(name)) fail(origin, where + "/" + name, "a per-step array may not use this name");
    check_rows(a, steps, origin, where + "/" + name);
  }
  check_attributes(demo.attributes, {"num_samples"}, origin, where);
}

// ---------------------------------------------------------------------------------------------
// Reading

struct ArrayInfo {
  H5T_class_t type_class = H5T_NO_CLASS;
  size_t type_size = 0;
  bool is_signed = false;
  std::vector<hsize_t> dims;

  std::string describe() const {
    std::string shape;
    for (hsize_t d : dims) shape += (shape.empty() ? "" : " x ") + std::to_string(d);
    if (dims.empty()) shape = "a scalar";
    std::string type = "type " + std::to_string(type_class);
    if (type_class == H5T_FLOAT) type = "float" + std::to_string(8 * type_size);
    if (type_class == H5T_INTEGER) type = std::string(is_signed ? "int" : "uint") + std::to_string(8 * type_size);
    if (type_class == H5T_STRING) type = "string";
    if (type_class == H5T_COMPOUND) type = "compound";
    if (type_class == H5T_ENUM) type = "enum";
    return shape + " " + type;
  }
  bool numeric() const { return type_class == H5T_FLOAT || type_class == H5T_INTEGER; }
  // The number of values, saturating at INT64_MAX (dims a hostile file declares may overflow).
  int64_t count() const {
    int64_t n = 1;
    for (hsize_t d : dims) {
      if (d != 0 && static_cast<uint64_t>(n) > static_cast<uint64_t>(INT64_MAX) / d) return INT64_MAX;
      n *= static_cast<int64_t>(d);
    }
    return n;
  }
};

ArrayInfo type_info(hid_t type, hid_t space) {
  ArrayInfo info;
  info.type_class = H5Tget_class(type);
  info.type_size = H5Tget_size(type);
  info.is_signed = info.type_class == H5T_INTEGER && H5Tget_sign(type) == H5T_SGN_2;
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank > 0) {
    info.dims.resize(static_cast<size_t>(rank));
    H5Sget_simple_extent_dims(space, info.dims.data(), nullptr);
  }
  return info;
}

// One opened group of the file being read, and where it is (for messages).
struct Location {
  const std::string& file;
  hid_t id;
  std::string path;  // "/data/demo_0"
  std::string child(const std::string& name) const { return path + "/" + name; }
};

// The names of a group's links, in name order.
std::vector<std::string> link_names(const Location& at) {
  std::vector<std::string> names;
  hsize_t index = 0;
  const herr_t status = H5Literate(
      at.id, H5_INDEX_NAME, H5_ITER_INC, &index,
      [](hid_t, const char* name, const H5L_info_t*, void* out) -> herr_t {
        static_cast<std::vector<std::string>*>(out)->push_back(name);
        return 0;
      },
      &names);
  if (status < 0) fail(at.file, at.path, "cannot list the group: " + hdf5_reason());
  return names;
}

// Opens a child object; kind is H5I_GROUP or H5I_DATASET.
Handle open_child(const Location& at, const std::string& name, H5I_type_t kind) {
  const hid_t object = H5Oopen(at.id, name.c_str(), H5P_DEFAULT);
  if (object < 0) fail(at.file, at.child(name), "cannot open: " + hdf5_reason());
  const H5I_type_t type = H5Iget_type(object);
  if (type != kind) {
    H5Oclose(object);
    fail(at.file, at.child(name), kind == H5I_GROUP ? "not a group" : "not a dataset");
  }
  return Handle(object, kind == H5I_GROUP ? H5Gclose : H5Dclose);
}

H5I_type_t child_kind(const Location& at, const std::string& name) {
  const hid_t object = H5Oopen(at.id, name.c_str(), H5P_DEFAULT);
  if (object < 0) fail(at.file, at.child(name), "cannot open: " + hdf5_reason());
  const H5I_type_t type = H5Iget_type(object);
  H5Oclose(object);
  return type;
}

bool has_link(const Location& at, const std::string& name) { return H5Lexists(at.id, name.c_str(), H5P_DEFAULT) > 0; }

ArrayInfo dataset_info(hid_t dataset) {
  Handle type(H5Dget_type(dataset), H5Tclose);
  Handle space(H5Dget_space(dataset), H5Sclose);
  return type_info(type.get(), space.get());
}

template <class T>
std::vector<T> read_all(const Location& at, const std::string& name, hid_t dataset, hid_t memory_type,
                        int64_t count) {
  if (count > kMaxArrayBytes / static_cast<int64_t>(sizeof(T)))
    fail(at.file, at.child(name),
         "declares " + (count == INT64_MAX ? std::string("more than 2^63") : std::to_string(count)) +
             " values, more than erlvlm reads (" + std::to_string(kMaxArrayBytes >> 30) + " GiB an array)");
  std::vector<T> values(static_cast<size_t>(count));
  if (count > 0 && H5Dread(dataset, memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()) < 0)
    fail(at.file, at.child(name), "cannot read: " + hdf5_reason());
  return values;
}

// A numeric T or T x D array (read as T x 1 when of rank 1), converted to T by HDF5.
template <class T>
Rows<T> read_rows(const Location& at, const std::string& name, hid_t memory_type, const char* what) {
  Handle dataset = open_child(at, name, H5I_DATASET);
  const ArrayInfo info = dataset_info(dataset.get());
  if (!info.numeric() || info.dims.empty() || info.dims.size() > 2)
    fail(at.file, at.child(name), std::string(what) + " must be a T or T x D numeric array, got " + info.describe());
  Rows<T> rows;
  rows.dim = info.dims.size() == 2 ? static_cast<int64_t>(info.dims[1]) : 1;
  if (rows.dim < 1) fail(at.file, at.child(name), "rows of width 0");
  rows.values = read_all<T>(at, name, dataset.get(), memory_type, info.count());
  return rows;
}

// A T-long numeric array (T or T x 1) as floats.
std::vector<float> read_column(const Location& at, const std::string& name, const char* what) {
  FloatArray rows = read_rows<float>(at, name, H5T_NATIVE_FLOAT, what);
  if (rows.dim != 1)
    fail(at.file, at.child(name), std::string(what) + " must have one value per step, got rows of " + std::to_string(rows.dim));
  return std::move(rows.values);
}

ImageArray read_image(const Location& at, const std::string& name, hid_t dataset, const ArrayInfo& info) {
  ImageArray image;
  image.height = static_cast<int>(info.dims[1]);
  image.width = static_cast<int>(info.dims[2]);
  image.pixels = read_all<uint8_t>(at, name, dataset, H5T_NATIVE_UINT8, info.count());
  return image;
}

void read_obs(const Location& obs, const ReadOptions& options, Demo& demo) {
  const std::vector<std::string> names = link_names(obs);
  for (const std::string& wanted : options.obs_keys)
    if (std::find(names.begin(), names.end(), wanted) == names.end()) {
      std::string has;
      for (const std::string& n : names) has += (has.empty() ? "" : ", ") + n;
      fail(obs.file, obs.child(wanted), "no such obs key (the demo has: " + (has.empty() ? "none" : has) + ")");
    }
  for (const std::string& key : names) {
    if (!options.obs_keys.empty() &&
        std::find(options.obs_keys.begin(), options.obs_keys.end(), key) == options.obs_keys.end())
      continue;
    Handle dataset = open_child(obs, key, H5I_DATASET);
    const ArrayInfo info = dataset_info(dataset.get());
    const bool uint8 = info.type_class == H5T_INTEGER && info.type_size == 1 && !info.is_signed;
    if (info.dims.size() == 4 || uint8) {
      if (!uint8 || info.dims.size() != 4 || info.dims[3] != 3)
        fail(obs.file, obs.child(key), "an image key must be T x H x W x 3 uint8, got " + info.describe());
      demo.image_obs[key] = read_image(obs, key, dataset.get(), info);
    } else {
      if (!info.numeric() || info.dims.empty() || info.dims.size() > 2)
        fail(obs.file, obs.child(key),
             "an obs key must be T x H x W x 3 uint8 (image) or T / T x D float (state), got " + info.describe());
      dataset.close();
      demo.state_obs[key] = read_rows<float>(obs, key, H5T_NATIVE_FLOAT, "a state key");
    }
  }
}

// Attribute values as JSON; nullopt for a type this format does not use.
std::optional<json> read_attribute(const std::string& file, const std::string& where, hid_t location,
                                   const std::string& name) {
  const std::string at = where + ": attribute " + name;
  Handle attribute(H5Aopen(location, name.c_str(), H5P_DEFAULT), H5Aclose);
  if (!attribute.valid()) fail(file, at, "cannot open: " + hdf5_reason());
  Handle type(H5Aget_type(attribute.get()), H5Tclose);
  Handle space(H5Aget_space(attribute.get()), H5Sclose);
  const ArrayInfo info = type_info(type.get(), space.get());
  if (info.dims.size() > 1) return std::nullopt;
  const bool scalar = info.dims.empty();
  const size_t count = static_cast<size_t>(info.count());
  auto read = [&](hid_t memory_type, void* buffer) {
    if (H5Aread(attribute.get(), memory_type, buffer) < 0) fail(file, at, "cannot read: " + hdf5_reason());
  };
  auto to_json = [&](auto values) {
    json array = json::array();
    for (const auto& v : values) array.push_back(v);
    return scalar ? array[0] : array;
  };
  switch (info.type_class) {
    case H5T_INTEGER: {
      if (info.is_signed) {
        std::vector<int64_t> v(count);
        read(H5T_NATIVE_INT64, v.data());
        return to_json(v);
      }
      std::vector<uint64_t> v(count);
      read(H5T_NATIVE_UINT64, v.data());
      return to_json(v);
    }
    case H5T_FLOAT: {
      std::vector<double> v(count);
      read(H5T_NATIVE_DOUBLE, v.data());
      return to_json(v);
    }
    case H5T_ENUM: {  // h5py's bool: an int8 enum of FALSE and TRUE
      if (H5Tget_nmembers(type.get()) != 2) return std::nullopt;
      std::vector<unsigned char> raw(count * info.type_size);
      read(type.get(), raw.data());
      std::vector<bool> v;
      for (size_t i = 0; i < count; ++i) {
        char member[16] = {0};
        if (H5Tenum_nameof(type.get(), raw.data() + i * info.type_size, member, sizeof member) < 0) return std::nullopt;
        if (std::strcmp(member, "TRUE") != 0 && std::strcmp(member, "FALSE") != 0) return std::nullopt;
        v.push_back(std::strcmp(member, "TRUE") == 0);
      }
      return to_json(v);
    }
    case H5T_STRING: {
      std::vector<std::string> v;
      if (H5Tis_variable_str(type.get()) > 0) {
        Handle memory(H5Tcopy(H5T_C_S1), H5Tclose);
        H5Tset_size(memory.get(), H5T_VARIABLE);
        H5Tset_cset(memory.get(), H5Tget_cset(type.get()));
        std::vector<char*> pointers(count, nullptr);
        read(memory.get(), pointers.data());
        for (char* p : pointers) {
          v.emplace_back(p ? p : "");
          H5free_memory(p);
        }
      } else {
        std::vector<char> raw(count * info.type_size);
        read(type.get(), raw.data());
        for (size_t i = 0; i < count; ++i) {
          const char* p = raw.data() + i * info.type_size;
          v.emplace_back(p, strnlen(p, info.type_size));
        }
      }
      json out = to_json(v);
      // Objects and arrays were stored as their JSON text.
      if (out.is_string()) {
        const std::string& text = out.get_ref<const std::string&>();
        if (!text.empty() && (text.front() == '{' || text.front() == '[')) {
          json parsed = json::parse(text, nullptr, /*allow_exceptions=*/false);
          if (!parsed.is_discarded()) return parsed;
        }
      }
      return out;
    }
    default:
      return std::nullopt;
  }
}

json read_attributes(const std::string& file, const std::string& where, hid_t location,
                     const std::set<std::string>& skip) {
  std::vector<std::string> names;
  hsize_t index = 0;
  const herr_t status = H5Aiterate2(
      location, H5_INDEX_NAME, H5_ITER_INC, &index,
      [](hid_t, const char* name, const H5A_info_t*, void* out) -> herr_t {
        static_cast<std::vector<std::string>*>(out)->push_back(name);
        return 0;
      },
      &names);
  if (status < 0) fail(file, where, "cannot list the attributes: " + hdf5_reason());
  json attributes = json::object();
  for (const std::string& name : names) {
    if (skip.count(name)) continue;
    if (auto value = read_attribute(file, where, location, name)) attributes[name] = std::move(*value);
  }
  return attributes;
}

// The group's actions into `demo`; the number of steps (an Error for none).
int64_t read_actions(const Location& at, Demo& demo) {
  if (!has_link(at, "actions")) fail(at.file, at.path, "no actions dataset");
  FloatArray actions = read_rows<float>(at, "actions", H5T_NATIVE_FLOAT, "actions");
  demo.action_dim = actions.dim;
  demo.actions = std::move(actions.values);
  const int64_t steps = static_cast<int64_t>(demo.actions.size()) / demo.action_dim;
  if (steps == 0) fail(at.file, at.path, "length 0 (actions has no rows)");
  return steps;
}

Demo read_demo(const Location& at, const ReadOptions& options) {
  Demo demo;
  demo.name = at.path.substr(at.path.rfind('/') + 1);
  const int64_t steps = read_actions(at, demo);

  demo.attributes = read_attributes(at.file, at.path, at.id, {"num_samples"});
  if (H5Aexists(at.id, "num_samples") > 0) {
    const std::optional<json> n = read_attribute(at.file, at.path, at.id, "num_samples");
    if (!n || !n->is_number_integer())
      fail(at.file, at.path, "attribute num_samples must be an integer");
    if (n->get<int64_t>() != steps)
      fail(at.file, at.path,
           "attribute num_samples is " + std::to_string(n->get<int64_t>()) + ", but actions has " +
               std::to_string(steps) + " rows");
  }

  if (has_link(at, "rewards")) {
    demo.rewards = read_column(at, "rewards", "rewards");
  } else {
    demo.rewards.assign(static_cast<size_t>(steps), 0.0f);
  }
  if (has_link(at, "dones")) {
    const std::vector<float> dones = read_column(at, "dones", "dones");
    demo.dones.resize(dones.size());
    for (size_t i = 0; i < dones.size(); ++i) demo.dones[i] = dones[i] != 0.0f;
  } else {
    demo.dones.assign(static_cast<size_t>(steps), 0);
    demo.dones.back() = 1;
  }
  if (options.sim_states && has_link(at, "states"))
    demo.sim_states = read_rows<double>(at, "states", H5T_NATIVE_DOUBLE, "states");
  if (has_link(at, "obs")) {
    Handle obs = open_child(at, "obs", H5I_GROUP);
    read_obs(Location{at.file, obs.get(), at.child("obs")}, options, demo);
  } else if (!options.obs_keys.empty()) {
    fail(at.file, at.child("obs"), "no obs group (asked for obs key " + options.obs_keys.front() + ")");
  }
  if (options.per_step)
    for (const std::string& name : link_names(at)) {
      if (demo_reserved_names().count(name) || child_kind(at, name) != H5I_DATASET) continue;
      demo.per_step[name] = read_rows<float>(at, name, H5T_NATIVE_FLOAT, "a per-step array");
    }
  return demo;
}

// ---------------------------------------------------------------------------------------------
// Reading Minari's layout: episode_N groups at the file's root, each with actions, rewards,
// terminations, truncations, and observations and infos one row longer (the first row is the
// reset's). A row t of our obs is the observation before action t, so the last observation is
// dropped; a per-step value is the info after the step, so the first info row is dropped.

bool is_episode_name(const std::string& name, uint64_t* number) {
  return name.compare(0, 8, "episode_") == 0 && is_demo_name("demo_" + name.substr(8), number);
}

// A T-long array as floats; h5py writes numpy's bool as a 1-byte HDF5 enum, which HDF5 does not
// convert to float, so those are read as their bytes.
std::vector<float> read_steps(const Location& at, const std::string& name, const char* what) {
  Handle dataset = open_child(at, name, H5I_DATASET);
  const ArrayInfo info = dataset_info(dataset.get());
  if (info.type_class != H5T_ENUM) {
    dataset.close();
    return read_column(at, name, what);
  }
  if (info.type_size != 1 || info.dims.size() != 1)
    fail(at.file, at.child(name), std::string(what) + " must be a T-long bool or numeric array, got " + info.describe());
  Handle type(H5Dget_type(dataset.get()), H5Tclose);
  Handle native(H5Tget_native_type(type.get(), H5T_DIR_ASCEND), H5Tclose);
  const std::vector<uint8_t> bytes = read_all<uint8_t>(at, name, dataset.get(), native.get(), info.count());
  return std::vector<float>(bytes.begin(), bytes.end());
}

// One observation array of T + 1 rows as obs key `key` (its first T rows).
void read_minari_observation(const Location& at, const std::string& name, const std::string& key, int64_t steps,
                             Demo& demo) {
  Handle dataset = open_child(at, name, H5I_DATASET);
  const ArrayInfo info = dataset_info(dataset.get());
  const bool uint8 = info.type_class == H5T_INTEGER && info.type_size == 1 && !info.is_signed;
  if (info.dims.empty() || info.dims[0] != static_cast<hsize_t>(steps + 1))
    fail(at.file, at.child(name), "must have " + std::to_string(steps + 1) + " rows (one per step and the last), got " +
                                      info.describe());
  if (info.dims.size() == 4 || uint8) {
    if (!uint8 || info.dims.size() != 4 || info.dims[3] != 3)
      fail(at.file, at.child(name), "an image observation must be (T+1) x H x W x 3 uint8, got " + info.describe());
    ImageArray image = read_image(at, name, dataset.get(), info);
    image.pixels.resize(static_cast<size_t>(steps) * image.height * image.width * 3);
    demo.image_obs[key] = std::move(image);
    return;
  }
  if (!info.numeric() || info.dims.size() > 2)
    fail(at.file, at.child(name), "an observation must be (T+1) x H x W x 3 uint8 or (T+1) / (T+1) x D numeric, got " +
                                      info.describe());
  dataset.close();
  FloatArray rows = read_rows<float>(at, name, H5T_NATIVE_FLOAT, "an observation");
  rows.values.resize(static_cast<size_t>(steps * rows.dim));
  demo.state_obs[key] = std::move(rows);
}

Demo read_minari_episode(const Location& at, uint64_t number, const ReadOptions& options) {
  Demo demo;
  demo.name = demo_name(static_cast<int64_t>(number));
  const int64_t steps = read_actions(at, demo);
  demo.attributes = read_attributes(at.file, at.path, at.id, {});
  demo.rewards = has_link(at, "rewards") ? read_steps(at, "rewards", "rewards") : std::vector<float>(steps, 0.0f);
  // Done: terminated or truncated; an episode with neither flag at its end still ends there.
  demo.dones.assign(static_cast<size_t>(steps), 0);
  for (const char* flag : {"terminations", "truncations"}) {
    if (!has_link(at, flag)) continue;
    const std::vector<float> v = read_steps(at, flag, flag);
    if (static_cast<int64_t>(v.size()) != steps)
      fail(at.file, at.child(flag), "has " + std::to_string(v.size()) + " rows, actions " + std::to_string(steps));
    for (int64_t t = 0; t < steps; ++t) demo.dones[t] = demo.dones[t] || v[t] != 0.0f;
  }
  demo.dones.back() = 1;

  if (!has_link(at, "observations")) fail(at.file, at.child("observations"), "missing");
  // A plain observation array is obs key `state`; a dict's keys keep their names.
  std::vector<std::pair<std::string, std::string>> keys;  // (name inside `obs`, obs key)
  const bool plain = child_kind(at, "observations") == H5I_DATASET;
  Handle obs_group = plain ? Handle() : open_child(at, "observations", H5I_GROUP);
  const Location obs = plain ? Location{at.file, at.id, at.path}
                             : Location{at.file, obs_group.get(), at.child("observations")};
  if (plain) {
    keys.emplace_back("observations", "state");
  } else {
    for (const std::string& key : link_names(obs)) {
      if (child_kind(obs, key) != H5I_DATASET)
        fail(at.file, obs.child(key), "a nested observation dict (erlvlm reads one level of keys)");
      keys.emplace_back(key, key);
    }
  }
  for (const std::string& wanted : options.obs_keys)
    if (std::none_of(keys.begin(), keys.end(), [&](const auto& k) { return k.second == wanted; }))
      fail(at.file, at.child("observations"), "no observation key " + wanted);
  for (const auto& [name, key] : keys)
    if (options.obs_keys.empty() || std::count(options.obs_keys.begin(), options.obs_keys.end(), key))
      read_minari_observation(obs, name, key, steps, demo);

  if (options.per_step && has_link(at, "infos") && child_kind(at, "infos") == H5I_GROUP) {
    Handle infos_group = open_child(at, "infos", H5I_GROUP);
    const Location infos{at.file, infos_group.get(), at.child("infos")};
    for (const std::string& name : link_names(infos)) {
      if (child_kind(infos, name) != H5I_DATASET) continue;
      Handle d = open_child(infos, name, H5I_DATASET);
      const ArrayInfo info = dataset_info(d.get());
      d.close();
      // Only T + 1 numbers or flags, one a row: what an info holds besides is not a per-step value.
      if (info.dims.size() != 1 || info.dims[0] != static_cast<hsize_t>(steps + 1) ||
          !(info.numeric() || (info.type_class == H5T_ENUM && info.type_size == 1)))
        continue;
      std::vector<float> v = read_steps(infos, name, "an info");
      FloatArray rows;
      rows.values.assign(v.begin() + 1, v.end());
      demo.per_step[name] = std::move(rows);
    }
  }
  return demo;
}

Dataset read_minari(const Location& root, const std::vector<std::pair<uint64_t, std::string>>& episodes,
                    const ReadOptions& options) {
  Dataset dataset;
  dataset.attributes = read_attributes(root.file, "/", root.id, {"env_spec"});
  // Minari keeps the environment as Gymnasium's EnvSpec in JSON: its id is the env's name.
  if (H5Aexists(root.id, "env_spec") > 0)
    if (const std::optional<json> spec = read_attribute(root.file, "/", root.id, "env_spec");
        spec && spec->is_object() && spec->contains("id") && (*spec)["id"].is_string())
      dataset.env_args = {{"env_name", (*spec)["id"]}, {"type", "minari"}};
  for (const auto& [number, name] : episodes) {
    Handle group = open_child(root, name, H5I_GROUP);
    dataset.demos.push_back(read_minari_episode(Location{root.file, group.get(), "/" + name}, number, options));
  }
  return dataset;
}

// ---------------------------------------------------------------------------------------------
// Writing

struct Writer {
  const std::string& origin;  // the destination path, for messages
  const WriteOptions& options;

  Handle group(hid_t parent, const std::string& name, const std::string& where) const {
    Handle g(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
    if (!g.valid()) fail(origin, where, "cannot create the group: " + hdf5_reason());
    return g;
  }

  // A dataset of `dims` from `data` (of memory_type), stored as file_type; images are chunked
  // one frame a chunk so a reader can load single frames, and optionally compressed.
  void dataset(hid_t parent, const std::string& name, const std::string& where, hid_t file_type, hid_t memory_type,
               const std::vector<hsize_t>& dims, const void* data, bool image = false) const {
    Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
    Handle create(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
    if (image) {
      std::vector<hsize_t> chunk = dims;
      chunk[0] = 1;
      H5Pset_chunk(create.get(), static_cast<int>(chunk.size()), chunk.data());
      if (options.image_gzip_level > 0) H5Pset_deflate(create.get(), static_cast<unsigned>(options.image_gzip_level));
    }
    Handle d(H5Dcreate2(parent, name.c_str(), file_type, space.get(), H5P_DEFAULT, create.get(), H5P_DEFAULT),
             H5Dclose);
    if (!d.valid()) fail(origin, where, "cannot create the dataset: " + hdf5_reason());
    if (H5Dwrite(d.get(), memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
      fail(origin, where, "cannot write: " + hdf5_reason());
    if (!d.close()) fail(origin, where, "cannot write: " + hdf5_reason());
  }

  template <class T>
  void rows(hid_t parent, const std::string& name, const std::string& where, hid_t file_type, hid_t memory_type,
            const Rows<T>& a, bool always_2d) const {
    std::vector<hsize_t> dims = {static_cast<hsize_t>(a.rows())};
    if (always_2d || a.dim != 1) dims.push_back(static_cast<hsize_t>(a.dim));
    dataset(parent, name, where, file_type, memory_type, dims, a.values.data());
  }

  void attribute(hid_t location, const std::string& where, const std::string& name, const json& value) const {
    Handle space(H5Screate(H5S_SCALAR), H5Sclose);
    auto write = [&](hid_t file_type, hid_t memory_type, const void* data) {
      Handle a(H5Acreate2(location, name.c_str(), file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
      if (!a.valid() || H5Awrite(a.get(), memory_type, data) < 0)
        fail(origin, where, "cannot write attribute " + name + ": " + hdf5_reason());
    };
    if (value.is_boolean()) {
      Handle type(H5Tenum_create(H5T_NATIVE_INT8), H5Tclose);
      const int8_t no = 0, yes = 1;
      H5Tenum_insert(type.get(), "FALSE", &no);
      H5Tenum_insert(type.get(), "TRUE", &yes);
      const int8_t v = value.get<bool>() ? 1 : 0;
      write(type.get(), type.get(), &v);
    } else if (value.is_number_unsigned() && value.get<uint64_t>() > uint64_t(std::numeric_limits<int64_t>::max())) {
      const uint64_t v = value.get<uint64_t>();
      write(H5T_STD_U64LE, H5T_NATIVE_UINT64, &v);
    } else if (value.is_number_integer()) {
      const int64_t v = value.get<int64_t>();
      write(H5T_STD_I64LE, H5T_NATIVE_INT64, &v);
    } else if (value.is_number()) {
      const double v = value.get<double>();
      write(H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v);
    } else {
      const std::string text = value.is_string() ? value.get<std::string>() : value.dump();
      Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
      H5Tset_size(type.get(), H5T_VARIABLE);
      H5Tset_cset(type.get(), H5T_CSET_UTF8);
      const char* p = text.c_str();
      write(type.get(), type.get(), &p);
    }
  }

  void attributes(hid_t location, const std::string& where, const json& values) const {
    for (const auto& [name, value] : values.items()) attribute(location, where, name, value);
  }

  void demo(hid_t data, const Demo& demo) const {
    const std::string where = "/data/" + demo.name;
    Handle g = group(data, demo.name, where);
    const int64_t steps = static_cast<int64_t>(demo.actions.size()) / demo.action_dim;
    attribute(g.get(), where, "num_samples", steps);
    attributes(g.get(), where, demo.attributes);
    const hsize_t t = static_cast<hsize_t>(steps);
    dataset(g.get(), "actions", where + "/actions", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT,
            {t, static_cast<hsize_t>(demo.action_dim)}, demo.actions.data());
    dataset(g.get(), "rewards", where + "/rewards", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, {t}, demo.rewards.data());
    dataset(g.get(), "dones", where + "/dones", H5T_STD_U8LE, H5T_NATIVE_UINT8, {t}, demo.dones.data());
    if (!demo.sim_states.values.empty())
      rows(g.get(), "states", where + "/states", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, demo.sim_states, true);
    for (const auto& [name, a] : demo.per_step)
      rows(g.get(), name, where + "/" + name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, a, false);
    Handle obs = group(g.get(), "obs", where + "/obs");
    for (const auto& [key, a] : demo.state_obs)
      rows(obs.get(), key, where + "/obs/" + key, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, a, true);
    for (const auto& [key, image] : demo.image_obs)
      dataset(obs.get(), key, where + "/obs/" + key, H5T_STD_U8LE, H5T_NATIVE_UINT8,
              {t, static_cast<hsize_t>(image.height), static_cast<hsize_t>(image.width), 3}, image.pixels.data(),
              /*image=*/true);
  }

  void file(hid_t file, const Dataset& dataset) const {
    Handle data = group(file, "data", "/data");
    attribute(data.get(), "/data", "total", dataset.total_steps());
    attribute(data.get(), "/data", "env_args", dataset.env_args.dump(4));
    attributes(data.get(), "/data", dataset.attributes);
    for (const Demo& d : dataset.demos) demo(data.get(), d);
  }
};

std::string random_suffix() {
  static std::mt19937_64 generator(std::random_device{}());
  char buf[16];
  std::snprintf(buf, sizeof buf, "%06llx", static_cast<unsigned long long>(generator() & 0xffffff));
  return buf;
}

}  // namespace

std::string demo_name(int64_t index) { return "demo_" + std::to_string(index); }

int64_t Dataset::total_steps() const {
  int64_t total = 0;
  for (const Demo& d : demos) total += d.action_dim > 0 ? static_cast<int64_t>(d.actions.size()) / d.action_dim : 0;
  return total;
}

void validate(const Dataset& dataset, const std::string& origin) {
  if (dataset.demos.empty()) fail(origin, "/data", "no demonstrations");
  if (!dataset.env_args.is_object()) fail(origin, "/data", "env_args must be a JSON object");
  check_attributes(dataset.attributes, {"total", "env_args"}, origin, "/data");
  std::set<std::string> names;
  for (const Demo& demo : dataset.demos) {
    if (!is_demo_name(demo.name)) fail(origin, "/data/" + demo.name, "a demo's name must be demo_N");
    if (!names.insert(demo.name).second) fail(origin, "/data/" + demo.name, "two demos of this name");
    validate_demo(demo, origin);
  }
}

Dataset read_hdf5(const std::string& path, const ReadOptions& options) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path + ": no such file");
  if (fs::is_directory(path, ec)) throw Error(path + ": a directory, not an HDF5 file");
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  silence_hdf5();
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    hdf5_reason();
    throw Error(path + ": not an HDF5 file");
  }
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.valid()) throw Error(path + ": cannot open: " + hdf5_reason());
  const Location root{path, file.get(), ""};
  if (!has_link(root, "data")) {
    std::vector<std::pair<uint64_t, std::string>> episodes;
    for (const std::string& name : link_names(root)) {
      uint64_t number = 0;
      if (is_episode_name(name, &number)) episodes.emplace_back(number, name);
    }
    if (episodes.empty())
      fail(path, "/data", "no such group (a robomimic file keeps its demos in data/demo_N, a Minari file in episode_N)");
    std::sort(episodes.begin(), episodes.end());
    Dataset dataset = read_minari(root, episodes, options);
    validate(dataset, path);
    return dataset;
  }
  Handle data_group = open_child(root, "data", H5I_GROUP);
  const Location data{path, data_group.get(), "/data"};

  Dataset dataset;
  dataset.attributes = read_attributes(path, "/data", data.id, {"total", "env_args"});
  if (H5Aexists(data.id, "env_args") > 0) {
    std::optional<json> env_args = read_attribute(path, "/data", data.id, "env_args");
    if (!env_args || !env_args->is_object())
      fail(path, "/data: attribute env_args", "must be a JSON object (or a string holding one)");
    dataset.env_args = std::move(*env_args);
  }

  std::vector<std::pair<uint64_t, std::string>> demos;
  for (const std::string& name : link_names(data)) {
    uint64_t number = 0;
    if (is_demo_name(name, &number)) demos.emplace_back(number, name);
  }
  if (demos.empty()) fail(path, "/data", "no demo_N groups");
  std::sort(demos.begin(), demos.end());
  for (const auto& [number, name] : demos) {
    Handle group = open_child(data, name, H5I_GROUP);
    dataset.demos.push_back(read_demo(Location{path, group.get(), data.child(name)}, options));
  }
  validate(dataset, path);
  return dataset;
}

void write_hdf5(const Dataset& dataset, const std::string& path, const WriteOptions& options) {
  validate(dataset, path);
  if (options.image_gzip_level < 0 || options.image_gzip_level > 9)
    throw Error(path + ": image_gzip_level must be 0 (none) to 9, got " + std::to_string(options.image_gzip_level));
  const fs::path target(path);
  const fs::path folder = target.has_parent_path() ? target.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) throw Error(path + ": the folder " + folder.string() + " does not exist");
  if (fs::is_directory(target, ec)) throw Error(path + ": a directory is in the way");

  std::lock_guard<std::mutex> lock(hdf5_mutex());
  silence_hdf5();
  // H5F_ACC_EXCL creates the temporary name or fails: never someone else's file.
  std::string temporary;
  Handle file;
  for (int attempt = 0; attempt < 16 && !file.valid(); ++attempt) {
    temporary = path + ".tmp-" + random_suffix();
    file = Handle(H5Fcreate(temporary.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
  }
  if (!file.valid()) throw Error(path + ": cannot create a temporary file beside it: " + hdf5_reason());
  try {
    Writer{path, options}.file(file.get(), dataset);
    if (!file.close()) throw Error(path + ": cannot finish the file: " + hdf5_reason());
    // The data reaches the disk before the rename makes it the file at `path`.
    const int fd = ::open(temporary.c_str(), O_RDONLY);
    if (fd < 0 || ::fsync(fd) != 0) {
      if (fd >= 0) ::close(fd);
      throw Error(path + ": cannot sync " + temporary + ": " + std::strerror(errno));
    }
    ::close(fd);
    fs::rename(temporary, target, ec);
    if (ec) throw Error(path + ": cannot move " + temporary + " into place: " + ec.message());
  } catch (...) {
    file.close();
    std::error_code ignored;
    fs::remove(temporary, ignored);
    throw;
  }
}

}  // namespace erlvlm::data
