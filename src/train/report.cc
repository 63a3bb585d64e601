// `erlvlm report`: pictures of runs, drawn by gnuplot from the runs' metrics.csv,
// expert_reward.csv and run.json. Data files and the gnuplot script stay next to the PNGs, so a
// figure can be restyled and redrawn.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <yaml-cpp/yaml.h>

#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/gnuplot.h"
#include "erlvlm/core/system.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {
namespace fs = std::filesystem;

namespace {

struct Table {
  std::vector<std::string> columns;
  std::vector<std::vector<double>> rows;
  int col(const std::string& name) const {
    auto it = std::find(columns.begin(), columns.end(), name);
    return it == columns.end() ? -1 : static_cast<int>(it - columns.begin());
  }
};

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream s(line);
  std::string cell;
  while (std::getline(s, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

Table read_csv(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read " + path.string());
  Table t;
  std::string line;
  if (!std::getline(in, line)) throw Error(path.string() + " is empty");
  t.columns = split(line);
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    auto cells = split(line);
    std::vector<double> row;
    for (const auto& c : cells) {
      if (c.empty()) {
        row.push_back(NAN);
        continue;
      }
      try {
        row.push_back(std::stod(c));
      } catch (const std::exception&) {
        throw Error(path.string() + ":" + std::to_string(n) + ": not a number: " + c);
      }
    }
    row.resize(t.columns.size(), NAN);
    t.rows.push_back(row);
  }
  return t;
}

std::string num(double v) {
  if (std::isnan(v)) return "NaN";
  std::ostringstream s;
  s << v;
  return s.str();
}

// A run's name as part of a file name: run directories may be named anything.
std::string file_stem(const std::string& name) {
  std::string out = name;
  for (auto& c : out)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.') c = '_';
  return out;
}

// run.json, checked for the fields the report reads; {} when the run has none.
nlohmann::json read_run_info(const fs::path& path) {
  if (!fs::exists(path)) return nlohmann::json::object();
  const nlohmann::json info = read_json_file(path.string());
  if (!info.is_object()) throw Error(path.string() + ": expected a JSON object");
  for (const char* key : {"task", "method"})
    if (info.contains(key) && !info[key].is_string()) throw Error(path.string() + ": \"" + key + "\" must be a string");
  if (info.contains("rating_labels")) {
    const auto& labels = info["rating_labels"];
    if (!labels.is_array() || !std::all_of(labels.begin(), labels.end(), [](const auto& l) { return l.is_string(); }))
      throw Error(path.string() + ": \"rating_labels\" must be a list of strings");
  }
  return info;
}

bool has_evaluation(const Table& metrics) {
  const int ec = metrics.col("eval_success");
  return ec >= 0 && std::any_of(metrics.rows.begin(), metrics.rows.end(), [ec](const auto& row) { return !std::isnan(row[ec]); });
}

// A sweep directory (erlvlm sweep: sweep.yaml beside its run directories) stands for its runs
// that have an evaluation so far; the others are named on stderr and left out.
std::vector<std::string> expand_sweeps(const std::vector<std::string>& dirs) {
  std::vector<std::string> out;
  for (const auto& d : dirs) {
    const fs::path record = fs::path(d) / "sweep.yaml";
    if (!fs::exists(record)) {
      out.push_back(d);
      continue;
    }
    std::vector<std::string> runs, waiting;
    try {
      for (const auto& run : load_yaml_file(record.string(), "sweep file")["runs"]) {
        const fs::path dir = fs::path(d) / run["dir"].as<std::string>();
        const bool drawn = fs::exists(dir / "metrics.csv") && has_evaluation(read_csv(dir / "metrics.csv"));
        (drawn ? runs : waiting).push_back(dir.string());
      }
    } catch (const YAML::Exception& e) {
      throw Error(record.string() + ": not a sweep file erlvlm wrote (" + e.msg + ")");
    }
    if (runs.empty()) throw Error(d + ": no run of this sweep has an evaluation yet: nothing to draw");
    if (!waiting.empty())
      std::fprintf(stderr, "report: %zu of the sweep's runs have no evaluation yet and are left out (erlvlm sweep status %s)\n",
                   waiting.size(), d.c_str());
    out.insert(out.end(), runs.begin(), runs.end());
  }
  return out;
}

}  // namespace

std::vector<std::string> write_report(const std::vector<std::string>& given_dirs, const std::string& out_dir) {
  if (given_dirs.empty()) throw Error("report: no run directories given");
  const std::vector<std::string> run_dirs = expand_sweeps(given_dirs);
  struct Run {
    std::string name, stem;  // stem: the name as it may appear in a file name
    fs::path dir;
    Table metrics;
    nlohmann::json info;
  };
  std::vector<Run> runs;
  for (const auto& d : run_dirs) {
    Run r;
    r.dir = d;
    r.name = fs::path(d).filename().string();
    if (r.name.empty()) r.name = fs::path(d).parent_path().filename().string();
    if (!fs::exists(r.dir / "metrics.csv")) throw Error(d + " holds no metrics.csv (not a run directory?)");
    r.metrics = read_csv(r.dir / "metrics.csv");
    if (r.metrics.col("step") < 0 || r.metrics.col("eval_success") < 0)
      throw Error((r.dir / "metrics.csv").string() + " lacks the step / eval_success columns");
    if (!has_evaluation(r.metrics)) throw Error((r.dir / "metrics.csv").string() + " has no evaluation yet: nothing to draw");
    r.info = read_run_info(r.dir / "run.json");
    r.stem = file_stem(r.name);
    for (const auto& earlier : runs)
      if (earlier.stem == r.stem) r.stem += "_" + std::to_string(runs.size());
    runs.push_back(std::move(r));
  }
  fs::create_directories(out_dir);
  fs::path out(out_dir);
  std::vector<std::string> files;
  std::string gp = "set terminal pngcairo size 900,560 noenhanced font 'DejaVu Sans,11'\nset datafile missing 'NaN'\n"
                   "set key outside right top\nset grid\n";

  // 1. Success rate over steps. Runs are grouped by task and method (run.json): each group
  // gets its mean and a +-1 sd band over its runs (seeds) at the steps they share; with a single
  // group every run is drawn and named, with several the runs are thin lines behind the means.
  // summary.csv holds the numbers per group.
  {
    auto group_of = [](const Run& r) {
      // A run may name its group (report_group): ablations of one method stay apart.
      if (r.info.contains("group") && r.info["group"].is_string() && !r.info["group"].get<std::string>().empty())
        return r.info["group"].get<std::string>();
      if (!r.info.contains("task") || !r.info.contains("method")) return r.name;
      return r.info["task"].get<std::string>() + " " + r.info["method"].get<std::string>();
    };
    std::vector<std::string> groups;
    std::map<std::string, std::vector<const Run*>> members;
    for (const auto& r : runs) {
      const std::string g = group_of(r);
      if (!members.count(g)) groups.push_back(g);
      members[g].push_back(&r);
    }
    std::string dat;
    for (const auto& r : runs) {
      int sc = r.metrics.col("step"), ec = r.metrics.col("eval_success");
      dat += "# " + r.name + "\n";
      for (const auto& row : r.metrics.rows) dat += num(row[sc]) + " " + num(row[ec]) + "\n";
      dat += "\n\n";
    }
    write_file_atomic((out / "success.dat").string(), dat);
    auto mean_sd = [](const std::vector<double>& v) {
      double mean = 0, sq = 0;
      for (double x : v) mean += x;
      mean /= v.size();
      for (double x : v) sq += (x - mean) * (x - mean);
      return std::make_pair(mean, v.size() > 1 ? std::sqrt(sq / (v.size() - 1)) : 0.0);
    };
    std::string summary =
        "group,runs,final_success_mean,final_success_sd,last3_success_mean,peak_mean_success,peak_step,"
        "first_step_mean_ge_0.8,success_auc_mean,queries_spent_mean\n";
    std::vector<std::string> bands;
    for (size_t gi = 0; gi < groups.size(); ++gi) {
      const auto& rs = members[groups[gi]];
      std::map<double, std::vector<double>> by_step;
      std::vector<double> finals, last3, areas, queries;
      for (const Run* r : rs) {
        int sc = r->metrics.col("step"), ec = r->metrics.col("eval_success"), qc = r->metrics.col("queries_spent");
        std::vector<double> evals, steps;
        for (const auto& row : r->metrics.rows)
          if (!std::isnan(row[ec])) by_step[row[sc]].push_back(row[ec]), evals.push_back(row[ec]), steps.push_back(row[sc]);
        if (evals.empty()) continue;
        finals.push_back(evals.back());
        // The area under the success curve over the evaluated steps, as a mean success rate.
        double area = 0;
        for (size_t i = 1; i < evals.size(); ++i) area += (steps[i] - steps[i - 1]) * (evals[i] + evals[i - 1]) / 2;
        areas.push_back(steps.size() > 1 && steps.back() > steps.front() ? area / (steps.back() - steps.front()) : evals[0]);
        if (qc >= 0 && !r->metrics.rows.empty() && !std::isnan(r->metrics.rows.back()[qc]))
          queries.push_back(r->metrics.rows.back()[qc]);
        std::vector<double> tail(evals.end() - std::min<size_t>(3, evals.size()), evals.end());
        last3.push_back(mean_sd(tail).first);
      }
      std::string band;
      double first_good = NAN, peak = NAN, peak_step = NAN;
      for (const auto& [step, v] : by_step) {
        if (v.size() != rs.size()) continue;
        auto [mean, sd] = mean_sd(v);
        if (std::isnan(first_good) && mean >= 0.8) first_good = step;
        if (std::isnan(peak) || mean > peak) peak = mean, peak_step = step;  // a run may learn, then lose it
        band += num(step) + " " + num(mean) + " " + num(std::max(0.0, mean - sd)) + " " + num(std::min(1.0, mean + sd)) + "\n";
      }
      const std::string band_file =
          groups.size() == 1 ? std::string("success_mean.dat") : "success_mean_" + std::to_string(gi) + ".dat";
      write_file_atomic((out / band_file).string(), band);
      bands.push_back(band_file);
      if (finals.empty()) continue;
      auto [fm, fsd] = mean_sd(finals);
      std::string name = groups[gi];  // summary.csv is CSV: a comma in a name would add a column
      for (auto& c : name) if (c == ',') c = ';';
      summary += name + "," + std::to_string(rs.size()) + "," + num(fm) + "," + num(fsd) + "," +
                 num(mean_sd(last3).first) + "," + num(peak) + "," + num(peak_step) + "," +
                 (std::isnan(first_good) ? std::string("") : num(first_good)) + "," + num(mean_sd(areas).first) + "," +
                 (queries.empty() ? std::string("") : num(mean_sd(queries).first)) + "\n";
    }
    write_file_atomic((out / "summary.csv").string(), summary);
    files.push_back((out / "summary.csv").string());
    const bool grouped = groups.size() > 1;
    const bool builtin_scene = std::any_of(runs.begin(), runs.end(), [](const Run& r) {
      return r.info.contains("scene") && r.info["scene"].is_string() && r.info["scene"].get<std::string>().rfind("builtin", 0) == 0;
    });
    gp += std::string("set output 'success_rate.png'\n") +
          (builtin_scene ? "set title 'Evaluation success rate (deterministic policy; builtin scenes, not the paper''s)'\n"
                         : "set title 'Evaluation success rate (deterministic policy)'\n") +
          std::string("set xlabel 'env steps'\n"
                      "set ylabel 'success rate'\nset yrange [-0.02:1.02]\n") + (grouped ? "set key below\n" : "") + "plot ";
    std::vector<std::string> parts;
    for (size_t gi = 0; gi < groups.size(); ++gi) {
      if (members[groups[gi]].size() < 2 && !grouped) continue;
      const std::string colour = " lc " + std::to_string(gi + 1);
      const std::string title = grouped ? groups[gi] : std::string("mean");
      parts.push_back(gnuplot_text(bands[gi]) + " using 1:3:4 with filledcurves fillstyle transparent solid 0.15" +
                      (grouped ? colour : std::string(" lc rgb 'gray40'")) + " notitle");
      parts.push_back(gnuplot_text(bands[gi]) + " using 1:2 with lines lw 3" +
                      (grouped ? colour : std::string(" lc rgb 'black'")) + " title " + gnuplot_text(title + " (mean +- sd)"));
    }
    for (size_t i = 0; i < runs.size(); ++i) {
      std::string style = " index " + std::to_string(i) + " using 1:2 with ";
      if (grouped) {
        const size_t gi = std::find(groups.begin(), groups.end(), group_of(runs[i])) - groups.begin();
        parts.push_back("'success.dat'" + style + "lines lw 1 dt 3 lc " + std::to_string(gi + 1) + " notitle");
      } else {
        parts.push_back("'success.dat'" + style + "linespoints title " + gnuplot_text(runs[i].name));
      }
    }
    for (size_t i = 0; i < parts.size(); ++i) gp += parts[i] + (i + 1 < parts.size() ? ", " : "\n");
    gp += std::string("set yrange [*:*]\n") + (grouped ? "set key outside right top\n" : "");
    files.push_back((out / "success_rate.png").string());
  }

  // 2. Rating distribution over time, one picture per run.
  for (const auto& r : runs) {
    std::vector<int> cols;
    std::vector<std::string> names;
    std::vector<std::string> labels;
    if (r.info.contains("rating_labels")) labels = r.info["rating_labels"].get<std::vector<std::string>>();
    for (size_t c = 0; c < r.metrics.columns.size(); ++c) {
      const auto& name = r.metrics.columns[c];
      if (name.rfind("rated_", 0) == 0) {
        size_t k = std::stoul(name.substr(6));
        cols.push_back(static_cast<int>(c));
        names.push_back(k < labels.size() ? labels[k] : name);
      } else if (name.rfind("pref_", 0) == 0) {
        cols.push_back(static_cast<int>(c));
        names.push_back(name);
      }
    }
    if (cols.empty()) continue;
    const std::string dat = "ratings_" + r.stem + ".dat";
    std::string text;
    int sc = r.metrics.col("step");
    for (const auto& row : r.metrics.rows) {
      text += num(row[sc]);
      for (int c : cols) text += " " + num(row[c]);
      text += "\n";
    }
    write_file_atomic((out / dat).string(), text);
    const std::string png = "ratings_" + r.stem + ".png";
    gp += "set output " + gnuplot_text(png) + "\nset title " + gnuplot_text("Ratings received so far by class: " + r.name) +
          "\nset xlabel 'env steps'\nset ylabel 'rated segments'\nplot ";
    for (size_t i = 0; i < cols.size(); ++i)
      gp += gnuplot_text(dat) + " using 1:" + std::to_string(i + 2) + " with linespoints lw 2 title " + gnuplot_text(names[i]) +
            (i + 1 < cols.size() ? ", " : "\n");
    files.push_back((out / png).string());
  }

  // 3. Learned reward along an expert trajectory against ground-truth progress (paper fig. 15).
  std::vector<std::pair<std::string, std::string>> curves;  // run name, data file
  for (const auto& r : runs) {
    fs::path csv = r.dir / "expert_reward.csv";
    if (!fs::exists(csv)) continue;
    Table t = read_csv(csv);
    int lc = t.col("learned_reward"), pc = t.col("progress"), tc = t.col("t");
    if (lc < 0 || pc < 0 || tc < 0) continue;
    double lo = INFINITY, hi = -INFINITY;
    for (const auto& row : t.rows)
      if (!std::isnan(row[lc])) lo = std::min(lo, row[lc]), hi = std::max(hi, row[lc]);
    if (!(hi >= lo)) continue;  // env-reward run: no learned reward
    std::string text;
    for (const auto& row : t.rows)
      text += num(row[tc]) + " " + num(row[pc]) + " " + num(hi > lo ? (row[lc] - lo) / (hi - lo) : 0.0) + "\n";
    const std::string dat = "expert_" + r.stem + ".dat";
    write_file_atomic((out / dat).string(), text);
    curves.emplace_back(r.name, dat);
  }
  if (!curves.empty()) {
    gp += std::string("set output 'expert_reward.png'\n"
                      "set title 'Learned reward (min-max normalised) along an expert episode'\n"
                      "set xlabel 'expert step'\nset ylabel 'normalised value'\nset yrange [-0.02:1.02]\nplot ") +
          gnuplot_text(curves[0].second) + " using 1:2 with lines lw 3 lc rgb 'black' title 'ground-truth progress'";
    for (const auto& [name, dat] : curves)
      gp += ", " + gnuplot_text(dat) + " using 1:3 with lines lw 2 title " + gnuplot_text("learned reward: " + name);
    gp += "\n";
    files.push_back((out / "expert_reward.png").string());
  }

  write_file_atomic((out / "report.gp").string(), gp);
  run_gnuplot(out.string(), "report.gp");
  return files;
}

}  // namespace erlvlm::train
