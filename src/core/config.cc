#include "erlvlm/core/config.h"

#include <yaml-cpp/depthguard.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <type_traits>
#include <variant>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm {
namespace fs = std::filesystem;
namespace {

const char* type_name(ConfigType t) {
  switch (t) {
    case ConfigType::Bool: return "bool";
    case ConfigType::Int: return "int";
    case ConfigType::Double: return "number";
    case ConfigType::String: return "string";
    case ConfigType::StringList: return "list of strings";
    case ConfigType::DoubleList: return "list of numbers";
  }
  return "?";
}

std::string where(const std::string& origin) { return origin.empty() ? "" : origin + ": "; }

// Edit distance, to suggest the key a user probably meant.
size_t distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diag = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

bool parse_bool(const std::string& s, bool* out) {
  static const std::set<std::string> yes{"true", "True", "TRUE", "yes", "on", "1"};
  static const std::set<std::string> no{"false", "False", "FALSE", "no", "off", "0"};
  if (yes.count(s)) { *out = true; return true; }
  if (no.count(s)) { *out = false; return true; }
  return false;
}

bool parse_int(const std::string& s, int64_t* out) {
  if (s.empty()) return false;
  size_t pos = 0;
  try {
    long long v = std::stoll(s, &pos, 10);
    if (pos == s.size()) { *out = v; return true; }
    // Accept integral scientific notation such as 1e6 (common in RL configs).
    double d = std::stod(s, &pos);
    if (pos == s.size() && std::floor(d) == d && std::fabs(d) < 9.0e18) {
      *out = static_cast<int64_t>(d);
      return true;
    }
  } catch (const std::exception&) {
  }
  return false;
}

bool parse_double(const std::string& s, double* out) {
  if (s.empty()) return false;
  try {
    size_t pos = 0;
    double v = std::stod(s, &pos);
    if (pos == s.size()) { *out = v; return true; }
  } catch (const std::exception&) {
  }
  return false;
}

ConfigValue convert(const YAML::Node& node, const ConfigKey& key, const std::string& origin) {
  auto bad = [&](const std::string& got) {
    return Error(where(origin) + "config key '" + key.key + "' expects a " + type_name(key.type) +
                 ", got " + got);
  };
  auto scalar_text = [&]() -> std::string {
    if (!node.IsScalar()) throw bad(node.IsSequence() ? "a list" : node.IsMap() ? "a map" : "nothing");
    return node.Scalar();
  };
  switch (key.type) {
    case ConfigType::Bool: {
      bool b;
      std::string s = scalar_text();
      if (!parse_bool(s, &b)) throw bad("'" + s + "'");
      return b;
    }
    case ConfigType::Int: {
      int64_t v;
      std::string s = scalar_text();
      if (!parse_int(s, &v)) throw bad("'" + s + "'");
      return v;
    }
    case ConfigType::Double: {
      double v;
      std::string s = scalar_text();
      if (!parse_double(s, &v)) throw bad("'" + s + "'");
      return v;
    }
    case ConfigType::String: {
      std::string s = node.IsNull() ? "" : scalar_text();
      if (!key.choices.empty() &&
          std::find(key.choices.begin(), key.choices.end(), s) == key.choices.end()) {
        std::string all;
        for (const auto& c : key.choices) all += (all.empty() ? "" : "|") + c;
        throw Error(where(origin) + "config key '" + key.key + "' must be one of " + all +
                    ", got '" + s + "'");
      }
      return s;
    }
    case ConfigType::StringList: {
      if (!node.IsSequence()) throw bad(node.IsScalar() ? "'" + node.Scalar() + "'" : "a map");
      std::vector<std::string> out;
      for (const auto& item : node) {
        if (!item.IsScalar()) throw bad("a nested list or map");
        out.push_back(item.Scalar());
      }
      return out;
    }
    case ConfigType::DoubleList: {
      if (!node.IsSequence()) throw bad(node.IsScalar() ? "'" + node.Scalar() + "'" : "a map");
      std::vector<double> out;
      for (const auto& item : node) {
        double v;
        if (!item.IsScalar() || !parse_double(item.Scalar(), &v)) throw bad("a non-number in the list");
        out.push_back(v);
      }
      return out;
    }
  }
  throw bad("?");
}

YAML::Node to_node(const ConfigValue& v) {
  YAML::Node n;
  std::visit(
      [&](const auto& x) {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, double>) {
          // Round-trip exactly, and keep a decimal point so it reads back as a number.
          std::ostringstream os;
          os.precision(17);
          os << x;
          std::string s = os.str();
          if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
          n = s;
        } else if constexpr (std::is_same_v<T, std::vector<double>>) {
          n = YAML::Node(YAML::NodeType::Sequence);
          for (double d : x) n.push_back(to_node(ConfigValue(d)));
        } else {
          n = x;
        }
      },
      v);
  return n;
}

// "origin:line: malformed YAML: why" (no line where yaml-cpp knows none).
Error yaml_error(const std::string& origin, const YAML::Mark& mark, const std::string& why) {
  std::string at = mark.is_null() ? "" : ":" + std::to_string(mark.line + 1);
  return Error(origin + at + ": malformed YAML: " + why);
}

}  // namespace

// ---------------------------------------------------------------- YAML files

YAML::Node parse_yaml(const std::string& text, const std::string& origin) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::DeepRecursion& e) {  // its own message says only "bad file"
    throw yaml_error(origin, e.mark, "nested more than " + std::to_string(e.depth()) + " levels deep");
  } catch (const YAML::Exception& e) {
    throw yaml_error(origin, e.mark, e.msg);
  }
  // Count the nodes a walk would visit, each alias as often as it is used; iterative, so that
  // deep nesting cannot overflow the stack here.
  size_t visited = 0;
  std::vector<YAML::Node> pending{root};
  while (!pending.empty()) {
    YAML::Node node = pending.back();
    pending.pop_back();
    if (++visited > kMaxYamlNodes)
      throw Error(origin + ": too many nodes (alias expansion?): over " +
                  std::to_string(kMaxYamlNodes) + " in one YAML document");
    if (node.IsMap()) {
      for (const auto& kv : node) pending.push_back(kv.first), pending.push_back(kv.second);
    } else if (node.IsSequence()) {
      for (const auto& item : node) pending.push_back(item);
    }
  }
  return root;
}

YAML::Node load_yaml_file(const std::string& path, const std::string& what) {
  return parse_yaml(read_regular_file(path, kMaxConfigFileBytes, what), path);
}

// ---------------------------------------------------------------- schema

ConfigSchema& ConfigSchema::add(ConfigKey key) {
  for (auto& k : keys_) {
    if (k.key == key.key) {
      if (k.type != key.type) throw Error("config key '" + key.key + "' declared with two types");
      k = std::move(key);
      return *this;
    }
  }
  keys_.push_back(std::move(key));
  return *this;
}

ConfigSchema& ConfigSchema::add_bool(const std::string& key, bool def, const std::string& help) {
  return add({key, ConfigType::Bool, def, help, {}});
}
ConfigSchema& ConfigSchema::add_int(const std::string& key, int64_t def, const std::string& help) {
  return add({key, ConfigType::Int, def, help, {}});
}
ConfigSchema& ConfigSchema::add_double(const std::string& key, double def, const std::string& help) {
  return add({key, ConfigType::Double, def, help, {}});
}
ConfigSchema& ConfigSchema::add_string(const std::string& key, const std::string& def,
                                       const std::string& help, std::vector<std::string> choices) {
  return add({key, ConfigType::String, def, help, std::move(choices)});
}
ConfigSchema& ConfigSchema::add_string_list(const std::string& key, std::vector<std::string> def,
                                            const std::string& help) {
  return add({key, ConfigType::StringList, std::move(def), help, {}});
}
ConfigSchema& ConfigSchema::add_double_list(const std::string& key, std::vector<double> def,
                                            const std::string& help) {
  return add({key, ConfigType::DoubleList, std::move(def), help, {}});
}
ConfigSchema& ConfigSchema::merge(const ConfigSchema& other) {
  for (const auto& k : other.keys_) add(k);
  return *this;
}

const ConfigKey* ConfigSchema::find(const std::string& key) const {
  for (const auto& k : keys_)
    if (k.key == key) return &k;
  return nullptr;
}

bool ConfigSchema::has_prefix(const std::string& prefix) const {
  for (const auto& k : keys_)
    if (k.key.compare(0, prefix.size(), prefix) == 0) return true;
  return false;
}

std::string ConfigSchema::describe() const {
  std::ostringstream os;
  for (const auto& k : keys_) {
    YAML::Emitter e;
    e << YAML::Flow << to_node(k.default_value);
    os << "  " << k.key << " (" << type_name(k.type) << ", default " << e.c_str() << "): " << k.help;
    if (!k.choices.empty()) {
      os << " [";
      for (size_t i = 0; i < k.choices.size(); ++i) os << (i ? "|" : "") << k.choices[i];
      os << "]";
    }
    os << "\n";
  }
  return os.str();
}

// ---------------------------------------------------------------- config

Config::Config(const ConfigSchema& schema) : schema_(schema) {
  for (const auto& k : schema_.keys()) values_[k.key] = k.default_value;
}

Config Config::resolve(const ConfigSchema& schema, const std::vector<std::string>& yaml_files,
                       const std::vector<std::string>& overrides) {
  Config c(schema);
  for (const auto& f : yaml_files) c.apply_yaml_file(f);
  for (const auto& o : overrides) c.apply_override(o);
  return c;
}

void Config::apply_yaml_file(const std::string& path) {
  // Follow `extends:` from this file to its root preset, reading each file once; the base is
  // applied first so that each file overrides what it extends.
  std::vector<std::pair<std::string, YAML::Node>> chain;  // the file first, its root preset last
  std::vector<std::string> identities;  // canonical paths of `chain`, to detect cycles
  std::string file = path, extends_line;  // extends_line: "child.yaml:1", where `file` was named
  for (;;) {
    std::error_code ec;
    fs::path canonical = fs::weakly_canonical(fs::absolute(file, ec), ec);
    const std::string identity = ec ? file : canonical.string();
    auto seen = std::find(identities.begin(), identities.end(), identity);
    if (seen != identities.end()) {
      std::string cycle;
      for (auto i = chain.begin() + (seen - identities.begin()); i != chain.end(); ++i)
        cycle += i->first + " -> ";
      throw Error(extends_line + ": 'extends' makes a cycle: " + cycle + file);
    }
    if (static_cast<int>(chain.size()) == kMaxExtendsDepth)
      throw Error(extends_line + ": 'extends' chain from " + path + " is deeper than " +
                  std::to_string(kMaxExtendsDepth) + " files");
    YAML::Node root;
    try {
      root = load_yaml_file(file, "config file");
    } catch (const Error& e) {
      if (extends_line.empty()) throw;
      throw Error(extends_line + ": 'extends': " + e.what());
    }
    chain.emplace_back(file, root);
    identities.push_back(identity);
    const YAML::Node& const_root = root;  // a const lookup adds no key
    if (!const_root.IsMap() || !const_root["extends"]) break;
    const YAML::Node extends = const_root["extends"];
    extends_line = file + ":" + std::to_string(extends.Mark().line + 1);
    if (!extends.IsScalar() || extends.Scalar().empty())
      throw Error(extends_line + ": 'extends' must name one YAML file");
    file = (fs::path(file).parent_path() / extends.Scalar()).string();
  }
  for (auto i = chain.rbegin(); i != chain.rend(); ++i) apply_yaml(i->second, i->first);
}

void Config::apply_yaml_text(const std::string& text, const std::string& origin) {
  apply_yaml(parse_yaml(text, origin), origin);
}

void Config::apply_yaml(const YAML::Node& root, const std::string& origin) {
  if (root.IsNull()) return;
  if (!root.IsMap()) throw Error(origin + ": a config file must be a map of key: value");
  std::set<std::string> given;  // dotted keys of this document, to refuse one given twice
  // Walk nested maps; a map whose dotted path is a declared key is that key's value.
  std::function<void(const YAML::Node&, const std::string&)> walk = [&](const YAML::Node& map,
                                                                        const std::string& prefix) {
    for (const auto& kv : map) {
      std::string line = origin + ":" + std::to_string(kv.first.Mark().line + 1);
      if (!kv.first.IsScalar()) throw Error(line + ": a config key must be a plain name");
      std::string key = prefix + kv.first.Scalar();
      if (!given.insert(key).second) throw Error(line + ": config key '" + key + "' given twice");
      if (prefix.empty() && key == "extends") continue;
      const ConfigKey* k = schema_.find(key);
      // A map is a group of keys only where declared keys start with its path ("teacher.").
      if (!k && kv.second.IsMap() && schema_.has_prefix(key + ".")) {
        walk(kv.second, key + ".");
        continue;
      }
      if (!k) {
        std::string msg = line + ": unknown config key '" + key + "'";
        std::string best;
        size_t best_d = 4;
        for (const auto& cand : schema_.keys()) {
          size_t d = distance(key, cand.key);
          if (d < best_d) best_d = d, best = cand.key;
        }
        if (!best.empty()) msg += " (did you mean '" + best + "'?)";
        throw Error(msg);
      }
      values_[key] = convert(kv.second, *k, line);
      explicitly_set_[key] = true;
    }
  };
  walk(root, "");
}

void Config::apply_override(const std::string& kv) {
  auto eq = kv.find('=');
  if (eq == std::string::npos || eq == 0)
    throw Error("command-line override '" + kv + "' is not of the form key=value");
  set(kv.substr(0, eq), kv.substr(eq + 1), "command line");
}

void Config::set(const std::string& key, const std::string& value_text, const std::string& origin) {
  YAML::Node node;
  try {
    node = YAML::Load(value_text);
  } catch (const YAML::Exception&) {
    node = YAML::Node(value_text);  // not YAML: take it as a plain string
  }
  // YAML reads an empty value as null; keep it a scalar so strings may be empty.
  if (node.IsNull()) node = YAML::Node(value_text);
  YAML::Node wrapper;
  const ConfigKey* k = schema_.find(key);
  if (!k) {
    // Reuse the suggestion logic of the YAML path.
    YAML::Node map;
    map[key] = node;
    YAML::Emitter e;
    e << map;
    apply_yaml_text(e.c_str(), origin.empty() ? "override" : origin);
    return;
  }
  values_[key] = convert(node, *k, origin);
  explicitly_set_[key] = true;
}

const ConfigValue& Config::value(const std::string& key, ConfigType expected) const {
  const ConfigKey* k = schema_.find(key);
  if (!k) throw Error("internal: config key '" + key + "' is not declared");
  if (k->type != expected)
    throw Error(std::string("internal: config key '") + key + "' is a " + type_name(k->type) +
                ", read as " + type_name(expected));
  return values_.at(key);
}

bool Config::get_bool(const std::string& key) const {
  return std::get<bool>(value(key, ConfigType::Bool));
}
int64_t Config::get_int(const std::string& key) const {
  return std::get<int64_t>(value(key, ConfigType::Int));
}
double Config::get_double(const std::string& key) const {
  return std::get<double>(value(key, ConfigType::Double));
}
const std::string& Config::get_string(const std::string& key) const {
  return std::get<std::string>(value(key, ConfigType::String));
}
const std::vector<std::string>& Config::get_string_list(const std::string& key) const {
  return std::get<std::vector<std::string>>(value(key, ConfigType::StringList));
}
const std::vector<double>& Config::get_double_list(const std::string& key) const {
  return std::get<std::vector<double>>(value(key, ConfigType::DoubleList));
}
bool Config::is_set(const std::string& key) const { return explicitly_set_.count(key) > 0; }

std::string Config::to_yaml() const {
  YAML::Node root(YAML::NodeType::Map);
  for (const auto& k : schema_.keys()) {
    // Build the nested path a.b.c -> root[a][b][c].
    std::vector<std::string> parts;
    std::stringstream ss(k.key);
    for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
    std::vector<YAML::Node> chain{root};
    for (size_t i = 0; i + 1 < parts.size(); ++i) {
      YAML::Node child = chain.back()[parts[i]];
      if (!child.IsMap()) {
        chain.back()[parts[i]] = YAML::Node(YAML::NodeType::Map);
        child = chain.back()[parts[i]];
      }
      chain.push_back(child);
    }
    chain.back()[parts.back()] = to_node(values_.at(k.key));
  }
  YAML::Emitter e;
  e << root;
  return std::string(e.c_str()) + "\n";
}

void Config::save(const std::string& path) const { write_file_atomic(path, to_yaml()); }

std::string Config::value_text(const std::string& key) const {
  const auto value_of = [this](const std::string& k) -> const ConfigValue& {
    const auto it = values_.find(k);
    if (it == values_.end()) throw Error("unknown config key " + k);
    return it->second;
  };
  std::ostringstream s;
  std::visit(
      [&s](const auto& v) {
        using T = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<T, bool>) s << (v ? "true" : "false");
        else if constexpr (std::is_same_v<T, std::vector<std::string>> || std::is_same_v<T, std::vector<double>>)
          for (const auto& x : v) s << x << ",";
        else s << v;
      },
      value_of(key));
  return s.str();
}

}  // namespace erlvlm
