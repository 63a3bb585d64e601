#pragma once
// One configuration mechanism for every command: a schema of typed keys with defaults,
// YAML files layered in order, then `key=value` overrides from the command line (Hydra style).
// Nested YAML maps are addressed with dotted keys ("teacher.base_url"). An unknown key or a
// value of the wrong type is an erlvlm::Error naming the key and where it came from.
// A YAML file may start with `extends: other.yaml` (relative to itself) to inherit a preset.
#include <cstdint>
#include <map>
#include <string>
#include <variant>
#include <vector>

namespace erlvlm {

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

  // The resolved configuration as nested YAML; reading it back gives an equal Config.
  std::string to_yaml() const;
  void save(const std::string& path) const;
  const ConfigSchema& schema() const { return schema_; }
  bool operator==(const Config& other) const { return values_ == other.values_; }

 private:
  const ConfigValue& value(const std::string& key, ConfigType expected) const;
  ConfigSchema schema_;
  std::map<std::string, ConfigValue> values_;
  std::map<std::string, bool> explicitly_set_;
};

}  // namespace erlvlm
