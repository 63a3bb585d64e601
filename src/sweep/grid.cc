// Grid files, their expansion into runs, and sweep.yaml.
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/sweep/sweep.h"
#include "erlvlm/train/train.h"

namespace erlvlm::sweep {
namespace fs = std::filesystem;

namespace {

// A value as key=value takes it: a scalar as written (1e-4 stays 1e-4), a list in flow style.
std::string value_text(const YAML::Node& n) {
  if (n.IsScalar()) return n.Scalar();
  if (n.IsNull()) return "";
  YAML::Emitter e;
  e << YAML::Flow << n;
  return e.c_str();
}

// `teacher=KIND` is the train command's spelling of teacher.kind.
bool known_key(const ConfigSchema& schema, const std::string& key) { return key == "teacher" || schema.find(key); }

std::string canonical_key(const std::string& key) { return key == "teacher" ? "teacher.kind" : key; }

// A file name's characters: what is left is readable and needs no quoting in a shell.
std::string safe(const std::string& text) {
  std::string out = text;
  for (auto& c : out)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.' && c != '=' && c != '+' && c != ',')
      c = '_';
  return out;
}

std::string key_of(const std::string& override_text) { return override_text.substr(0, override_text.find('=')); }

}  // namespace

Grid read_grid(const std::string& path, const std::vector<std::string>& extra) {
  Grid g;
  g.file = path;
  const YAML::Node root = load_yaml_file(path, "grid file");
  if (!root.IsMap()) throw Error(path + ": a grid file is a map with preset:, grid: and set:");
  const ConfigSchema schema = train::train_config_schema();
  std::set<std::string> keys;  // canonical, over grid and set
  const auto take_key = [&](const std::string& where, const std::string& key) {
    if (!known_key(schema, key))
      throw Error(path + ": " + where + key + ": not a setting of erlvlm train (erlvlm train --help lists them; "
                  "nested keys are spelled sac.lr)");
    if (!keys.insert(canonical_key(key)).second)
      throw Error(path + ": " + where + key + ": given twice (a key is either in grid: or in set:, once)");
  };
  for (const auto& kv : root) {
    const std::string top = kv.first.Scalar();
    if (top != "preset" && top != "grid" && top != "set")
      throw Error(path + ": " + top + ": unknown key (a grid file has preset:, grid: and set:)");
  }
  const YAML::Node preset = root["preset"];
  if (!preset || preset.IsNull()) throw Error(path + ": preset: missing (a preset file or a list of them)");
  std::vector<std::string> presets;
  if (preset.IsScalar()) {
    presets.push_back(preset.Scalar());
  } else if (preset.IsSequence() && preset.size() > 0) {
    for (const auto& p : preset) {
      if (!p.IsScalar()) throw Error(path + ": preset: each entry is a file name");
      presets.push_back(p.Scalar());
    }
  } else {
    throw Error(path + ": preset: a preset file or a non-empty list of them");
  }
  for (const auto& p : presets) {
    std::error_code ec;
    if (!fs::is_regular_file(p, ec))
      throw Error(path + ": preset: " + p + " is not a file (preset paths are relative to the current folder)");
    const std::string absolute = fs::absolute(p).lexically_normal().string();
    if (std::find(g.presets.begin(), g.presets.end(), absolute) != g.presets.end())
      throw Error(path + ": preset: " + p + " is listed twice");
    g.presets.push_back(absolute);
  }
  std::set<std::string> variant_keys;  // keys the variants set (several variants may set one)
  if (const YAML::Node grid = root["grid"]; grid && !grid.IsNull()) {
    if (!grid.IsMap()) throw Error(path + ": grid: a map of key to a list of values");
    for (const auto& kv : grid) {
      Axis a;
      a.key = kv.first.Scalar();
      const std::string where = path + ": grid." + a.key;
      if (!kv.second.IsSequence() || kv.second.size() == 0)
        throw Error(where + ": a non-empty list of values (a fixed value goes in set:)");
      const bool variants = !known_key(schema, a.key) && kv.second[0].IsMap();
      if (!variants) take_key("grid.", a.key);
      for (const auto& v : kv.second) {
        if (variants != v.IsMap())
          throw Error(where + ": either every value is a variant (a map with name:) or none is");
        std::vector<std::string> settings;
        std::string label;
        if (variants) {
          for (const auto& setting : v) {
            const std::string key = setting.first.Scalar();
            if (key == "name") {
              label = value_text(setting.second);
              continue;
            }
            if (!known_key(schema, key))
              throw Error(where + ": " + key + ": not a setting of erlvlm train (erlvlm train --help lists them)");
            variant_keys.insert(canonical_key(key));
            settings.push_back(key + "=" + value_text(setting.second));
          }
          if (label.empty()) throw Error(where + ": each variant needs a name: (its part of the run names)");
        } else {
          label = value_text(v);
          settings.push_back(a.key + "=" + label);
        }
        if (std::find(a.labels.begin(), a.labels.end(), label) != a.labels.end())
          throw Error(where + ": " + label + " is listed twice");
        a.labels.push_back(label);
        a.overrides.push_back(std::move(settings));
      }
      g.axes.push_back(std::move(a));
    }
  }
  for (const auto& key : variant_keys)
    if (!keys.insert(key).second)
      throw Error(path + ": " + key + ": set by a variant and also swept on its own (a key is in one place)");
  if (const YAML::Node set = root["set"]; set && !set.IsNull()) {
    if (!set.IsMap()) throw Error(path + ": set: a map of key to value");
    for (const auto& kv : set) {
      const std::string key = kv.first.Scalar();
      take_key("set.", key);
      g.set.push_back(key + "=" + value_text(kv.second));
    }
  }
  for (const auto& kv : extra) {
    const size_t eq = kv.find('=');
    const std::string key = kv.substr(0, eq);
    if (eq == std::string::npos || key.empty()) throw Error("sweep: " + kv + ": settings on the command line are key=value");
    if (!known_key(schema, key)) throw Error("sweep: " + key + ": not a setting of erlvlm train (erlvlm train --help lists them)");
    const auto same = std::find_if(g.set.begin(), g.set.end(),
                                   [&](const std::string& o) { return canonical_key(key_of(o)) == canonical_key(key); });
    if (same != g.set.end())
      *same = kv;
    else if (!keys.insert(canonical_key(key)).second)
      throw Error("sweep: " + key + "=...: " + path + " sweeps " + key + " in grid:, so it cannot be fixed for every run");
    else
      g.set.push_back(kv);
  }
  return g;
}

std::vector<Run> expand(const Grid& grid) {
  std::vector<Run> runs;
  std::map<std::string, std::string> seen;  // name -> the point's text, for the collision message
  std::vector<size_t> at(grid.axes.size(), 0);
  for (const auto& preset : grid.presets) {
    std::fill(at.begin(), at.end(), 0);
    for (;;) {
      Run r;
      r.preset = preset;
      r.name = safe(fs::path(preset).stem().string());
      r.overrides = grid.set;
      std::string point = preset;
      for (size_t i = 0; i < grid.axes.size(); ++i) {
        const std::string kv = grid.axes[i].key + "=" + grid.axes[i].labels[at[i]];
        r.name += "__" + safe(kv);
        r.overrides.insert(r.overrides.end(), grid.axes[i].overrides[at[i]].begin(), grid.axes[i].overrides[at[i]].end());
        point += " " + kv;
      }
      if (r.name.size() > 200) throw Error(grid.file + ": the run name " + r.name.substr(0, 60) + "... is over 200 characters: shorten the values");
      if (auto [it, fresh] = seen.emplace(r.name, point); !fresh)
        throw Error(grid.file + ": two points get the run name " + r.name + " (" + it->second + "; " + point +
                    "): their values differ only in characters a folder name cannot hold");
      runs.push_back(std::move(r));
      size_t i = grid.axes.size();  // the last axis varies fastest
      while (i > 0 && ++at[i - 1] == grid.axes[i - 1].labels.size()) at[--i] = 0;
      if (i == 0) break;
    }
  }
  return runs;
}

void check_runs(const Grid& grid, std::vector<Run>& runs) {
  for (auto& r : runs) {
    try {
      r.num_train_steps = train::resolve_train_config({r.preset}, r.overrides).get_int("num_train_steps");
    } catch (const Error& e) {
      throw Error(grid.file + ": run " + r.name + ": " + e.what());
    }
  }
}

// ---- sweep.yaml

fs::path sweep_file_path(const fs::path& sweep_dir) { return sweep_dir / "sweep.yaml"; }

SweepFile read_sweep_file(const fs::path& sweep_dir) {
  const fs::path path = sweep_file_path(sweep_dir);
  if (!fs::exists(path)) throw Error(sweep_dir.string() + " is not a sweep directory (no sweep.yaml)");
  const YAML::Node root = load_yaml_file(path.string(), "sweep file");
  SweepFile f;
  try {
    f.grid = root["grid"] ? root["grid"].as<std::string>() : "";
    for (const auto& n : root["runs"]) {
      Run r;
      r.name = n["name"].as<std::string>();
      r.preset = n["preset"].as<std::string>();
      r.overrides = n["overrides"].as<std::vector<std::string>>();
      r.num_train_steps = n["num_train_steps"] ? n["num_train_steps"].as<int64_t>() : 0;
      if (r.name.empty() || r.name != safe(r.name) || r.name == "logs" || r.name == "slurm")
        throw Error(path.string() + ": run name " + r.name + " is not a plain folder name");
      f.runs.push_back(std::move(r));
    }
  } catch (const YAML::Exception& e) {
    throw Error(path.string() + ": not a sweep file erlvlm wrote (" + e.msg + ")");
  }
  return f;
}

SweepFile merge_sweep_file(const fs::path& sweep_dir, const std::string& grid_file, const std::vector<Run>& runs) {
  SweepFile merged;
  merged.grid = fs::absolute(grid_file).lexically_normal().string();
  if (!fs::exists(sweep_file_path(sweep_dir))) {
    merged.runs = runs;
    return merged;
  }
  merged.runs = read_sweep_file(sweep_dir).runs;
  for (const auto& r : runs) {
    auto old = std::find_if(merged.runs.begin(), merged.runs.end(), [&](const Run& o) { return o.name == r.name; });
    if (old == merged.runs.end()) {
      merged.runs.push_back(r);
      continue;
    }
    const std::string where = sweep_file_path(sweep_dir).string() + ": run " + r.name;
    if (old->preset != r.preset)
      throw Error(where + " was made from " + old->preset + ", the grid now names " + r.preset + ": use another --out");
    // Compare key by key: a key a resume may change takes the new value; any other must agree.
    std::map<std::string, std::string> was, now;
    for (const auto& o : old->overrides) was[canonical_key(key_of(o))] = o;
    for (const auto& o : r.overrides) now[canonical_key(key_of(o))] = o;
    std::set<std::string> keys;
    for (const auto& m : {&was, &now})
      for (const auto& kv : *m) keys.insert(kv.first);
    for (const auto& key : keys) {
      const std::string a = was.count(key) ? was[key] : "(unset)", b = now.count(key) ? now[key] : "(unset)";
      if (a != b && !train::resume_may_change(key))
        throw Error(where + " was made with " + a + ", the grid now asks " + b +
                    " (only schedule length, budget, evaluation and threads may change): use another --out");
    }
    *old = r;
  }
  return merged;
}

void write_sweep_file(const fs::path& sweep_dir, const SweepFile& file) {
  YAML::Emitter e;
  e << YAML::Comment("erlvlm sweep: the runs of this sweep (run folders beside this file; logs in logs/)");
  e << YAML::BeginMap << YAML::Key << "grid" << YAML::Value << file.grid << YAML::Key << "runs" << YAML::Value
    << YAML::BeginSeq;
  for (const auto& r : file.runs) {
    e << YAML::BeginMap << YAML::Key << "name" << YAML::Value << r.name << YAML::Key << "dir" << YAML::Value << r.name
      << YAML::Key << "preset" << YAML::Value << r.preset << YAML::Key << "overrides" << YAML::Value << YAML::Flow
      << r.overrides << YAML::Key << "num_train_steps" << YAML::Value << r.num_train_steps << YAML::EndMap;
  }
  e << YAML::EndSeq << YAML::EndMap;
  fs::create_directories(sweep_dir);
  write_file_atomic(sweep_file_path(sweep_dir).string(), std::string(e.c_str()) + "\n");
}

}  // namespace erlvlm::sweep
