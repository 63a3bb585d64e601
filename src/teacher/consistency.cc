#include "erlvlm/teacher/consistency.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/gnuplot.h"
#include "erlvlm/core/system.h"
#include "internal.h"

namespace fs = std::filesystem;

namespace erlvlm::teacher {

Trajectory load_recording(const std::string& dir, int episode, int stride) {
  std::string index = (fs::path(dir) / "index.jsonl").string();
  if (!fs::exists(index)) throw Error(index + ": not found (is " + dir + " a recording from `erlvlm env rollout --record`?)");
  std::istringstream in(read_regular_file(index, kMaxRatingsFileBytes, "recording index"));
  Trajectory t;
  std::string line;
  int line_no = 0, kept = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(line);
    } catch (const nlohmann::json::exception& e) {
      throw Error(index + ":" + std::to_string(line_no) + ": not JSON");
    }
    const std::string where = index + ":" + std::to_string(line_no) + ": ";
    try {
      if (j.value("episode", -1) != episode) continue;
      if (kept++ % std::max(1, stride) != 0) continue;
      if (!j.contains("frames") || !j["frames"].is_array() || j["frames"].empty() || !j["frames"].back().is_string())
        throw Error(where + "no \"frames\"");
      const std::string frame = j["frames"].back().get<std::string>();
      const std::string problem = relative_path_problem(frame);
      if (!problem.empty()) throw Error(where + "frame path " + problem + " (frames are relative to the recording)");
      t.frames.push_back(load_image((fs::path(dir) / frame).string()));
      t.success.push_back(j.value("success", false));
      t.progress.push_back(j.value("progress", 0.0));
      t.steps.push_back(j.value("step", static_cast<int>(t.steps.size())));
    } catch (const nlohmann::json::exception& e) {
      throw Error(where + "a field of the wrong type (" + e.what() + ")");
    }
  }
  if (t.frames.empty()) throw Error(index + ": no steps of episode " + std::to_string(episode));
  return t;
}

namespace {

// Mean and population sd of the numbers that are not NaN (NaN when there are none).
std::pair<double, double> mean_sd(const std::vector<double>& v) {
  double s = 0, s2 = 0;
  int k = 0;
  for (double a : v)
    if (!std::isnan(a)) s += a, s2 += a * a, ++k;
  if (!k) return {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
  const double m = s / k;
  return {m, std::sqrt(std::max(0.0, s2 / k - m * m))};
}

bool same_image(const Image& a, const Image& b) {
  return a.width == b.width && a.height == b.height && a.pixels == b.pixels;
}

}  // namespace

std::vector<double> run_weights(const std::vector<Image>& frames) {
  std::vector<double> w(frames.size());
  for (size_t i = 0; i < frames.size();) {
    size_t j = i + 1;
    while (j < frames.size() && same_image(frames[j], frames[i])) ++j;
    for (size_t k = i; k < j; ++k) w[k] = 1.0 / static_cast<double>(j - i);
    i = j;
  }
  return w;
}

std::vector<double> normalized_progress(const std::vector<double>& progress) {
  if (progress.empty()) return {};
  const double lo = progress.front(), hi = *std::max_element(progress.begin(), progress.end());
  std::vector<double> out;
  for (double p : progress) out.push_back(hi > lo ? std::clamp((p - lo) / (hi - lo), 0.0, 1.0) : 0.0);
  return out;
}

ConsistencyResult check_consistency(Teacher& teacher, const Trajectory& traj, int trials) {
  if (traj.frames.size() != traj.success.size())
    throw Error("consistency: need one success flag per frame");
  ConsistencyResult r;
  r.num_ratings = teacher.num_ratings();
  r.success = traj.success;
  r.steps = traj.steps;
  const std::vector<double> progress = normalized_progress(traj.progress);
  std::vector<Segment> segments(traj.frames.size());
  for (size_t i = 0; i < segments.size(); ++i) {
    segments[i].frames = {traj.frames[i]};
    segments[i].success = {traj.success[i]};
    if (i < progress.size()) segments[i].progress = {progress[i]};
  }
  const std::vector<double> weight = run_weights(traj.frames);
  const int top = r.num_ratings - 1;
  for (int t = 0; t < trials; ++t) {
    auto answers = teacher.rate(segments);
    std::vector<std::optional<int>> row;
    double counted = 0, correct = 0;
    int counted_steps = 0, correct_steps = 0;
    for (size_t i = 0; i < answers.size(); ++i) {
      if (!answers[i].ok()) {
        ++r.failures;
        row.emplace_back();
        continue;
      }
      int v = *answers[i].rating;
      row.push_back(v);
      if (v == 0 || v == top) {
        const bool right = (v == top) == static_cast<bool>(traj.success[i]);
        counted += weight[i], correct += right * weight[i];
        ++counted_steps, correct_steps += right;
      }
    }
    r.ratings.push_back(row);
    const double nan = std::numeric_limits<double>::quiet_NaN();
    r.accuracy.push_back(counted > 0 ? correct / counted : nan);
    r.step_accuracy.push_back(counted_steps ? static_cast<double>(correct_steps) / counted_steps : nan);
  }
  double sum = 0;
  for (size_t i = 0; i < segments.size(); ++i) {
    std::map<int, int> count;
    int answered = 0;
    for (const auto& row : r.ratings)
      if (row[i]) ++count[*row[i]], ++answered;
    int modal = 0;
    for (const auto& [v, c] : count) modal = std::max(modal, c);
    r.agreement.push_back(answered ? static_cast<double>(modal) / answered : 0.0);
    sum += r.agreement.back();
  }
  r.mean_agreement = segments.empty() ? 0 : sum / segments.size();
  std::tie(r.accuracy_mean, r.accuracy_std) = mean_sd(r.accuracy);
  std::tie(r.step_accuracy_mean, r.step_accuracy_std) = mean_sd(r.step_accuracy);
  return r;
}

double calibrate_noise(const Trajectory& traj, const Config& config, double target, int trials, int seeds) {
  if (!(target > 0 && target <= 1)) throw Error("calibrate: the target accuracy must be in (0, 1]");
  if (config.get_string("teacher.kind") != "synthetic") throw Error("calibrate: teacher.kind must be synthetic");
  // The error model sees an image only through its identity, so small stand-in images (one per
  // distinct frame) calibrate as the frames would, without hashing every pixel in every pass.
  Trajectory light = traj;
  std::vector<size_t> first_of(traj.frames.size());
  for (size_t i = 0; i < traj.frames.size(); ++i) {
    first_of[i] = i;
    for (size_t j = 0; j < i; ++j)
      if (first_of[j] == j && same_image(traj.frames[j], traj.frames[i])) {
        first_of[i] = j;
        break;
      }
    Image stand_in(4, 1);
    for (int b = 0; b < 8; ++b) stand_in.pixels[b] = static_cast<uint8_t>(first_of[i] >> (8 * b));
    light.frames[i] = stand_in;
  }
  auto accuracy_at = [&](double noise) {
    double sum = 0;
    int k = 0;
    for (int s = 0; s < seeds; ++s) {
      Config c = config;
      c.set("teacher.noise", format_number(noise), "calibration");
      c.set("teacher.seed", std::to_string(s), "calibration");
      auto t = make_teacher(c);
      const auto r = check_consistency(*t, light, trials);
      for (double a : r.accuracy)
        if (!std::isnan(a)) sum += a, ++k;
    }
    return k ? sum / k : 1.0;
  };
  double lo = 0, hi = 8;
  if (accuracy_at(hi) > target) return hi;  // not reachable: the most noise there is
  for (int i = 0; i < 30; ++i) {
    const double mid = 0.5 * (lo + hi);
    (accuracy_at(mid) > target ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

namespace {

nlohmann::json number_or_null(double v) { return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v); }

}  // namespace

void write_consistency_report(const ConsistencyResult& r, const std::vector<std::string>& labels,
                              const std::string& title, const std::string& out_dir) {
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw Error(out_dir + ": cannot create folder (" + ec.message() + ")");
  nlohmann::json j;
  j["title"] = title;
  j["labels"] = labels;
  j["steps"] = r.steps;
  j["success"] = r.success;
  j["mean_agreement"] = r.mean_agreement;
  j["agreement"] = r.agreement;
  j["accuracy_mean"] = number_or_null(r.accuracy_mean);
  j["accuracy_std"] = number_or_null(r.accuracy_std);
  nlohmann::json acc = nlohmann::json::array();
  for (double a : r.accuracy) acc.push_back(number_or_null(a));
  j["accuracy"] = acc;
  j["step_accuracy_mean"] = number_or_null(r.step_accuracy_mean);
  j["step_accuracy_std"] = number_or_null(r.step_accuracy_std);
  j["failures"] = r.failures;
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& row : r.ratings) {
    nlohmann::json jr = nlohmann::json::array();
    for (const auto& v : row) jr.push_back(v ? nlohmann::json(*v) : nlohmann::json(nullptr));
    rows.push_back(jr);
  }
  j["ratings"] = rows;
  write_file_atomic((fs::path(out_dir) / "consistency.json").string(), j.dump(1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");

  // Matrix: row 0 = success (top label or bottom label), rows 1.. = trials; NaN = failed.
  const int top = r.num_ratings - 1;
  std::ostringstream dat;
  auto emit_row = [&](const std::vector<std::optional<int>>& row) {
    for (size_t i = 0; i < row.size(); ++i) dat << (i ? " " : "") << (row[i] ? std::to_string(*row[i]) : "NaN");
    dat << "\n";
  };
  std::vector<std::optional<int>> succ;
  for (bool s : r.success) succ.emplace_back(s ? top : 0);
  emit_row(succ);
  for (const auto& row : r.ratings) emit_row(row);
  std::string dat_path = (fs::path(out_dir) / "consistency.dat").string();
  write_file_atomic(dat_path, dat.str());

  const int trials = static_cast<int>(r.ratings.size());
  const int steps = static_cast<int>(r.success.size());
  std::ostringstream gp;
  gp << "set terminal pngcairo size " << std::max(640, std::min(2400, steps * 8 + 200)) << ","
     << 120 + 28 * (trials + 1) << " font 'sans,10'\n"
     << "set output 'consistency.png'\n"
     << "set title " << gnuplot_text(title + "  (agreement " + std::to_string(r.mean_agreement).substr(0, 5) +
                                 ", accuracy " +
                                 (std::isnan(r.accuracy_mean) ? std::string("n/a")
                                                              : std::to_string(r.accuracy_mean).substr(0, 5)) + ")")
     << " noenhanced\n"
     << "set xlabel 'step'\nset yrange [" << trials << ".5:-0.5]\nset xrange [-0.5:" << steps - 0.5 << "]\n"
     << "set ytics (\"success\" 0";
  for (int t = 1; t <= trials; ++t) gp << ", \"trial " << t << "\" " << t;
  gp << ")\nset cbrange [-0.5:" << top + 0.5 << "]\nset cbtics (";
  for (int i = 0; i <= top; ++i) gp << (i ? ", " : "") << gnuplot_text(labels[i]) << " " << i;
  gp << ")\nset palette maxcolors " << top + 1 << "\nset palette defined (0 '#d7191c', "
     << (top > 1 ? "0.5 '#fdae61', " : "") << "1 '#1a9641')\n";
  if (!r.steps.empty()) {
    gp << "set xtics (";
    int every = std::max(1, steps / 10);
    for (int i = 0; i < steps; i += every) gp << (i ? ", " : "") << "\"" << r.steps[i] << "\" " << i;
    gp << ")\n";
  }
  gp << "unset key\nplot 'consistency.dat' matrix with image\n";
  write_file_atomic((fs::path(out_dir) / "consistency.gp").string(), gp.str());
  run_gnuplot(out_dir, "consistency.gp");
}

}  // namespace erlvlm::teacher
