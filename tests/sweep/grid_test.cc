// Grid files: crossing, run names, presets, set:, and bad files refused in one line before any
// run directory exists.
#include <gtest/gtest.h>

#include <algorithm>

#include "erlvlm/core/error.h"
#include "erlvlm/sweep/sweep.h"
#include "sweep_testing.h"
#include "../common/error_of.h"

namespace erlvlm::sweep {
namespace {
namespace fs = std::filesystem;
using erlvlm::testing::error_of;
using testing::scratch;
using testing::write_tiny_preset;

std::string write_grid(const fs::path& dir, const std::string& text, const std::string& name = "grid.yaml") {
  const auto path = dir / name;
  write_file_atomic(path.string(), text);
  return path.string();
}

std::vector<std::string> names_of(const std::vector<Run>& runs) {
  std::vector<std::string> out;
  for (const auto& r : runs) out.push_back(r.name);
  return out;
}

TEST(SweepGrid, CrossesEveryAxisTheLastFastest) {
  const auto dir = scratch("grid-cross");
  const std::string preset = write_tiny_preset(dir);
  const Grid g = read_grid(write_grid(dir, "preset: " + preset + "\ngrid:\n  method: [erl-vlm, rbrl]\n  seed: [1, 2, 3]\n"));
  auto runs = expand(g);
  EXPECT_EQ(names_of(runs), (std::vector<std::string>{"tiny__method=erl-vlm__seed=1", "tiny__method=erl-vlm__seed=2",
                                                      "tiny__method=erl-vlm__seed=3", "tiny__method=rbrl__seed=1",
                                                      "tiny__method=rbrl__seed=2", "tiny__method=rbrl__seed=3"}));
  EXPECT_EQ(runs[4].overrides, (std::vector<std::string>{"method=rbrl", "seed=2"}));
  EXPECT_EQ(runs[4].preset, fs::absolute(preset).lexically_normal().string());
  check_runs(g, runs);
  EXPECT_EQ(runs[0].num_train_steps, 300);
}

TEST(SweepGrid, AListOfPresetsIsTheOutermostAxis) {
  const auto dir = scratch("grid-presets");
  const std::string a = write_tiny_preset(dir, "alpha"), b = write_tiny_preset(dir, "beta");
  const Grid g = read_grid(write_grid(dir, "preset: [" + a + ", " + b + "]\ngrid: {seed: [1, 2]}\n"));
  const auto runs = expand(g);
  EXPECT_EQ(names_of(runs), (std::vector<std::string>{"alpha__seed=1", "alpha__seed=2", "beta__seed=1", "beta__seed=2"}));
  EXPECT_EQ(runs[2].preset, fs::absolute(b).lexically_normal().string());
  // No grid: one run per preset.
  EXPECT_EQ(names_of(expand(read_grid(write_grid(dir, "preset: [" + a + ", " + b + "]\n", "plain.yaml")))),
            (std::vector<std::string>{"alpha", "beta"}));
}

TEST(SweepGrid, SetReachesEveryRunButNotItsName) {
  const auto dir = scratch("grid-set");
  const std::string preset = write_tiny_preset(dir);
  const Grid g = read_grid(write_grid(
      dir, "preset: " + preset + "\ngrid: {seed: [1, 2]}\nset: {num_train_steps: 200, teacher: synthetic}\n"));
  auto runs = expand(g);
  ASSERT_EQ(runs.size(), 2u);
  EXPECT_EQ(runs[1].name, "tiny__seed=2");
  EXPECT_EQ(runs[1].overrides, (std::vector<std::string>{"num_train_steps=200", "teacher=synthetic", "seed=2"}));
  check_runs(g, runs);
  EXPECT_EQ(runs[1].num_train_steps, 200);
}

// Nested keys as the train command spells them; values as written (1e-3 stays 1e-3); a list
// value in flow style, its name made of file-name characters only.
TEST(SweepGrid, NestedKeysAndListValuesKeepTheirSpelling) {
  const auto dir = scratch("grid-nested");
  const std::string preset = write_tiny_preset(dir);
  const Grid g = read_grid(write_grid(
      dir, "preset: " + preset + "\ngrid:\n  sac.lr: [3e-4, 1e-3]\n  teacher.thresholds: [[0.2, 0.6], [0.3, 0.5]]\n"));
  auto runs = expand(g);
  ASSERT_EQ(runs.size(), 4u);
  EXPECT_EQ(runs[1].overrides, (std::vector<std::string>{"sac.lr=3e-4", "teacher.thresholds=[0.3, 0.5]"}));
  EXPECT_EQ(runs[1].name, "tiny__sac.lr=3e-4__teacher.thresholds=_0.3,_0.5_");
  check_runs(g, runs);  // every value is one the train command takes
}

TEST(SweepGrid, BadFilesAreOneLineNamingTheFileAndTheKey) {
  const auto dir = scratch("grid-bad");
  const std::string preset = write_tiny_preset(dir);
  const std::string p = "preset: " + preset + "\n";
  struct Case {
    std::string text, key;
  };
  const std::vector<Case> cases = {
      {p + "grid: {sac.lrr: [1, 2]}\n", "sac.lrr"},
      {p + "grids: {seed: [1]}\n", "grids"},
      {p + "grid: {seed: 1}\n", "grid.seed"},
      {p + "grid: {seed: []}\n", "grid.seed"},
      {p + "grid: {seed: [1, 1]}\n", "grid.seed"},
      {p + "grid: {seed: [1, 2]}\nset: {seed: 3}\n", "set.seed"},
      {p + "set: {no_such_key: 3}\n", "no_such_key"},
      {"grid: {seed: [1]}\n", "preset"},
      {"preset: " + (dir / "missing.yaml").string() + "\n", "preset"},
      {"preset: [" + preset + ", " + preset + "]\n", "preset"},
      {p + "grid: {teacher.thresholds: [[0.2], '[0.2]']}\n", "teacher.thresholds"},
      {p + "grid: {variant: [{reward_loss: ce}]}\n", "grid.variant"},
      {p + "grid: {variant: [{name: a, reward_los: ce}]}\n", "reward_los"},
      {p + "grid: {variant: [{name: a, seed: 1}, plain]}\n", "grid.variant"},
      {p + "grid: {variant: [{name: a, seed: 1}]}\nset: {seed: 2}\n", "seed"},
  };
  for (const auto& c : cases) {
    const std::string file = write_grid(dir, c.text, "bad.yaml");
    const std::string e = error_of([&] {
      auto g = read_grid(file);
      auto runs = expand(g);
      check_runs(g, runs);
    });
    EXPECT_NE(e.find(file), std::string::npos) << c.text << " -> " << e;
    EXPECT_NE(e.find(c.key), std::string::npos) << c.text << " -> " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

// A value the train schema refuses is found at its point, with the run's name, before any run.
TEST(SweepGrid, EveryPointIsResolvedWithTheTrainSchema) {
  const auto dir = scratch("grid-schema");
  const std::string preset = write_tiny_preset(dir);
  const std::string file = write_grid(dir, "preset: " + preset + "\ngrid: {method: [erl-vlm, magic], seed: [1]}\n");
  const Grid g = read_grid(file);
  auto runs = expand(g);
  const std::string e = error_of([&] { check_runs(g, runs); });
  EXPECT_NE(e.find(file + ": run tiny__method=magic__seed=1: "), std::string::npos) << e;
  EXPECT_NE(e.find("method"), std::string::npos) << e;
  // And the checks after the schema (a segment longer than an episode).
  auto long_segment = expand(read_grid(write_grid(dir, "preset: " + preset + "\ngrid: {segment: [1, 80]}\n", "seg.yaml")));
  EXPECT_NE(error_of([&] { check_runs(g, long_segment); }).find("segment"), std::string::npos);
}

// Variants: ablations that change several keys at once, each named in the run names.
TEST(SweepGrid, VariantsBundleSettingsUnderTheirName) {
  const auto dir = scratch("grid-variants");
  const std::string preset = write_tiny_preset(dir);
  const Grid g = read_grid(write_grid(dir, "preset: " + preset + "\ngrid:\n  variant:\n    - {name: base}\n"
                                           "    - {name: no-mae, reward_loss: ce}\n"
                                           "    - {name: n2, num_ratings: 2, rating_labels: [Bad, Good], teacher.thresholds: []}\n"
                                           "  seed: [1, 2]\n"));
  auto runs = expand(g);
  EXPECT_EQ(names_of(runs), (std::vector<std::string>{"tiny__variant=base__seed=1", "tiny__variant=base__seed=2",
                                                      "tiny__variant=no-mae__seed=1", "tiny__variant=no-mae__seed=2",
                                                      "tiny__variant=n2__seed=1", "tiny__variant=n2__seed=2"}));
  EXPECT_EQ(runs[0].overrides, (std::vector<std::string>{"seed=1"}));
  EXPECT_EQ(runs[5].overrides,
            (std::vector<std::string>{"num_ratings=2", "rating_labels=[Bad, Good]", "teacher.thresholds=[]", "seed=2"}));
  check_runs(g, runs);
}

// key=value on the sweep's command line joins set:, replacing the same key.
TEST(SweepGrid, CommandLineSettingsJoinSet) {
  const auto dir = scratch("grid-extra");
  const std::string preset = write_tiny_preset(dir);
  const std::string file = write_grid(dir, "preset: " + preset + "\ngrid: {seed: [1]}\nset: {num_train_steps: 200}\n");
  EXPECT_EQ(expand(read_grid(file, {"num_train_steps=100", "method=rbrl"}))[0].overrides,
            (std::vector<std::string>{"num_train_steps=100", "method=rbrl", "seed=1"}));
  EXPECT_NE(error_of([&] { read_grid(file, {"seed=3"}); }).find(file + " sweeps seed"), std::string::npos);
  EXPECT_NE(error_of([&] { read_grid(file, {"sac.lrr=3"}); }).find("sac.lrr: not a setting"), std::string::npos);
  EXPECT_NE(error_of([&] { read_grid(file, {"seed"}); }).find("key=value"), std::string::npos);
}

TEST(SweepCli, ABadGridCreatesNothing) {
  const auto dir = scratch("cli-bad");
  const std::string preset = write_tiny_preset(dir);
  for (const std::string text : {"preset: " + preset + "\ngrid: {method: [erl-vlm, magic]}\n",
                                 "preset: " + preset + "\ngrid: {sac.lrr: [1]}\n"}) {
    const std::string grid = write_grid(dir, text);
    const auto out = dir / "sweep";
    const auto r = testing::run(testing::erlvlm_binary() + " sweep --grid " + grid + " --out " + out.string(), dir);
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(grid), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out)) << text;
  }
}

// sweep.yaml: a re-run may lengthen the schedule (a key a resume may change), not change a run.
TEST(SweepRecord, ARerunMayChangeOnlyWhatAResumeMay) {
  const auto dir = scratch("record");
  const std::string preset = write_tiny_preset(dir);
  const auto out = dir / "sweep";
  const Grid g = read_grid(write_grid(dir, "preset: " + preset + "\ngrid: {seed: [1, 2]}\n"));
  auto runs = expand(g);
  check_runs(g, runs);
  write_sweep_file(out, merge_sweep_file(out, g.file, runs));
  const SweepFile back = read_sweep_file(out);
  ASSERT_EQ(back.runs.size(), 2u);
  EXPECT_EQ(back.runs[1].name, runs[1].name);
  EXPECT_EQ(back.runs[1].overrides, runs[1].overrides);
  EXPECT_EQ(back.runs[1].num_train_steps, 300);

  const Grid longer = read_grid(write_grid(dir, "preset: " + preset + "\ngrid: {seed: [1, 2, 3]}\nset: {num_train_steps: 400}\n",
                                           "longer.yaml"));
  const SweepFile merged = merge_sweep_file(out, longer.file, expand(longer));
  ASSERT_EQ(merged.runs.size(), 3u);
  EXPECT_EQ(merged.runs[0].overrides, (std::vector<std::string>{"num_train_steps=400", "seed=1"}));

  const Grid other = read_grid(write_grid(dir, "preset: " + preset + "\ngrid: {seed: [1]}\nset: {method: rbrl}\n", "other.yaml"));
  const std::string e = error_of([&] { merge_sweep_file(out, other.file, expand(other)); });
  EXPECT_NE(e.find("run tiny__seed=1"), std::string::npos) << e;
  EXPECT_NE(e.find("method=rbrl"), std::string::npos) << e;
}

}  // namespace
}  // namespace erlvlm::sweep
