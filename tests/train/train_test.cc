// The online loop end to end on tiny settings: every method, determinism, kill-and-resume
// against a local OpenAI-compatible server (counting requests), bad input, the report.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <map>
#include <cmath>
#include <cstdio>
#include <thread>

#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <set>
#include <sstream>

#include "../teacher/fake_vlm.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {
namespace {
namespace fs = std::filesystem;
using teacher::testing::FakeVlm;
using teacher::testing::Recorded;

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(ERLVLM_BINARY_DIR) / "test_train_runs" / name;
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p;
}

// Tiny: 48 px, 50-step episodes, 300 steps, small nets, a budget of 24 queries.
std::vector<std::string> tiny(std::vector<std::string> extra = {}) {
  std::vector<std::string> o = {"task=sweep-into", "task_description=place the green cube so that it lies on the square hole",
                                "image_size=48", "max_episode_steps=50", "num_train_steps=300",
                                "num_seed_steps=60", "num_unsup_steps=60", "num_interact=60", "reward_batch=10",
                                "max_feedback=24", "eval_frequency=100", "num_eval_episodes=1",
                                "save_interval=100", "reset_update=5", "sac.hidden=32", "sac.layers=2",
                                "sac.batch_size=32", "ensemble_size=2", "reward_train_batch=16", "epochs=2",
                                "teacher.thresholds=[0.2, 0.6]", "seed=3", "threads=1", "progress=false"};
  for (auto& e : extra) o.push_back(std::move(e));
  return o;
}

std::vector<std::string> lines_of(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> out;
  std::string l;
  while (std::getline(in, l)) out.push_back(l);
  return out;
}

// A CSV line's cells, an empty last one included ("a,b," has three).
std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string c;
  while (std::getline(ss, c, ',')) out.push_back(c);
  if (!s.empty() && s.back() == ',') out.emplace_back();
  return out;
}

// A CSV cell by column name: line `row` of `rows` (0 is the header); "missing" without the column.
std::string cell_of(const std::vector<std::string>& rows, size_t row, const std::string& name) {
  const auto header = split(rows.at(0));
  const auto cells = split(rows.at(row) + ",");  // a trailing empty cell survives the split
  const size_t at = std::find(header.begin(), header.end(), name) - header.begin();
  return at < header.size() && at < cells.size() ? cells[at] : "missing";
}

// metrics.csv (or sessions.csv) without the wall-clock columns (wall_s, steps_per_s and the
// phase seconds).
std::vector<std::string> metrics_without_time(const fs::path& dir, const std::string& file = "metrics.csv") {
  std::vector<std::string> out;
  std::vector<bool> is_time;
  for (auto& l : lines_of(dir / file)) {
    auto cells = split(l);
    if (is_time.empty())
      for (auto& name : cells) is_time.push_back(name == "steps_per_s" || name.size() > 2 && name.substr(name.size() - 2) == "_s");
    std::string joined;
    for (size_t c = 0; c < cells.size(); ++c)
      if (c >= is_time.size() || !is_time[c]) joined += cells[c] + ",";
    out.push_back(joined);
  }
  return out;
}

// ratings.jsonl lines without the "text" (which holds nothing run-specific) are compared whole.
TrainResult train(const fs::path& dir, const std::vector<std::string>& overrides, bool resume = false,
                  int64_t stop_after = 0) {
  TrainOptions o;
  o.run_dir = dir.string();
  o.resume = resume;
  o.show_progress = false;
  o.stop_after_step = stop_after;
  return run_training(resolve_train_config({}, overrides), o);
}

class EndToEnd : public ::testing::TestWithParam<std::string> {};

TEST_P(EndToEnd, WritesEveryFileAndConsistentMetrics) {
  const std::string method = GetParam();
  fs::path dir = scratch("e2e-" + method);
  auto r = train(dir, tiny({"method=" + method}));
  EXPECT_EQ(r.steps, 300);
  for (const char* f : {"config.yaml", "metrics.csv", "run.json", "dataset.yaml", "ratings.jsonl",
                        "checkpoints/latest/state.json", "checkpoints/latest/state.pt", "expert_reward.csv"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  auto rows = lines_of(dir / "metrics.csv");
  ASSERT_EQ(rows.size(), 4u);  // header + steps 100, 200, 300
  auto header = split(rows[0]);
  auto last = split(rows.back());
  auto col = [&](const std::string& name) {
    auto it = std::find(header.begin(), header.end(), name);
    EXPECT_NE(it, header.end()) << name;
    return last[it - header.begin()];
  };
  EXPECT_EQ(col("step"), "300");
  EXPECT_EQ(nlohmann::json::parse(read_file((dir / "run.json").string()))["scene"], "builtin (not the paper's scene)");
  const fs::path report = dir / "report";
  write_report({dir.string()}, report.string());
  EXPECT_NE(read_file((report / "report.gp").string()).find("builtin scenes, not the paper"), std::string::npos);
  const long queries = std::stol(col("queries_spent"));
  const long ratings = std::stol(col("ratings"));
  EXPECT_LE(queries, 24);
  if (method == "env-reward" || method == "none") {
    EXPECT_EQ(queries, 0);
    EXPECT_EQ(ratings, 0);
    EXPECT_FALSE(fs::exists(dir / "sessions.csv"));
    return;
  }
  EXPECT_EQ(queries, 24);  // sessions at 120, 180, 240 (10 + 10 + 4), then the budget is spent
  EXPECT_EQ(col("sessions"), "3");
  // rl-vlm-f: a fit needs one sure preference (random early steps often tie: unsure).
  if (method != "rl-vlm-f" || col("pref_unsure") != col("ratings")) EXPECT_FALSE(col("reward_acc").empty());
  EXPECT_EQ(col("teacher_acc"), method == "rl-vlm-f" ? col("teacher_acc") : "1");
  if (!col("reward_acc").empty()) {
    const long passes = std::stol(col("fit_passes"));
    EXPECT_GE(passes, 1);
    EXPECT_LE(passes, 10);  // epochs
  }
  // Where the wall time went: each phase ran, and together they fit in the run's wall time.
  double phases = 0;
  for (const char* p : {"session_s", "fit_s", "relabel_s", "eval_s"}) {
    EXPECT_GT(std::stod(col(p)), 0.0) << p;
    phases += std::stod(col(p));
  }
  EXPECT_LT(phases, std::stod(col("wall_s")));
  // sessions.csv: a row per feedback round, with its dataset, fit and relabelling; the rounds'
  // seconds add up to the run's.
  auto session_rows = lines_of(dir / "sessions.csv");
  ASSERT_EQ(session_rows.size(), 4u);
  auto session_header = split(session_rows[0]);
  double fit_s = 0, relabel_s = 0;
  const std::vector<std::string> steps = {"120", "180", "240"}, counts = {"10", "20", "24"};
  for (size_t i = 1; i < session_rows.size(); ++i) {
    auto cells = split(session_rows[i]);
    ASSERT_EQ(cells.size() + (session_rows[i].back() == ',' ? 1 : 0), session_header.size()) << session_rows[i];
    auto cell = [&](const std::string& name) {
      return cells[std::find(session_header.begin(), session_header.end(), name) - session_header.begin()];
    };
    EXPECT_EQ(cell("step"), steps[i - 1]);
    if (method != "rl-vlm-f") EXPECT_EQ(cell("ratings"), counts[i - 1]);
    EXPECT_EQ(cell("relabel_frames"), cell("step"));  // the whole buffer: one transition a step so far
    fit_s += std::stod(cell("fit_s"));
    relabel_s += std::stod(cell("relabel_s"));
    if (method != "rl-vlm-f") EXPECT_GE(std::stol(cell("fit_passes")), 1);
    // Only unsure preferences so far: nothing to fit, and the row says so.
    if (method == "rl-vlm-f" && col("pref_unsure") == col("ratings")) EXPECT_EQ(cell("fit_passes"), "0");
  }
  EXPECT_NEAR(fit_s, std::stod(col("fit_s")), 1e-3 * std::stod(col("fit_s")) + 1e-4);
  EXPECT_NEAR(relabel_s, std::stod(col("relabel_s")), 1e-3 * std::stod(col("relabel_s")) + 1e-4);
  long sum = 0;
  for (size_t i = 0; i < header.size(); ++i)
    if (header[i].rfind("rated_", 0) == 0 || header[i].rfind("pref_", 0) == 0) sum += std::stol(last[i]);
  EXPECT_EQ(sum, ratings);
  EXPECT_EQ(ratings + std::stol(col("queries_failed")), queries);
  if (method == "rl-vlm-f") {
    EXPECT_EQ(static_cast<long>(lines_of(dir / "preferences.jsonl").size()), ratings);
  } else {
    EXPECT_EQ(static_cast<long>(lines_of(dir / "ratings.jsonl").size()), ratings);
    // The run's ratings are a rating dataset `erlvlm reward fit --data` reads.
    auto data = reward::load_rating_dataset(dir.string(), false);
    EXPECT_EQ(static_cast<long>(data.entries.size()), ratings);
    auto frames = reward::load_frames(data, 48, 1);
    EXPECT_EQ(frames.size(0), ratings);
  }
  if (method == "erl-vlm") {
    auto files = write_report({dir.string()}, (dir / "report").string());
    for (const auto& f : files)
      if (fs::path(f).extension() == ".png") EXPECT_GT(fs::file_size(f), 1000u) << f;
    EXPECT_EQ(files.size(), 4u);  // summary.csv; success rate, ratings, expert reward
    auto ev = evaluate_run(dir.string(), EvalOptions{1, (dir / "frames").string(), false});
    EXPECT_EQ(ev.checkpoint_step, 300);
    EXPECT_TRUE(fs::exists(dir / "frames" / "episode_000" / "frame_0049.png"));
  }
}

// Runs of two methods, two seeds each: the report groups them by task and method (run.json) and
// summarises each group's evaluations.
TEST(Report, GroupsRunsByTaskAndMethod) {
  fs::path root = scratch("report-groups");
  auto fake_run = [&](const std::string& name, const std::string& method, const std::vector<double>& success,
                      const std::string& group = "") {
    fs::create_directories(root / name);
    std::string csv = "step,eval_success,queries_spent\n";
    for (size_t i = 0; i < success.size(); ++i)
      csv += std::to_string((i + 1) * 1000) + "," + std::to_string(success[i]) + "," + std::to_string((i + 1) * 10) + "\n";
    write_file_atomic((root / name / "metrics.csv").string(), csv);
    write_file_atomic((root / name / "run.json").string(), "{\"task\": \"soccer\", \"method\": \"" + method +
                                                               "\", \"group\": \"" + group + "\"}\n");
    return (root / name).string();
  };
  // c1 is an ablation of erl-vlm (report_group): a group of its own.
  auto files = write_report({fake_run("a1", "erl-vlm", {0.0, 0.6, 1.0, 1.0}), fake_run("a2", "erl-vlm", {0.2, 1.0, 1.0, 0.6}),
                             fake_run("b1", "rbrl", {0.0, 0.0, 0.2, 0.4}), fake_run("b2", "rbrl", {0.0, 0.2, 0.2, 0.0}),
                             fake_run("c1", "erl-vlm", {0.0, 0.0, 0.0, 1.0}, "soccer erl-vlm ce")},
                            (root / "report").string());
  EXPECT_TRUE(fs::exists(root / "report" / "success_rate.png"));
  // These runs name no scene; a run on the builtin scenes says it is not the paper's.
  EXPECT_EQ(read_file((root / "report" / "report.gp").string()).find("not the paper"), std::string::npos);
  auto summary = lines_of(root / "report" / "summary.csv");
  ASSERT_EQ(summary.size(), 4u);
  // erl-vlm: finals 1.0 and 0.6 (mean 0.8, sd 0.283); last three 0.867 and 0.867; the mean
  // curve (0.1, 0.8, 1.0, 0.8) peaks at 1.0 at step 3000 and first reaches 0.8 at step 2000.
  // rbrl's mean curve (0, 0.1, 0.2, 0.2) peaks at 0.2 (step 3000) and never reaches 0.8.
  auto a = split(summary[1]);
  EXPECT_EQ(a[0], "soccer erl-vlm");
  EXPECT_EQ(a[1], "2");
  EXPECT_NEAR(std::stod(a[2]), 0.8, 1e-9);
  EXPECT_NEAR(std::stod(a[3]), 0.282843, 1e-5);
  EXPECT_NEAR(std::stod(a[4]), 0.866667, 1e-5);
  EXPECT_NEAR(std::stod(a[5]), 1.0, 1e-9);
  EXPECT_EQ(a[6], "3000");
  EXPECT_EQ(a[7], "2000");
  // The area under each curve as a mean success rate (trapezoids): 2.1 / 3 and 2.4 / 3; the
  // queries spent at each run's end.
  EXPECT_NEAR(std::stod(a[8]), 0.75, 1e-5);
  EXPECT_EQ(a[9], "40");
  auto b = split(summary[2]);
  EXPECT_EQ(b[0], "soccer rbrl");
  EXPECT_NEAR(std::stod(b[2]), 0.2, 1e-9);
  EXPECT_NEAR(std::stod(b[5]), 0.2, 1e-9);
  EXPECT_EQ(b[6], "3000");
  EXPECT_EQ(b[7], "");  // no step reached 0.8
  EXPECT_NEAR(std::stod(b[8]), 0.4 / 3, 1e-5);
  auto c = split(summary[3]);
  EXPECT_EQ(c[0], "soccer erl-vlm ce");
  EXPECT_EQ(c[1], "1");
}

INSTANTIATE_TEST_SUITE_P(Methods, EndToEnd, ::testing::Values("erl-vlm", "rbrl", "rl-vlm-f", "env-reward", "none"),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (auto& c : n)
                             if (c == '-') c = '_';
                           return n;
                         });

// The live line shows the answers per class, so that a run whose teacher rates everything
// alike (nothing for the reward to learn) is seen at once; its last line has the final counts,
// in class order (a noisy teacher, so that every class has some).
TEST(Train, ProgressLineShowsTheRatingsPerClass) {
  fs::path dir = scratch("progress-line");
  TrainOptions o;
  o.run_dir = dir.string();
  o.show_progress = true;
  ::testing::internal::CaptureStderr();
  run_training(resolve_train_config({}, tiny({"progress=true", "teacher.accuracy=0.4"})), o);
  const std::string err = ::testing::internal::GetCapturedStderr();
  const auto at = err.rfind("train 300/300");
  ASSERT_NE(at, std::string::npos) << err;
  const std::string last = err.substr(at, err.find('\n', at) - at);
  const auto counts = last.find("ratings 24 (");
  ASSERT_NE(counts, std::string::npos) << last;
  long long shown[3] = {-1, -1, -1};
  ASSERT_EQ(std::sscanf(last.c_str() + counts, "ratings 24 (%lld/%lld/%lld)", &shown[0], &shown[1], &shown[2]), 3)
      << last;
  auto rows = lines_of(dir / "metrics.csv");
  auto header = split(rows[0]), cells = split(rows.back());
  for (int c = 0; c < 3; ++c) {
    const auto it = std::find(header.begin(), header.end(), "rated_" + std::to_string(c));
    ASSERT_NE(it, header.end());
    EXPECT_EQ(shown[c], std::stoll(cells[it - header.begin()])) << last;
    EXPECT_GT(shown[c], 0) << last;
  }
}

TEST(Train, SameSeedAndConfigGiveTheSameMetrics) {
  fs::path a = scratch("det-a"), b = scratch("det-b");
  auto o = tiny({"teacher.accuracy=0.7", "segment=2"});
  train(a, o);
  train(b, o);
  EXPECT_EQ(metrics_without_time(a), metrics_without_time(b));
  EXPECT_EQ(lines_of(a / "ratings.jsonl"), lines_of(b / "ratings.jsonl"));
  fs::path c = scratch("det-c");
  auto o2 = o;
  o2.push_back("seed=4");
  train(c, o2);
  EXPECT_NE(lines_of(a / "ratings.jsonl"), lines_of(c / "ratings.jsonl"));
}

// Each method's reward objective: rl-vlm-f's preference model is Bradley-Terry with
// cross-entropy (as RbRL's ratings), ERL-VLM's MAE is the default; an explicit key still wins.
TEST(Train, MethodsPickTheirLossUnlessTheKeyIsGiven) {
  EXPECT_EQ(resolve_train_config({}, {"method=rl-vlm-f"}).get_string("reward_loss"), "ce");
  EXPECT_EQ(resolve_train_config({}, {"method=rbrl"}).get_string("reward_loss"), "ce");
  EXPECT_EQ(resolve_train_config({}, {"method=erl-vlm"}).get_string("reward_loss"), "mae");
  EXPECT_EQ(resolve_train_config({}, {"method=rl-vlm-f", "reward_loss=mae"}).get_string("reward_loss"), "mae");
}

// Compressed frames are lossless: the same ratings and metrics as raw frames, also after a kill
// and resume (which re-renders the compressed frames from the stored simulator states).
TEST(Train, CompressedFramesGiveTheSameRunAndSurviveResume) {
  fs::path raw = scratch("frames-raw"), packed = scratch("frames-packed"), resumed = scratch("frames-resumed");
  train(raw, tiny({}));
  train(packed, tiny({"compress_frames=true"}));
  EXPECT_EQ(metrics_without_time(packed), metrics_without_time(raw));
  EXPECT_EQ(lines_of(packed / "ratings.jsonl"), lines_of(raw / "ratings.jsonl"));
  train(resumed, tiny({"compress_frames=true"}), false, 250);  // checkpoint at step 200
  train(resumed, tiny({"compress_frames=true"}), true);
  EXPECT_EQ(metrics_without_time(resumed), metrics_without_time(raw));
  EXPECT_EQ(lines_of(resumed / "ratings.jsonl"), lines_of(raw / "ratings.jsonl"));
}

// The teacher is shown frames re-rendered at full quality (shadows, lighting) while the reward
// net fits the run's own fast frames: the same ratings (the synthetic teacher reads the state)
// and the same run, but other pictures in images/.
TEST(Train, TeacherFramesAtFullQualityLeaveTheRewardNetsFramesAlone) {
  fs::path fast = scratch("teacher-fast"), full = scratch("teacher-full");
  train(fast, tiny({}));
  train(full, tiny({"teacher_render_quality=full"}));
  EXPECT_EQ(metrics_without_time(full), metrics_without_time(fast));
  EXPECT_EQ(lines_of(full / "ratings.jsonl"), lines_of(fast / "ratings.jsonl"));
  const Image a = load_image((fast / "images/000000_00.png").string());
  const Image b = load_image((full / "images/000000_00.png").string());
  ASSERT_EQ(a.pixels.size(), b.pixels.size());
  int64_t differ = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) differ += std::abs(int(a.pixels[i]) - int(b.pixels[i])) > 16;
  EXPECT_GT(differ, static_cast<int64_t>(a.pixels.size() / 20)) << "full quality should change the picture";
}

// reward_infer_precision=bf16 is in effect (the learned rewards differ from fp32's) and a killed
// run resumes with it: the same metrics as an uninterrupted bf16 run.
TEST(Train, Bf16InferenceRunResumesToTheSameMetrics) {
  if (!cpu_has_native_bf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  fs::path f32 = scratch("bf16-off"), straight = scratch("bf16-straight"), resumed = scratch("bf16-resumed");
  const auto bf16 = tiny({"reward_infer_precision=bf16"});
  train(f32, tiny({}));
  train(straight, bf16);
  EXPECT_NE(metrics_without_time(straight), metrics_without_time(f32));
  train(resumed, bf16, false, 250);  // checkpoint at step 200
  train(resumed, bf16, true);
  EXPECT_EQ(metrics_without_time(resumed), metrics_without_time(straight));
  EXPECT_EQ(lines_of(resumed / "ratings.jsonl"), lines_of(straight / "ratings.jsonl"));
}

// reward_infer_precision=auto (the paper presets) is bf16 where the CPU has AVX512-BF16 and
// fp32 elsewhere, so the presets run on either; config.yaml records which, and the run is the
// one asked for by that name. A run moves to a CPU of the other kind: resumed with the
// precision named, it goes on (only this precision-changing key of the model's may change).
TEST(Train, AutoPrecisionIsThisCpusAndRecorded) {
  const std::string here = cpu_has_native_bf16() ? "bf16" : "fp32";
  fs::path automatic = scratch("precision-auto"), named = scratch("precision-named"), moved = scratch("precision-moved");
  train(automatic, tiny({"reward_infer_precision=auto"}));
  train(named, tiny({"reward_infer_precision=" + here}));
  EXPECT_EQ(resolve_train_config({(automatic / "config.yaml").string()}, {}).get_string("reward_infer_precision"), here);
  EXPECT_EQ(metrics_without_time(automatic), metrics_without_time(named));
  train(moved, tiny({"reward_infer_precision=auto"}), false, 250);  // checkpoint at step 200
  auto r = train(moved, tiny({"reward_infer_precision=fp32"}), true);
  EXPECT_EQ(r.steps, 300);
  EXPECT_EQ(resolve_train_config({(moved / "config.yaml").string()}, {}).get_string("reward_infer_precision"), "fp32");
}

// A run made with bf16 inference (on an AVX512-BF16 CPU) evaluates on any CPU: where this one
// lacks it, in fp32, with the same episodes and a learned return within bf16's rounding.
TEST(Train, EvalOfABf16RunWorksOnEveryCpu) {
  fs::path dir = scratch("eval-bf16-run");
  train(dir, tiny({"reward_infer_precision=fp32"}));
  const auto f32 = evaluate_run(dir.string(), EvalOptions{2, "", false});
  EXPECT_EQ(f32.reward_precision, "fp32");
  const auto config = dir / "config.yaml";
  std::string yaml = read_file(config.string());
  const std::string from = "reward_infer_precision: fp32";
  ASSERT_NE(yaml.find(from), std::string::npos);
  yaml.replace(yaml.find(from), from.size(), "reward_infer_precision: bf16");
  write_file_atomic(config.string(), yaml);
  const auto bf16 = evaluate_run(dir.string(), EvalOptions{2, "", false});
  EXPECT_EQ(bf16.run_reward_precision, "bf16");
  EXPECT_EQ(bf16.reward_precision, cpu_has_native_bf16() ? "bf16" : "fp32");
  EXPECT_EQ(bf16.success_rate, f32.success_rate);
  EXPECT_EQ(bf16.mean_true_return, f32.mean_true_return);
  EXPECT_NEAR(bf16.mean_learned_return, f32.mean_learned_return, 3e-3 * 50 * 2);  // 50-step episodes
  EXPECT_EQ(read_file(config.string()), yaml);  // the run itself unchanged
}

// eval_learned_return=false skips the evaluation's renders: the same run, with an empty
// eval_return_learned column.
TEST(Train, EvalWithoutLearnedReturnChangesNothingElse) {
  fs::path with = scratch("eval-learned"), without = scratch("eval-no-learned");
  train(with, tiny({}));
  train(without, tiny({"eval_learned_return=false"}));
  auto a = metrics_without_time(with), b = metrics_without_time(without);
  ASSERT_EQ(a.size(), b.size());
  const auto header = split(a[0]);
  const size_t col = std::find(header.begin(), header.end(), "eval_return_learned") - header.begin();
  ASSERT_LT(col, header.size());
  for (size_t i = 1; i < a.size(); ++i) {
    auto ra = split(a[i]), rb = split(b[i]);
    EXPECT_FALSE(ra[col].empty());
    EXPECT_TRUE(rb[col].empty()) << b[i];
    ra[col] = rb[col] = "";
    EXPECT_EQ(ra, rb);
  }
}

// From ERL-VLM's fixed start the deterministic policy runs the same episode every time, so an
// evaluation of 3 episodes gives what one gives (the quick presets evaluate one), and evaluating
// draws on no stream of the training run. From random starts the episodes differ.
TEST(Train, FixedStartEvaluationEpisodesAreOneEpisodeRepeated) {
  fs::path one = scratch("eval-one"), three = scratch("eval-three");
  train(one, tiny({"num_eval_episodes=1"}));
  train(three, tiny({"num_eval_episodes=3"}));
  EXPECT_EQ(metrics_without_time(one), metrics_without_time(three));
  fs::path random_one = scratch("eval-random-one"), random_three = scratch("eval-random-three");
  train(random_one, tiny({"init=random", "num_eval_episodes=1"}));
  train(random_three, tiny({"init=random", "num_eval_episodes=3"}));
  const auto a = metrics_without_time(random_one), b = metrics_without_time(random_three);
  ASSERT_EQ(a.size(), b.size());
  const auto header = split(a[0]);
  const size_t col = std::find(header.begin(), header.end(), "eval_return_true") - header.begin();
  ASSERT_LT(col, header.size());
  EXPECT_NE(split(a.back())[col], split(b.back())[col]);
}

// A local OpenAI-compatible VLM whose answers depend only on the request's content, so an
// uninterrupted run and a killed-and-resumed one hear the same answers.
FakeVlm::Handler content_answers() {
  return [](const Recorded& r, int) {
    static const char* labels[] = {"Bad", "Average", "Good"};
    size_t h = std::hash<std::string>{}(r.body.dump());
    if (r.has_image) return teacher::testing::openai_text(std::string("The cube looks ") + labels[h % 3] + ".");
    return teacher::testing::openai_text(labels[h % 3]);
  };
}

std::vector<std::string> vlm(const std::string& url) {
  setenv("ERLVLM_TRAIN_TEST_KEY", "sk-train-test", 1);
  return tiny({"teacher=openai", "teacher.base_url=" + url, "teacher.model=test-vlm",
               "teacher.api_key_env=ERLVLM_TRAIN_TEST_KEY", "teacher.concurrency=1", "teacher.timeout_s=5", "reward_normalize=true"});
}

TEST(Train, KilledRunResumesWithoutAskingAgain) {
  fs::path whole = scratch("resume-whole"), killed = scratch("resume-killed");
  int whole_requests;
  {
    FakeVlm server(content_answers());
    train(whole, vlm(server.url()));
    whole_requests = server.count();
  }
  ASSERT_GT(whole_requests, 0);
  FakeVlm server(content_answers());
  auto o = vlm(server.url());
  // Stop at step 250 (as a kill would): the last checkpoint is at step 200, and the session at
  // step 240 has already been asked and written to ratings.jsonl.
  train(killed, o, false, 250);
  const int killed_requests = server.count();
  auto killed_ratings = lines_of(killed / "ratings.jsonl");
  EXPECT_EQ(std::stol(nlohmann::json::parse(read_file((killed / "checkpoints/latest/state.json").string()))["step"]
                          .dump()),
            200);
  EXPECT_TRUE(fs::exists(killed / "answers"));
  train(killed, o, true);
  // No query asked twice: the session re-run after the checkpoint is answered from the store.
  EXPECT_EQ(server.count(), whole_requests);
  EXPECT_GT(server.count(), 0);
  EXPECT_LT(killed_requests, whole_requests + 1);
  auto resumed_ratings = lines_of(killed / "ratings.jsonl");
  ASSERT_GE(resumed_ratings.size(), killed_ratings.size());
  for (size_t i = 0; i < killed_ratings.size(); ++i) EXPECT_EQ(resumed_ratings[i], killed_ratings[i]) << i;
  // The step counter and every RNG stream were restored: the resumed run is the uninterrupted one.
  EXPECT_EQ(resumed_ratings, lines_of(whole / "ratings.jsonl"));
  EXPECT_EQ(metrics_without_time(killed), metrics_without_time(whole));
  EXPECT_EQ(metrics_without_time(killed, "sessions.csv"), metrics_without_time(whole, "sessions.csv"));
}

// A teacher whose every query fails: each session warns, and the run stops after
// max_empty_sessions of them in a row instead of spending its schedule on nothing.
TEST(Train, ARunWhoseTeacherNeverAnswersStops) {
  fs::path dir = scratch("no-answers");
  FakeVlm server([](const Recorded&, int) { return teacher::testing::openai_error(503, "overloaded"); });
  auto o = vlm(server.url());
  o.push_back("teacher.max_retries=0");
  o.push_back("max_empty_sessions=2");
  try {
    train(dir, o);
    ADD_FAILURE() << "the run went on without a usable answer";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("got no usable answer"), std::string::npos) << what;
    EXPECT_NE(what.find("max_empty_sessions=2"), std::string::npos) << what;
    EXPECT_NE(what.find("--resume " + dir.string()), std::string::npos) << what;
  }
  // Sessions at steps 120 and 180: the first one's row, then the second stopped the run; the
  // checkpoint of step 100 stays for the resume.
  EXPECT_EQ(lines_of(dir / "sessions.csv").size(), 2u);
  EXPECT_TRUE(fs::exists(dir / "checkpoints/latest/state.json"));
  EXPECT_TRUE(lines_of(dir / "ratings.jsonl").empty());
}

std::string erlvlm_binary() { return std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm"; }

// Starts args[0] with its output thrown away; the child's pid.
pid_t spawn_quietly(std::vector<std::string> args) {
  const pid_t pid = fork();
  if (pid != 0) return pid;
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  freopen("/dev/null", "w", stderr);
  freopen("/dev/null", "w", stdout);
  execv(argv[0], argv.data());
  _exit(127);
}

// Killed with SIGKILL again and again, at random moments of its rating sessions, then run to
// its end: the queries the server was sent never pass teacher.budget (a query paid after the
// last checkpoint counts on resume, though it is answered from the store).
TEST(TrainCli, RandomKillsNeverSpendPastTheBudget) {
  fs::path dir = scratch("kill-budget");
  FakeVlm server(content_answers());
  auto analyses = [&] {
    int n = 0;
    for (const auto& r : server.requests()) n += r.has_image;
    return n;
  };
  // Drawer-open: its arm is in every frame, so no two rated segments are the same query.
  const std::string preset = dir.string() + ".yaml";
  write_file_atomic(preset, "task: drawer-open\n");
  std::vector<std::string> args = {erlvlm_binary(), "train", "--config", preset, "--run-dir", dir.string(), "--quiet"};
  for (auto& o : vlm(server.url())) args.push_back(o);
  for (const char* o : {"task=drawer-open", "task_description=open the drawer", "teacher.budget=15"}) args.push_back(o);
  std::mt19937 rng(7);
  int kills = 0;
  for (int round = 0; round < 10; ++round) {
    if (round == 1) args = {erlvlm_binary(), "train", "--resume", dir.string(), "--quiet"};
    const int before = server.count(), wait_for = std::uniform_int_distribution<int>(1, 7)(rng);
    const pid_t pid = spawn_quietly(args);
    ASSERT_GE(pid, 0);
    int status = 0;
    bool exited = false;
    for (auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
         std::chrono::steady_clock::now() < deadline && server.count() < before + wait_for;)
      if (waitpid(pid, &status, WNOHANG) == pid) {
        exited = true;
        break;
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    if (!exited) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      kills += WIFSIGNALED(status);
    }
    if (exited) break;  // the budget is spent: no request left to wait for
  }
  EXPECT_GE(kills, 3);
  const std::string cmd = erlvlm_binary() + " train --resume " + dir.string() + " --quiet > /dev/null 2> " + dir.string() + ".err";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_file(dir.string() + ".err");
  EXPECT_LE(analyses(), 15);
  EXPECT_GE(analyses(), 10);
  EXPECT_EQ(split(lines_of(dir / "metrics.csv").back())[0], "300");
}

// sessions.csv's rows as column name -> cell.
std::vector<std::map<std::string, std::string>> csv_rows(const fs::path& file) {
  const auto lines = lines_of(file);
  std::vector<std::map<std::string, std::string>> rows;
  if (lines.empty()) return rows;
  const auto header = split(lines[0]);
  for (size_t i = 1; i < lines.size(); ++i) {
    const auto cells = split(lines[i]);
    std::map<std::string, std::string> row;
    for (size_t c = 0; c < header.size() && c < cells.size(); ++c) row[header[c]] = cells[c];
    rows.push_back(row);
  }
  return rows;
}

// async_feedback with a slow teacher: the agent acts on while the answers come, each session's
// reward takes effect within its deadline, and the run gets every answer a synchronous one gets.
TEST(Train, AsyncFeedbackActsOnWhileTheTeacherAnswers) {
  const fs::path sync_dir = scratch("async-off"), async_dir = scratch("async-on");
  const std::vector<std::string> slow = {"teacher.latency_s=1", "teacher.concurrency=10"};
  auto o = tiny(slow);
  train(sync_dir, o);
  o.push_back("async_feedback=true");
  o.push_back("async_feedback_deadline=20");
  const auto r = train(async_dir, o);
  EXPECT_EQ(r.steps, 300);
  EXPECT_EQ(r.ratings, 24);

  const auto sync_rows = csv_rows(sync_dir / "sessions.csv"), async_rows = csv_rows(async_dir / "sessions.csv");
  ASSERT_EQ(sync_rows.size(), 3u);
  ASSERT_EQ(async_rows.size(), 3u);
  for (const auto& row : sync_rows) EXPECT_EQ(row.at("applied_step"), row.at("step"));
  std::set<std::string> asked;
  for (size_t i = 0; i < async_rows.size(); ++i) {
    const auto& row = async_rows[i];
    EXPECT_EQ(row.at("step"), sync_rows[i].at("step"));  // asked on the same schedule
    const int64_t step = std::stoll(row.at("step")), applied = std::stoll(row.at("applied_step"));
    // A second-long session: the loop went on at least a step, and waited at its deadline.
    EXPECT_GT(applied, step) << i;
    EXPECT_LE(applied, step + 20) << i;
    EXPECT_GE(std::stod(row.at("answer_s")), 1.0) << i;
    asked.insert(row.at("step"));
  }
  // Each rating records the step its session was asked; the first session (asked from the same
  // state in both runs) got the same answers.
  const auto sync_ratings = lines_of(sync_dir / "ratings.jsonl"), async_ratings = lines_of(async_dir / "ratings.jsonl");
  ASSERT_EQ(async_ratings.size(), 24u);
  for (const auto& line : async_ratings) EXPECT_TRUE(asked.count(nlohmann::json::parse(line)["step"].dump())) << line;
  for (size_t i = 0; i < 10; ++i) EXPECT_EQ(async_ratings[i], sync_ratings[i]) << i;
  // metrics.csv: the step the reward in use took effect.
  const auto metrics = csv_rows(async_dir / "metrics.csv");
  EXPECT_EQ(metrics.front().at("reward_step"), "");  // step 100: no answer yet
  EXPECT_EQ(metrics.back().at("reward_step"), async_rows.back().at("applied_step"));
}

// async_feedback, killed with SIGKILL while a query of its last session is unanswered, then
// resumed: no answer received before the kill is asked again, and the resumed run writes what
// the killed one had (each session lands at the step it landed at before, so the same queries
// are asked again and the answer store answers them).
TEST(TrainCli, AnAsyncRunKilledMidSessionResumesWithoutAskingAgain) {
  const fs::path dir = scratch("async-kill");
  // The third session's first query (10, 10, then 4 queries; a segment drawn twice is answered
  // from the store): the first one asked once the second session's answers are written.
  std::atomic<int> hung_index{-1};
  std::atomic<bool> hang{true};
  FakeVlm server([&](const Recorded& r, int index) {
    if (r.has_image && hang && hung_index < 0 && lines_of(dir / "ratings.jsonl").size() >= 20) {
      hung_index = index;
      teacher::testing::Reply h;
      h.hang = true;
      return h;
    }
    auto reply = content_answers()(r, index);
    reply.delay_s = 0.003;  // sessions that last some steps
    return reply;
  });
  const std::string preset = dir.string() + ".yaml";
  write_file_atomic(preset, "task: drawer-open\n");  // the arm is in every frame: no two queries alike
  std::vector<std::string> args = {erlvlm_binary(), "train", "--config", preset, "--run-dir", dir.string(), "--quiet"};
  for (auto& o : vlm(server.url())) args.push_back(o);
  for (const char* o : {"task=drawer-open", "task_description=open the drawer", "async_feedback=true"}) args.push_back(o);
  const pid_t pid = spawn_quietly(args);
  ASSERT_GE(pid, 0);
  int status = 0;
  bool exited = false;
  for (auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
       std::chrono::steady_clock::now() < deadline && hung_index < 0;)
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  ASSERT_FALSE(exited) << "the run ended before its last session";
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  hang = false;
  ASSERT_TRUE(WIFSIGNALED(status));
  const auto before = server.requests();
  const auto killed_ratings = lines_of(dir / "ratings.jsonl");
  const auto killed_sessions = csv_rows(dir / "sessions.csv");
  ASSERT_EQ(killed_ratings.size(), 20u);  // two sessions had landed, the third had not
  ASSERT_EQ(killed_sessions.size(), 2u);
  // No checkpoint while a session was in flight.
  const int64_t checkpoint =
      std::stoll(nlohmann::json::parse(read_file((dir / "checkpoints/latest/state.json").string()))["step"].dump());
  for (const auto& row : csv_rows(dir / "sessions.csv"))
    EXPECT_FALSE(checkpoint > std::stoll(row.at("step")) && checkpoint < std::stoll(row.at("applied_step")))
        << "checkpoint at " << checkpoint << " inside the session asked at " << row.at("step");

  const std::string cmd = erlvlm_binary() + " train --resume " + dir.string() + " --quiet > /dev/null 2> " + dir.string() + ".err";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_file(dir.string() + ".err");
  std::map<std::string, int> asked;
  for (const auto& r : server.requests())
    if (r.has_image) ++asked[r.body.dump()];
  for (int i = 0; i < static_cast<int>(before.size()); ++i) {
    if (!before[i].has_image) continue;
    if (i == hung_index)
      EXPECT_EQ(asked[before[i].body.dump()], 2) << "the unanswered query is asked again, once";
    else
      EXPECT_EQ(asked[before[i].body.dump()], 1) << "request " << i << " was asked again";
  }
  const auto resumed_ratings = lines_of(dir / "ratings.jsonl");
  ASSERT_EQ(resumed_ratings.size(), 24u);
  for (size_t i = 0; i < killed_ratings.size(); ++i) EXPECT_EQ(resumed_ratings[i], killed_ratings[i]) << i;
  const auto resumed_sessions = csv_rows(dir / "sessions.csv");
  ASSERT_EQ(resumed_sessions.size(), 3u);
  for (size_t i = 0; i < killed_sessions.size(); ++i)
    EXPECT_EQ(resumed_sessions[i].at("applied_step"), killed_sessions[i].at("applied_step")) << i;
  EXPECT_EQ(split(lines_of(dir / "metrics.csv").back())[0], "300");
}

// The command line, killed with SIGKILL once its first checkpoint exists, then resumed.
TEST(TrainCli, KillNineThenResume) {
  fs::path dir = scratch("kill9");
  std::vector<std::string> args = {erlvlm_binary(), "train", "--config",
                                   std::string(ERLVLM_SOURCE_DIR) + "/configs/sweep-into-quick.yaml",
                                   "--run-dir", dir.string(), "--quiet"};
  for (auto& o : tiny({"num_train_steps=600", "save_interval=50"})) args.push_back(o);
  const pid_t pid = spawn_quietly(args);
  ASSERT_GE(pid, 0);
  // Kill once the run is past its first rating session and its second checkpoint.
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int status = 0;
  bool exited = false;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    if (fs::exists(dir / "ratings.jsonl") && fs::file_size(dir / "ratings.jsonl") > 0 &&
        fs::exists(dir / "checkpoints/latest/state.json"))
      break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!exited) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  ASSERT_TRUE(WIFSIGNALED(status)) << "the run ended before it could be killed";
  auto killed = lines_of(dir / "ratings.jsonl");
  std::string cmd = erlvlm_binary() + " train --resume " + dir.string() + " --quiet > /dev/null 2> " +
                    (dir.string() + ".err");
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_file(dir.string() + ".err");
  auto resumed = lines_of(dir / "ratings.jsonl");
  ASSERT_GE(resumed.size(), killed.size());
  for (size_t i = 0; i < killed.size(); ++i) EXPECT_EQ(resumed[i], killed[i]) << i;
  auto rows = lines_of(dir / "metrics.csv");
  EXPECT_EQ(rows.size(), 7u);  // header + 100 .. 600
  EXPECT_EQ(split(rows.back())[0], "600");
}

// The README's form: overrides right after the preset (--config takes one file per flag).
TEST(TrainCli, OverridesMayFollowThePreset) {
  fs::path dir = scratch("cli-overrides");
  std::string cmd = erlvlm_binary() + " train --config " + ERLVLM_SOURCE_DIR +
                    "/configs/drawer-open-quick.yaml num_train_steps=40 eval_frequency=20 num_eval_episodes=1 "
                    "--run-dir " + dir.string() + " --quiet > /dev/null 2> " + dir.string() + ".err";
  int rc = std::system(cmd.c_str());
  ASSERT_EQ(WEXITSTATUS(rc), 0) << read_file(dir.string() + ".err");
  EXPECT_EQ(load_run_config(dir.string()).get_int("num_train_steps"), 40);
  EXPECT_EQ(lines_of(dir / "metrics.csv").size(), 3u);  // header + steps 20, 40
}

TEST(TrainCli, UnknownMethodIsOneLineAndExitTwo) {
  fs::path dir = scratch("cli-bad");
  std::string cmd = erlvlm_binary() + " train --config " + ERLVLM_SOURCE_DIR + "/configs/sweep-into-quick.yaml --run-dir " +
                    dir.string() + " method=magic 2> " + dir.string() + ".err";
  int rc = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
  auto err = lines_of(dir.string() + ".err");
  ASSERT_EQ(err.size(), 1u);
  EXPECT_NE(err[0].find("method"), std::string::npos) << err[0];
  EXPECT_FALSE(fs::exists(dir));
}

// f throws an erlvlm::Error of one line that mentions `needle`.
void expect_error(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no error; expected one mentioning " << needle;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
  }
}

TEST(Train, BadInputIsOneClearLineAndNothingIsOverwritten) {
  expect_error([] { resolve_train_config({}, tiny({"method=magic"})); }, "method");
  expect_error([] { resolve_train_config({}, tiny({"num_train_step=5"})); }, "num_train_step");
  expect_error([] { resolve_train_config({}, tiny({"task=pick-place"})); }, "pick-place");
  // The reward fit's settings fail when the config is read, not at the first rating session.
  expect_error([] { resolve_train_config({}, tiny({"softmax_temp=-1"})); }, "softmax_temp");
  expect_error([] { resolve_train_config({}, tiny({"reward_fit_precision=fp16"})); }, "reward_fit_precision");
  expect_error([] { resolve_train_config({}, tiny({"task_description=The drawer is opened."})); }, "is a sentence");
  fs::path dir = scratch("bad-input");
  train(dir, tiny({"num_train_steps=100", "method=env-reward"}));
  const std::string config_before = read_file((dir / "config.yaml").string());
  const std::string metrics_before = read_file((dir / "metrics.csv").string());
  expect_error([&] { train(dir, tiny({"num_train_steps=100"})); }, "already holds a run");
  expect_error([&] { train(dir, tiny({"num_train_steps=100", "method=env-reward", "reward_loss=ce"}), true); },
               "reward_loss");
  EXPECT_EQ(read_file((dir / "config.yaml").string()), config_before);
  EXPECT_EQ(read_file((dir / "metrics.csv").string()), metrics_before);
  // A preset names its task through the env's task key; the quick presets resolve.
  for (const char* p : {"sweep-into-quick", "drawer-open-quick", "soccer-quick", "sweep-into", "drawer-open", "soccer"}) {
    auto c = resolve_train_config({std::string(ERLVLM_SOURCE_DIR) + "/configs/" + p + ".yaml"}, {});
    EXPECT_FALSE(c.get_string("task_description").empty()) << p;
  }
}

// The paper presets resolve to the authors' settings (scripts/<task>/run_ERLVLM.sh,
// vlm_query_metaworld.py, config/agent/sac.yaml; RL-VLM-F's run.sh and prompt.py).
TEST(Presets, AreTheAuthors) {
  struct Expected {
    const char* preset;
    const char* method;
    int64_t num_ratings, reward_batch, num_interact, max_feedback, epochs, fit_batch;
    double reward_lr;
    const char* description;
    // The frames: ERL-VLM renders 224 px; RL-VLM-F cuts 300 px out of a 480 px render (soccer:
    // resizes it), its train_PEBBLE.py.
    int64_t image_size = 224, render_size = 0;
    std::vector<double> crop = {};
  };
  const std::vector<Expected> table = {
      {"sweep-into", "erl-vlm", 2, 50, 5000, 10000, 10, 512, 3e-4, "place the green cube so that it lies on the square hole"},
      {"drawer-open", "erl-vlm", 3, 50, 5000, 10000, 10, 512, 3e-4, "open the drawer"},
      {"soccer", "erl-vlm", 2, 50, 5000, 10000, 10, 512, 3e-4, "place the soccer ball so that it lies inside the goal"},
      {"rl-vlm-f/sweep-into", "rl-vlm-f", 3, 40, 4000, 20000, 10, 64, 3e-4,
       "minimize the distance between the green cube and the hole", 300, 480, {100, 100, 300}},
      {"rl-vlm-f/drawer-open", "rl-vlm-f", 3, 40, 4000, 20000, 10, 64, 3e-4, "open the drawer", 300, 480, {100, 100, 300}},
      {"rl-vlm-f/soccer", "rl-vlm-f", 3, 40, 4000, 20000, 5, 64, 1e-4, "move the soccer ball into the goal", 300, 480, {}},
  };
  for (const auto& e : table) {
    const Config c = resolve_train_config({std::string(ERLVLM_SOURCE_DIR) + "/configs/" + e.preset + ".yaml"}, {});
    SCOPED_TRACE(e.preset);
    EXPECT_EQ(c.get_string("method"), e.method);
    EXPECT_EQ(c.get_int("num_ratings"), e.num_ratings);
    EXPECT_EQ(c.get_int("reward_batch"), e.reward_batch);
    EXPECT_EQ(c.get_int("num_interact"), e.num_interact);
    EXPECT_EQ(c.get_int("max_feedback"), e.max_feedback);
    EXPECT_EQ(c.get_int("epochs"), e.epochs);
    EXPECT_EQ(c.get_int("reward_train_batch"), e.fit_batch);
    EXPECT_DOUBLE_EQ(c.get_double("reward_lr"), e.reward_lr);
    EXPECT_EQ(c.get_string("task_description"), e.description);
    // Shared by all: PEBBLE's schedule and SAC, ERL-VLM's query pool.
    EXPECT_EQ(c.get_int("num_train_steps"), 1000000);
    EXPECT_EQ(c.get_int("num_unsup_steps"), 9000);
    EXPECT_EQ(c.get_int("num_seed_steps"), 1000);
    EXPECT_EQ(c.get_int("query_pool_episodes"), 100);
    EXPECT_EQ(c.get_int("image_size"), e.image_size);
    EXPECT_EQ(c.get_int("render_size"), e.render_size);
    EXPECT_EQ(c.get_double_list("render_crop"), e.crop);
    EXPECT_EQ(c.get_string("teacher_render_quality"), "full");  // the VLM sees the scene's shadows
    EXPECT_EQ(c.get_int("segment"), 1);
    EXPECT_DOUBLE_EQ(c.get_double("sac.lr"), 3e-4);
    EXPECT_DOUBLE_EQ(c.get_double("sac.alpha_lr"), 1e-4);
    EXPECT_DOUBLE_EQ(c.get_double("sac.init_temperature"), 0.1);
    EXPECT_EQ(c.get_int("sac.batch_size"), 512);
    EXPECT_EQ(c.get_int("sac.hidden"), 256);
    EXPECT_EQ(c.get_int("sac.layers"), 3);
  }
}

// The README's first command runs this preset beside its method=none control.
std::string first_command_preset() { return std::string(ERLVLM_SOURCE_DIR) + "/configs/drawer-open-quick.yaml"; }

// A cell of metrics.csv's last row.
std::string last_metric(const fs::path& dir, const std::string& name) {
  const auto rows = lines_of(dir / "metrics.csv");
  return cell_of(rows, rows.size() - 1, name);
}

// The first command shows learning from ratings only if its policy fails before any rating:
// the preset's first evaluation comes before the first session, over several episodes that
// differ (not the fixed start, where every episode repeats the first), and fails on most seeds.
// Not on every seed: PEBBLE's exploration policy opens some drawers on about 1 seed in 5, and
// which seeds depends on the CPU's kernel path (docs/RESULTS.md, "The first command"); measured
// on seeds 1-10: 8 of 10 at 0.2 or less (mean 0.14) on the AVX-512 paths, 7 of 10 (0.28) on AVX2.
TEST(FirstCommand, PresetFailsBeforeItsFirstRating) {
  const Config c = resolve_train_config({first_command_preset()}, {"progress=false", "eval_learned_return=false"});
  EXPECT_GE(c.get_int("num_eval_episodes"), 5);
  EXPECT_NE(c.get_string("init"), "fixed");
  const int64_t first_eval = c.get_int("eval_frequency");
  ASSERT_LT(first_eval, c.get_int("num_seed_steps") + c.get_int("num_unsup_steps"));
  constexpr int kSeeds = 10;
  int failed = 0;
  double mean_success = 0;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    fs::path dir = scratch("first-command-first-eval-" + std::to_string(seed));
    TrainOptions o;
    o.run_dir = dir.string();
    o.show_progress = false;
    o.stop_after_step = first_eval;
    run_training(resolve_train_config({first_command_preset()},
                                      {"progress=false", "eval_learned_return=false", "seed=" + std::to_string(seed)}),
                 o);
    ASSERT_EQ(last_metric(dir, "step"), std::to_string(first_eval));
    EXPECT_EQ(last_metric(dir, "ratings"), "0");
    const double success = std::stod(last_metric(dir, "eval_success"));
    failed += success <= 0.2;
    mean_success += success / kSeeds;
  }
  EXPECT_GE(failed, 6) << "of " << kSeeds << " seeds";
  EXPECT_LE(mean_success, 0.4);
}

double pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = static_cast<double>(a.size());
  double ma = 0, mb = 0, ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < a.size(); ++i) ma += a[i] / n, mb += b[i] / n;
  for (size_t i = 0; i < a.size(); ++i)
    ab += (a[i] - ma) * (b[i] - mb), aa += (a[i] - ma) * (a[i] - ma), bb += (b[i] - mb) * (b[i] - mb);
  return ab / std::sqrt(aa * bb);
}

// After the first session's fit (the preset's first ratings), the learned reward along the
// expert episode (expert_reward.csv, what `erlvlm report` draws) already rises with progress.
TEST(FirstCommand, LearnedRewardRisesWithProgressAfterTheFirstRatings) {
  std::vector<std::string> overrides = {"progress=false", "eval_learned_return=false", "num_eval_episodes=1"};
  const Config preset = resolve_train_config({first_command_preset()}, overrides);
  // One step past the first session: its ratings and fit, then the expert episode is written.
  overrides.push_back("num_train_steps=" +
                      std::to_string(preset.get_int("num_seed_steps") + preset.get_int("num_unsup_steps") + 1));
  fs::path dir = scratch("first-command-expert");
  TrainOptions o;
  o.run_dir = dir.string();
  o.show_progress = false;
  run_training(resolve_train_config({first_command_preset()}, overrides), o);
  EXPECT_EQ(last_metric(dir, "ratings"), std::to_string(preset.get_int("reward_batch")));
  const auto rows = lines_of(dir / "expert_reward.csv");
  ASSERT_GT(rows.size(), 10u);
  std::vector<double> progress, reward;
  for (size_t i = 1; i < rows.size(); ++i) {
    progress.push_back(std::stod(cell_of(rows, i, "progress")));
    reward.push_back(std::stod(cell_of(rows, i, "learned_reward")));
  }
  EXPECT_GT(*std::max_element(progress.begin(), progress.end()), 0.9);  // the expert finishes the task
  EXPECT_GT(pearson(progress, reward), 0.5);
}

// A run directory is the run's alone: a folder holding anything else is refused whole, values
// that cannot run are refused before a folder exists, and a run stopped before its first
// checkpoint may be resumed with a corrected value (nothing of it had counted yet).
TEST(Train, ARunWritesOnlyIntoItsOwnFolder) {
  fs::path dataset = scratch("not-a-run");
  fs::create_directories(dataset);
  write_file_atomic((dataset / "ratings.jsonl").string(), "{\"frames\": [\"a.png\"], \"rating\": 1}\n");
  write_file_atomic((dataset / "dataset.yaml").string(), "num_ratings: 3\n");
  write_file_atomic((dataset / "metrics.csv").string(), "mine\n");
  expect_error([&] { train(dataset, tiny({"method=env-reward", "num_train_steps=100"})); }, "holds no run");
  EXPECT_EQ(read_file((dataset / "ratings.jsonl").string()), "{\"frames\": [\"a.png\"], \"rating\": 1}\n");
  EXPECT_EQ(read_file((dataset / "metrics.csv").string()), "mine\n");
  EXPECT_EQ(read_file((dataset / "dataset.yaml").string()), "num_ratings: 3\n");

  fs::path dir = scratch("late-values");
  for (const char* bad : {"teacher.accuracy=2", "teacher.confusion=[1]", "sac.batch_size=100000000", "threads=-1",
                          "seed=-1", "knn_k=100000", "replay_capacity=1", "image_size=100000"}) {
    const std::string key = std::string(bad).substr(0, std::string(bad).find('='));
    expect_error([&] { train(dir, tiny({bad})); }, key);
    EXPECT_FALSE(fs::exists(dir)) << bad;
  }

  // Stopped at step 50, before the first checkpoint (step 100), then resumed with another
  // seed: the same run as one made with that seed from the start.
  train(dir, tiny({"seed=5"}), false, 50);
  ASSERT_FALSE(fs::exists(dir / "checkpoints/latest"));
  fs::remove(dir / "run.json");  // as if killed right after config.yaml
  train(dir, tiny({"seed=4"}), true);
  EXPECT_EQ(load_run_config(dir.string()).get_int("seed"), 4);
  EXPECT_TRUE(fs::exists(dir / "run.json"));
  fs::path fresh = scratch("late-values-fresh");
  train(fresh, tiny({"seed=4"}));
  EXPECT_EQ(metrics_without_time(dir), metrics_without_time(fresh));
  EXPECT_EQ(lines_of(dir / "ratings.jsonl"), lines_of(fresh / "ratings.jsonl"));
  // Once a checkpoint exists, what ran is fixed.
  expect_error([&] { train(dir, tiny({"seed=6", "num_train_steps=400"}), true); }, "seed");
}

// SIGTERM (Slurm's preemption, scancel) and SIGUSR1 (the sweep script's time-limit warning)
// stop a run at its episode's end with a checkpoint and exit 128 + the signal; a resume goes on.
TEST(TrainCli, ATermSignalSavesACheckpointAndTheRunResumes) {
  for (const int sig : {SIGTERM, SIGUSR1}) {
    fs::path dir = scratch(sig == SIGTERM ? "signal-term" : "signal-usr1");
    std::vector<std::string> args = {erlvlm_binary(), "train", "--config", std::string(ERLVLM_SOURCE_DIR) + "/configs/quick.yaml",
                                     "--run-dir", dir.string()};
    for (auto& o : tiny({"method=env-reward", "num_train_steps=100000", "replay_capacity=2000"})) args.push_back(o);
    const pid_t pid = spawn_quietly(args);
    // Signalled once the first evaluation is written (the loop is well under way).
    for (int i = 0; i < 600 && lines_of(dir / "metrics.csv").size() < 2; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    ASSERT_GE(lines_of(dir / "metrics.csv").size(), 2u);
    kill(pid, sig);
    int status = 0;
    waitpid(pid, &status, 0);
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 128 + sig);
    const auto state = nlohmann::json::parse(read_file((dir / "checkpoints/latest/state.json").string()));
    const int64_t stopped_at = state["step"].get<int64_t>();
    EXPECT_GT(stopped_at, 0);
    EXPECT_EQ(stopped_at % 50, 0) << "a checkpoint at an episode's end (50-step episodes)";
    const std::string resume = erlvlm_binary() + " train --quiet --resume " + dir.string() +
                               " num_train_steps=" + std::to_string(stopped_at + 100) + " > /dev/null 2>&1";
    EXPECT_EQ(WEXITSTATUS(std::system(resume.c_str())), 0);
    EXPECT_EQ(nlohmann::json::parse(read_file((dir / "checkpoints/latest/state.json").string()))["step"], stopped_at + 100);
  }
}

// A damaged checkpoint, or an evaluation asked for no episodes, is one line naming what is wrong.
TEST(TrainCli, ADamagedCheckpointOrABadEpisodeCountIsOneLine) {
  fs::path dir = scratch("damaged");
  train(dir, tiny({"method=env-reward", "num_train_steps=100"}));
  const std::string err = dir.string() + ".err";
  const std::string bin = std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm";
  auto run_cli = [&](const std::string& args) {
    return WEXITSTATUS(std::system((bin + " " + args + " > /dev/null 2> " + err).c_str()));
  };
  EXPECT_EQ(run_cli("eval --run " + dir.string() + " --episodes -1"), 2);
  EXPECT_NE(read_file(err).find("--episodes must be >= 1"), std::string::npos) << read_file(err);
  fs::resize_file(dir / "checkpoints/latest/state.pt", 100);
  EXPECT_EQ(run_cli("eval --run " + dir.string() + " --episodes 1"), 2);
  EXPECT_NE(read_file(err).find("checkpoints/latest/state.pt: unreadable"), std::string::npos) << read_file(err);
  EXPECT_EQ(lines_of(err).size(), 1u) << read_file(err);
  write_file_atomic((dir / "checkpoints/latest/state.json").string(), "{\"step\": ");
  EXPECT_EQ(run_cli("train --resume " + dir.string() + " num_train_steps=200 --quiet"), 2);
  EXPECT_NE(read_file(err).find("state.json: malformed JSON"), std::string::npos) << read_file(err);
}

TEST(Train, ASecondProcessCannotEnterALiveRun) {
  fs::path dir = scratch("locked-run");
  train(dir, tiny({"method=env-reward", "num_train_steps=100"}));
  RunDir held = RunDir::resume(dir);
  try {
    train(dir, tiny({"method=env-reward", "num_train_steps=200"}), true);
    ADD_FAILURE() << "a second resume entered the run";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("in use by another erlvlm process"), std::string::npos) << e.what();
  }
  EXPECT_EQ(lines_of(dir / "metrics.csv").size(), 2u);  // header + step 100: nothing written
}

// Shorter than an episode: the steps' learned rewards are given before SAC's first sample.
TEST(Train, ARunShorterThanAnEpisodeTrains) {
  fs::path dir = scratch("shorter-than-an-episode");
  auto r = train(dir, tiny({"num_train_steps=20", "num_seed_steps=6", "num_unsup_steps=5", "knn_k=3", "sac.batch_size=4",
                            "num_interact=5", "reward_batch=2", "max_feedback=4", "eval_frequency=10", "save_interval=10"}));
  EXPECT_EQ(r.steps, 20);
  EXPECT_EQ(lines_of(dir / "metrics.csv").size(), 3u);
}

// A checkpoint that cannot be written (a file size limit stands in for a full disk) is one
// line, leaves no partial checkpoint, and keeps the last complete one for a later resume.
TEST(TrainCli, ACheckpointThatCannotBeWrittenLosesNothing) {
  fs::path dir = scratch("disk-full");
  train(dir, tiny(), false, 150);
  const std::string state = read_file((dir / "checkpoints/latest/state.json").string());
  const std::string err = dir.string() + ".err";
  std::string cmd = "bash -c \"trap '' XFSZ; ulimit -f 256; exec " + std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm train --resume " +
                    dir.string() + " --quiet\" > /dev/null 2> " + err;
  const int rc = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2) << read_file(err);
  const auto lines = lines_of(err);  // "run directory: DIR", then the error
  ASSERT_EQ(lines.size(), 2u) << read_file(err);
  EXPECT_EQ(lines[1].find("erlvlm: error: cannot write " + dir.string() + "/checkpoints/.tmp/"), 0u) << lines[1];
  EXPECT_FALSE(fs::exists(dir / "checkpoints/.tmp"));
  EXPECT_EQ(read_file((dir / "checkpoints/latest/state.json").string()), state);
  for (const auto& e : fs::recursive_directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  auto r = train(dir, tiny(), true);
  EXPECT_EQ(r.steps, 300);
}

// metrics.csv's SAC columns: per row, the updates since the previous row (one a step after the
// seed steps, PEBBLE's included, plus reset_update at the end of PEBBLE) and their means.
TEST(Train, MetricsShowTheSacUpdatesOfEachRow) {
  fs::path dir = scratch("sac-columns");
  // Seed steps 0-99, PEBBLE 101-159, its reset's 5 updates at 160, then one a step.
  train(dir, tiny({"method=env-reward", "num_seed_steps=100", "num_train_steps=300"}));
  auto rows = lines_of(dir / "metrics.csv");
  ASSERT_EQ(rows.size(), 4u);
  auto cell = [&](size_t row, const std::string& name) { return cell_of(rows, row, name); };
  EXPECT_EQ(cell(1, "sac_updates"), "0");
  for (const char* c : {"critic_loss", "actor_loss", "actor_entropy", "batch_reward"}) EXPECT_EQ(cell(1, c), "") << c;
  EXPECT_EQ(std::stod(cell(1, "alpha")), 0.1);  // the initial temperature, untouched
  EXPECT_EQ(cell(2, "sac_updates"), std::to_string(59 + 5 + 39));
  EXPECT_EQ(cell(3, "sac_updates"), "100");
  for (size_t r : {2u, 3u}) {
    EXPECT_GE(std::stod(cell(r, "critic_loss")), 0.0);
    EXPECT_TRUE(std::isfinite(std::stod(cell(r, "actor_loss"))));
    EXPECT_TRUE(std::isfinite(std::stod(cell(r, "actor_entropy"))));
    EXPECT_GT(std::stod(cell(r, "alpha")), 0.0);
  }
  EXPECT_NE(std::stod(cell(3, "alpha")), 0.1);  // the temperature is learned
  // The last row's updates learn from the task's own reward (sweep-into's is in [0, 10]);
  // PEBBLE's from the state entropy (positive).
  EXPECT_GE(std::stod(cell(3, "batch_reward")), 0.0);
  EXPECT_LE(std::stod(cell(3, "batch_reward")), 10.0);
  EXPECT_GT(std::stod(cell(2, "batch_reward")), 0.0);
}

// method=none, the control beside a rated run: PEBBLE's unsupervised phase, then SAC on zero
// reward. A VLM teacher is configured but never asked, and every batch after PEBBLE carries
// reward 0; the report draws it as a method of its own beside an erl-vlm run.
TEST(Train, NoFeedbackRunAsksNoTeacherAndLearnsFromZeroReward) {
  fs::path dir = scratch("method-none"), rated = scratch("method-none-rated");
  FakeVlm server(content_answers());
  auto o = vlm(server.url());
  o.push_back("method=none");
  auto r = train(dir, o);
  EXPECT_EQ(server.count(), 0);
  EXPECT_EQ(r.queries_spent, 0);
  EXPECT_EQ(r.ratings, 0);
  EXPECT_FALSE(fs::exists(dir / "sessions.csv"));
  EXPECT_FALSE(fs::exists(dir / "answers"));
  EXPECT_TRUE(lines_of(dir / "ratings.jsonl").empty());
  EXPECT_EQ(nlohmann::json::parse(read_file((dir / "run.json").string()))["method"], "none");
  const auto rows = lines_of(dir / "metrics.csv");
  ASSERT_EQ(rows.size(), 4u);
  auto cell = [&](size_t row, const std::string& name) { return cell_of(rows, row, name); };
  // Row 1 (steps 61-99) holds PEBBLE's updates on the state entropy (positive); row 3 (201-300)
  // only SAC's after PEBBLE, on the buffer's rewards.
  EXPECT_GT(std::stod(cell(1, "batch_reward")), 0.0);
  EXPECT_EQ(cell(3, "sac_updates"), "100");
  EXPECT_EQ(std::stod(cell(3, "batch_reward")), 0.0);
  for (const char* c : {"rated_0", "rated_1", "rated_2", "queries_spent", "sessions"}) EXPECT_EQ(cell(3, c), "0") << c;
  EXPECT_TRUE(std::isfinite(std::stod(cell(3, "eval_return_true"))));  // evaluation still reads the task's reward

  train(rated, tiny());
  write_report({rated.string(), dir.string()}, (dir / "report").string());
  const auto summary = lines_of(dir / "report" / "summary.csv");
  ASSERT_EQ(summary.size(), 3u);
  EXPECT_EQ(split(summary[1])[0], "sweep-into erl-vlm");
  EXPECT_EQ(split(summary[2])[0], "sweep-into none");
  EXPECT_TRUE(fs::exists(dir / "report" / "success_rate.png"));
}

// reset_critic_each_session: the later sessions (at 180 and 240 of sessions at 120, 180, 240)
// reset the critic too, each followed by its reset_update (5) updates; off, as in the paper,
// only the first does.
TEST(Train, ResetCriticEachSessionAddsTheResetsUpdatesToLaterSessions) {
  fs::path paper = scratch("reset-once"), each = scratch("reset-each");
  train(paper, tiny());
  train(each, tiny({"reset_critic_each_session=true"}));
  auto updates = [](const fs::path& dir) {
    auto rows = lines_of(dir / "metrics.csv");
    const auto header = split(rows.at(0));
    const auto at = std::find(header.begin(), header.end(), "sac_updates") - header.begin();
    std::vector<int> out;
    for (size_t r = 1; r < rows.size(); ++r) out.push_back(std::stoi(split(rows[r]).at(at)));
    return out;
  };
  const auto once = updates(paper), every = updates(each);
  ASSERT_EQ(once.size(), 3u);
  ASSERT_EQ(every.size(), 3u);
  EXPECT_EQ(every[0], once[0]);
  EXPECT_EQ(every[1], once[1] + 5);
  EXPECT_EQ(every[2], once[2] + 5);
  EXPECT_EQ(resolve_train_config({}, tiny()).get_bool("reset_critic_each_session"), false);
}

// A checkpoint between two metrics rows (at step 150 of rows at 100, 200, 300) keeps what the
// open row has summed so far (its training episodes, its SAC updates): the resumed run's rows
// are the uninterrupted run's.
TEST(Train, ResumeFromACheckpointBetweenRowsGivesTheSameRows) {
  fs::path whole = scratch("between-whole"), killed = scratch("between-killed");
  const auto o = tiny({"method=env-reward", "save_interval=50"});
  train(whole, o);
  train(killed, o, false, 180);
  EXPECT_EQ(nlohmann::json::parse(read_file((killed / "checkpoints/latest/state.json").string()))["step"], 150);
  train(killed, o, true);
  EXPECT_EQ(metrics_without_time(killed), metrics_without_time(whole));
}

// A stop request (Python's KeyboardInterrupt, a signal) finishes the episode in progress and
// saves a checkpoint there; the resumed run is the uninterrupted one.
TEST(Train, AStopRequestCheckpointsAtTheEpisodesEndAndResumes) {
  fs::path whole = scratch("stop-whole"), stopped = scratch("stop-requested");
  const auto o = tiny({"method=erl-vlm", "save_interval=1000"});
  train(whole, o);
  TrainOptions opts;
  opts.run_dir = stopped.string();
  opts.show_progress = false;
  int polls = 0;
  opts.should_stop = [&] { return ++polls > 120; };  // asked before step 120
  const TrainResult r = run_training(resolve_train_config({}, o), opts);
  EXPECT_TRUE(r.stopped);
  EXPECT_EQ(r.steps, 150);  // the end of the third 50-step episode
  EXPECT_EQ(nlohmann::json::parse(read_file((stopped / "checkpoints/latest/state.json").string()))["step"], 150);
  EXPECT_FALSE(fs::exists(stopped / "expert_reward.csv"));  // written by a finished run only
  const TrainResult rest = train(stopped, o, true);
  EXPECT_FALSE(rest.stopped);
  EXPECT_EQ(rest.steps, 300);
  EXPECT_EQ(metrics_without_time(stopped), metrics_without_time(whole));
  EXPECT_EQ(lines_of(stopped / "ratings.jsonl"), lines_of(whole / "ratings.jsonl"));
}

// A run whose metrics.csv an earlier version wrote (without the newest columns, which are only
// ever added at the end) resumes: its rows keep their values, with empty cells for the new
// columns. A file with other columns is refused, untouched.
TEST(Train, ResumeOfAnEarlierVersionsRunAddsTheNewColumns) {
  fs::path dir = scratch("older-metrics");
  train(dir, tiny({"num_train_steps=200", "method=env-reward"}));
  auto rows = lines_of(dir / "metrics.csv");
  ASSERT_EQ(rows.size(), 3u);
  const auto header = split(rows[0]);
  const size_t old_columns = std::find(header.begin(), header.end(), "sac_updates") - header.begin();
  ASSERT_LT(old_columns, header.size());
  auto first = [&](const std::string& line, size_t n) {
    auto cells = split(line);
    std::string out;
    for (size_t i = 0; i < n; ++i) out += (i ? "," : "") + cells[i];
    return out;
  };
  std::string older;
  for (const auto& r : rows) older += first(r, old_columns) + "\n";
  { std::ofstream(dir / "metrics.csv") << older; }
  train(dir, tiny({"num_train_steps=300", "method=env-reward"}), true);
  auto after = lines_of(dir / "metrics.csv");
  ASSERT_EQ(after.size(), 4u);
  EXPECT_EQ(after[0], rows[0]);
  for (size_t r = 1; r < 3; ++r) {
    EXPECT_EQ(after[r], first(rows[r], old_columns) + std::string(header.size() - old_columns, ',')) << r;
    EXPECT_EQ(std::count(after[r].begin(), after[r].end(), ','), static_cast<long>(header.size()) - 1);
  }
  EXPECT_EQ(split(after[3]).size(), header.size());
  EXPECT_EQ(split(after[3])[0], "300");

  { std::ofstream(dir / "metrics.csv") << "step,something_else\n100,1\n"; }
  try {
    train(dir, tiny({"num_train_steps=400", "method=env-reward"}), true);
    FAIL() << "resumed onto other columns";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("has other columns"), std::string::npos) << e.what();
  }
  EXPECT_EQ(lines_of(dir / "metrics.csv"), (std::vector<std::string>{"step,something_else", "100,1"}));
}

// A resumed run may raise its query budget: it keeps every answer it has and holds sessions
// again until the new budget is spent. Lowering it below the answers it holds is refused
// before anything is touched.
TEST(Train, ResumeMayRaiseTheQueryBudget) {
  fs::path dir = scratch("raise-budget");
  train(dir, tiny({}));  // sessions at 120, 180, 240 spend the 24
  const auto before = lines_of(dir / "ratings.jsonl");
  ASSERT_EQ(before.size(), 24u);
  const auto config_before = read_file((dir / "config.yaml").string());
  try {
    train(dir, tiny({"num_train_steps=420", "max_feedback=20"}), true);
    FAIL() << "resumed with fewer queries than its dataset holds";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("holds 24 answers, more than max_feedback=20"), std::string::npos) << e.what();
  }
  EXPECT_EQ(read_file((dir / "config.yaml").string()), config_before);
  EXPECT_EQ(lines_of(dir / "ratings.jsonl"), before);

  train(dir, tiny({"num_train_steps=420", "max_feedback=44"}), true);  // sessions at 300 and 360
  const auto after = lines_of(dir / "ratings.jsonl");
  ASSERT_EQ(after.size(), 44u);
  EXPECT_TRUE(std::equal(before.begin(), before.end(), after.begin()));
  auto rows = lines_of(dir / "metrics.csv");
  const auto header = split(rows[0]);
  const auto last = split(rows.back());
  auto col = [&](const std::string& name) { return last[std::find(header.begin(), header.end(), name) - header.begin()]; };
  EXPECT_EQ(col("step"), "420");
  EXPECT_EQ(col("queries_spent"), "44");
  EXPECT_EQ(col("sessions"), "5");
  EXPECT_EQ(lines_of(dir / "sessions.csv").size(), 6u);
}

TEST(Train, ResumeMayExtendTheRun) {
  fs::path dir = scratch("extend");
  train(dir, tiny({"num_train_steps=200", "method=env-reward"}));
  auto r = train(dir, tiny({"num_train_steps=300", "method=env-reward"}), true);
  EXPECT_EQ(r.steps, 300);
  EXPECT_EQ(lines_of(dir / "metrics.csv").size(), 4u);
  // Resuming the finished run changes nothing and reports its last evaluation.
  auto done = train(dir, tiny({"num_train_steps=300", "method=env-reward"}), true);
  EXPECT_EQ(done.steps, 300);
  EXPECT_EQ(done.final_success, std::stod(split(lines_of(dir / "metrics.csv").back())[5]));
  EXPECT_EQ(lines_of(dir / "metrics.csv").size(), 4u);
}

}  // namespace
}  // namespace erlvlm::train
