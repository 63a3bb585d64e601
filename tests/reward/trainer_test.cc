#include "erlvlm/reward/trainer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>

#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/example_dataset.h"
#include "erlvlm/core/system.h"
#include "test_util.h"

namespace erlvlm::reward {
namespace {
using erlvlm::testing::scratch_dir;

double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  auto ranks = [](const std::vector<double>& v) {
    std::vector<size_t> order(v.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](size_t i, size_t j) { return v[i] < v[j]; });
    std::vector<double> r(v.size());
    for (size_t k = 0; k < order.size(); ++k) r[order[k]] = static_cast<double>(k);
    return r;
  };
  auto ra = ranks(a), rb = ranks(b);
  double n = static_cast<double>(a.size()), d2 = 0;
  for (size_t i = 0; i < a.size(); ++i) d2 += (ra[i] - rb[i]) * (ra[i] - rb[i]);
  return 1 - 6 * d2 / (n * (n * n - 1));
}

std::vector<double> to_vector(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

// The integration test of the issue: imbalanced, partly wrong labels on images whose true
// value is known; the learned reward must rank held-out images by that value. Also with the
// convolutions in bfloat16 (reward_fit_precision=bf16).
class RewardFitPrecision : public ::testing::TestWithParam<bool> {};

TEST_P(RewardFitPrecision, LearnedRewardRanksHeldOutImagesByTheirTrueValue) {
  if (GetParam() && !cpu_has_native_bf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  ExampleDatasetOptions train_opts;
  train_opts.count = 500;
  train_opts.image_size = 71;  // a size the CNN reads whole (covered_image_size)
  train_opts.noise = 0.15;
  // Per precision: ctest runs the two instances at once.
  const std::string tag = GetParam() ? "_bf16" : "_fp32";
  auto train_dir = scratch_dir("fit_train" + tag);
  auto items = write_example_dataset(train_dir, train_opts);
  int64_t wrong = std::count_if(items.begin(), items.end(), [](auto& i) { return i.rating != i.true_rating; });
  EXPECT_GT(wrong, 30);  // the labels really are noisy
  ExampleDatasetOptions held_opts = train_opts;
  held_opts.count = 150;
  held_opts.seed = 99;
  auto held_dir = scratch_dir("fit_held" + tag);
  auto held = write_example_dataset(held_dir, held_opts);

  auto data = load_rating_dataset(train_dir);
  auto counts = data.class_counts();
  EXPECT_GT(counts[0], 2 * counts[2]);  // imbalanced
  RatedSegments segments{load_frames(data, 71), data.labels(), 3};
  auto held_data = load_rating_dataset(held_dir);
  auto held_frames = load_frames(held_data, 71).select(1, 0);
  std::vector<double> truth;
  for (auto& h : held) truth.push_back(h.value);

  NetSpec spec;
  spec.image_size = 71;
  FitSettings settings;  // ERL-VLM defaults: MAE, stratified, class weights
  settings.batch_size = 64;
  settings.max_passes = 20;
  settings.acc_stop = 2.0;  // no early stop
  settings.bf16 = GetParam();
  RewardEnsemble ensemble(spec, 1);
  double before = spearman(to_vector(ensemble.mean_rewards(held_frames)), truth);
  RewardTrainer trainer(ensemble, settings);
  auto summary = trainer.fit(segments);
  ASSERT_EQ(summary.passes.size(), 20u);
  double after = spearman(to_vector(ensemble.mean_rewards(held_frames)), truth);
  EXPECT_GT(after, 0.6) << "rank correlation before training " << before;
  EXPECT_GT(summary.last().accuracy, summary.passes.front().accuracy);
  EXPECT_EQ(summary.last().class_counts, counts);
}
INSTANTIATE_TEST_SUITE_P(Fp32AndBf16, RewardFitPrecision, ::testing::Values(false, true),
                         [](const auto& info) { return info.param ? "bf16" : "fp32"; });

// Segments of 3 steps whose rating depends on the sum of their steps' values: the per-step
// reward must come out monotone in the value (the return is the sum over the segment).
TEST(RewardFit, SegmentsLongerThanOneStepLearnPerStepRewards) {
  torch::manual_seed(4);
  const int64_t n = 600, h = 3;
  auto x = torch::rand({n, h, 1});
  auto sums = x.sum({1, 2});
  std::vector<int64_t> labels(n);
  for (int64_t i = 0; i < n; ++i) {
    double s = sums[i].item<double>();
    labels[i] = s < 1.2 ? 0 : s < 1.8 ? 1 : 2;
  }
  NetSpec spec;
  spec.kind = NetKind::Mlp;
  spec.input_dim = 1;
  spec.hidden = 32;
  spec.layers = 2;
  FitSettings settings;
  settings.batch_size = 128;
  settings.max_passes = 40;
  settings.acc_stop = 2.0;
  settings.lr = 3e-3;
  RewardEnsemble ensemble(spec, 2);
  RewardTrainer trainer(ensemble, settings);
  trainer.fit({x, labels, 3});
  auto probe = torch::linspace(0, 1, 50).unsqueeze(1);
  std::vector<double> values = to_vector(probe.squeeze(1));
  EXPECT_GT(spearman(to_vector(ensemble.mean_rewards(probe)), values), 0.9);
}

TEST(RewardFit, StopsEarlyOnceAccurateEnough) {
  auto x = torch::rand({64, 1, 2});
  std::vector<int64_t> labels(64);
  for (int i = 0; i < 64; ++i) labels[i] = i % 2;
  NetSpec spec;
  spec.kind = NetKind::Mlp;
  spec.input_dim = 2;
  FitSettings settings;
  settings.acc_stop = -1;  // any accuracy is enough
  settings.least_passes = 2;
  RewardEnsemble ensemble(spec);
  RewardTrainer trainer(ensemble, settings);
  auto summary = trainer.fit({x, labels, 2});
  EXPECT_TRUE(summary.stopped_early);
  EXPECT_EQ(summary.passes.size(), 4u);  // the first pass index above least_passes is 3
}

TEST(RewardFit, SameSeedSameModel) {
  auto x = torch::rand({100, 1, 4});
  std::vector<int64_t> labels(100);
  for (int i = 0; i < 100; ++i) labels[i] = x[i][0][0].item<double>() > 0.5;
  auto run = [&] {
    NetSpec spec;
    spec.kind = NetKind::Mlp;
    spec.input_dim = 4;
    FitSettings settings;
    settings.max_passes = 3;
    settings.batch_size = 16;
    RewardEnsemble ensemble(spec, 7);
    RewardTrainer trainer(ensemble, settings);
    trainer.fit({x, labels, 2});
    return ensemble.mean_rewards(x.select(1, 0));
  };
  EXPECT_TRUE(torch::equal(run(), run()));
}

TEST(PreferenceFit, LearnsFromPairwiseAnswersAndSkipsUnsure) {
  torch::manual_seed(5);
  const int64_t n = 400;
  auto a = torch::rand({n, 1, 1}), b = torch::rand({n, 1, 1});
  std::vector<int64_t> preferred(n);
  for (int64_t i = 0; i < n; ++i) {
    double d = a[i][0][0].item<double>() - b[i][0][0].item<double>();
    preferred[i] = std::abs(d) < 0.05 ? -1 : d > 0 ? 0 : 1;
  }
  NetSpec spec;
  spec.kind = NetKind::Mlp;
  spec.input_dim = 1;
  spec.hidden = 32;
  FitSettings settings;
  settings.loss = LossKind::CrossEntropy;
  settings.batch_size = 64;
  settings.lr = 3e-3;
  RewardEnsemble ensemble(spec, 3);
  RewardTrainer trainer(ensemble, settings);
  PassStats stats;
  for (int pass = 0; pass < 20; ++pass) stats = trainer.train_preference_pass(a, b, preferred);
  int64_t unsure = std::count(preferred.begin(), preferred.end(), -1);
  EXPECT_EQ(stats.class_counts[0] + stats.class_counts[1], n - unsure);
  EXPECT_GT(stats.accuracy, 0.9);
  auto probe = torch::linspace(0, 1, 30).unsqueeze(1);
  EXPECT_GT(spearman(to_vector(ensemble.mean_rewards(probe)), to_vector(probe.squeeze(1))), 0.9);

  // fit_preferences stops as fit() does: after least_reward_update, once accuracy passes the bar.
  settings.max_passes = 10;
  settings.least_passes = 1;
  settings.acc_stop = 0.5;
  RewardEnsemble fresh(spec, 4);
  RewardTrainer stopping(fresh, settings);
  auto summary = stopping.fit_preferences(a, b, preferred);
  EXPECT_TRUE(summary.stopped_early);
  EXPECT_EQ(summary.passes.size(), 3u);  // passes 0 and 1 may not stop; pass 2 (accuracy > 0.5) does
  settings.acc_stop = 1.1;  // never reached: every pass runs
  RewardEnsemble other(spec, 5);
  RewardTrainer all(other, settings);
  EXPECT_EQ(all.fit_preferences(a, b, preferred).passes.size(), 10u);
}

}  // namespace
}  // namespace erlvlm::reward
