#pragma once
// One configuration mechanism for every command: a schema of typed keys with defaults,
// YAML files layered in order, then `key=value` overrides from the command line (Hydra style).
// Nested YAML maps are addressed with dotted keys ("teacher.base_url"). An unknown key or a
// value of the wrong type is an erlvlm::Error naming the key and where it came from.
// A YAML file may start with `extends: other.yaml` (relative to itself) to inherit a preset.
// Hostile files are refused: non-regular files, files over kMaxConfigFileBytes, `extends:`
// cycles or chains deeper than kMaxExtendsDepth, documents over kMaxYamlNodes nodes once
// aliases are expanded, and a key given twice in one file.
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <variant>
#include <vector>

namespace YAML {
class Node;
}

namespace erlvlm {

constexpr int kMaxExtendsDepth = 16;
// yaml-cpp shares an aliased node instead of copying it, so a small file of nested aliases
// stands for an exponentially large tree: walking it would never end.
constexpr size_t kMaxYamlNodes = 100'000;

// Parses YAML text; malformed YAML, or more than kMaxYamlNodes nodes counting each alias
// expansion, is a one-line erlvlm::Error naming `origin` (and the line where known).
YAML::Node parse_yaml(const std::string& text, const std::string& origin);
// parse_yaml of a file read with read_regular_file (at most kMaxConfigFileBytes).
YAML::Node load_yaml_file(const std::string& path, const std::string& what = "YAML file");

using ConfigValue = std::variant<bool, int64_t, double, std::string, std::vector<std::string>,
                                 std::vector<double>>;

enum class ConfigType { Bool, Int, Double, String, StringList, DoubleList };

struct ConfigKey {
  std::string key;
  ConfigType type;
  ConfigValue default_value;
  std::string help;
  std::vector<std::string> choices;  // for String keys: the allowed values (empty: any)
};

class ConfigSchema {
 public:
  ConfigSchema& add_bool(const std::string& key, bool def, const std::string& help);
  ConfigSchema& add_int(const std::string& key, int64_t def, const std::string& help);
  ConfigSchema& add_double(const std::string& key, double def, const std::string& help);
  ConfigSchema& add_string(const std::string& key, const std::string& def, const std::string& help,
                           std::vector<std::string> choices = {});
  ConfigSchema& add_string_list(const std::string& key, std::vector<std::string> def,
                                const std::string& help);
  ConfigSchema& add_double_list(const std::string& key, std::vector<double> def,
                                const std::string& help);
  // Adds every key of `other`; a key declared twice must have the same type.
  ConfigSchema& merge(const ConfigSchema& other);

  const ConfigKey* find(const std::string& key) const;
  // Whether some declared key starts with `prefix` ("teacher." for "teacher.model").
  bool has_prefix(const std::string& prefix) const;
  const std::vector<ConfigKey>& keys() const { return keys_; }
  // "key (type, default): help" lines, for --help texts.
  std::string describe() const;

 private:
  ConfigSchema& add(ConfigKey key);
  std::vector<ConfigKey> keys_;
};

class Config {
 public:
  explicit Config(const ConfigSchema& schema);

  // Defaults, then each YAML file in order, then each "key=value" override.
  static Config resolve(const ConfigSchema& schema, const std::vector<std::string>& yaml_files,
                        const std::vector<std::string>& overrides);

  void apply_yaml_file(const std::string& path);
  void apply_yaml_text(const std::string& text, const std::string& origin);
  void apply_override(const std::string& key_equals_value);
  // Sets a key from its text form (parsed as YAML, then checked against the key's type).
  void set(const std::string& key, const std::string& value_text, const std::string& origin = "");

  bool get_bool(const std::string& key) const;
  int64_t get_int(const std::string& key) const;
  double get_double(const std::string& key) const;
  const std::string& get_string(const std::string& key) const;
  const std::vector<std::string>& get_string_list(const std::string& key) const;
  const std::vector<double>& get_double_list(const std::string& key) const;
  // True when the key was set by a file or an override, not left at its default.
  bool is_set(const std::string& key) const;
  // The value as one line of text (lists comma-separated), for messages and comparisons.
  std::string value_text(const std::string& key) const;

  // The resolved configuration as nested YAML; reading it back gives an equal Config.
  std::string to_yaml() const;
  void save(const std::string& path) const;
  const ConfigSchema& schema() const { return schema_; }
  bool operator==(const Config& other) const { return values_ == other.values_; }

 private:
  const ConfigValue& value(const std::string& key, ConfigType expected) const;
  void apply_yaml(const YAML::Node& root, const std::string& origin);
  ConfigSchema schema_;
  std::map<std::string, ConfigValue> values_;
  std::map<std::string, bool> explicitly_set_;
};

}  // namespace erlvlm
