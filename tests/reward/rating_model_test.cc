#include "erlvlm/reward/rating_model.h"

#include <gtest/gtest.h>

#include <cmath>

namespace erlvlm::reward {
namespace {

torch::Tensor f64(std::vector<double> v) { return torch::tensor(v, torch::kFloat64); }
torch::Tensor i64(std::vector<int64_t> v) { return torch::tensor(v, torch::kInt64); }

void expect_values(const torch::Tensor& t, std::vector<double> expected, double tol = 1e-9) {
  ASSERT_EQ(t.numel(), static_cast<int64_t>(expected.size()));
  auto c = t.to(torch::kFloat64).contiguous();
  for (size_t i = 0; i < expected.size(); ++i)
    EXPECT_NEAR(c[i].item<double>(), expected[i], tol) << "at " << i;
}

TEST(Boundaries, FollowTheBatchLabelCounts) {
  // counts (2,1,2): upper bounds are the 2nd and 3rd smallest normalised returns.
  auto b = class_boundaries(f64({0.9, 0.0, 0.5, 1.0, 0.2}), i64({2, 0, 1, 2, 0}), 3);
  expect_values(b, {0.0, 0.2, 0.5, 1.0});
}

TEST(Boundaries, AbsentMiddleClassHasZeroWidth) {
  auto b = class_boundaries(f64({0.0, 0.2, 0.5, 0.9, 1.0}), i64({0, 0, 2, 2, 2}), 3);
  expect_values(b, {0.0, 0.2, 0.2, 1.0});
}

TEST(Boundaries, AbsentLowestClassesSitAtZeroNotAtTheMaximum) {
  // counts (0,1,4): the reference would read sorted[-1] = 1.0 for class 0's upper bound.
  auto b = class_boundaries(f64({0.0, 0.3, 0.6, 0.8, 1.0}), i64({1, 2, 2, 2, 2}), 3);
  expect_values(b, {0.0, 0.0, 0.0, 1.0});
}

TEST(Boundaries, TiedReturns) {
  auto b = class_boundaries(f64({0.0, 0.0, 1.0, 1.0}), i64({0, 1, 1, 1}), 3);
  expect_values(b, {0.0, 0.0, 1.0, 1.0});
}

TEST(RatingModel, NormalisesWithinTheBatch) {
  expect_values(normalise_returns(f64({2, 4, 6})), {0.0, 0.5, 1.0}, 1e-6);
  expect_values(normalise_returns(f64({3, 3})), {0.0, 0.0});  // constant batch: no NaN
}

TEST(RatingModel, LogitsMatchEquationOne) {
  // Returns 0..10 so the normalised values are r/10; labels (0,0,1,1,1,2...) give bounds.
  auto returns = f64({1, 0, 2, 5, 10});  // normalised 0.1, 0, 0.2, 0.5, 1
  auto labels = i64({0, 0, 1, 1, 2});    // counts (2,2,1): bounds 0, 0.1, 0.5, 1
  auto logits = rating_logits(returns, labels, 3, 30.0);
  ASSERT_EQ(logits.size(0), 5);
  ASSERT_EQ(logits.size(1), 3);
  // Sample 2 (R~ = 0.2): -30 (0.2-0)(0.2-0.1) = -0.6; -30 (0.2-0.1)(0.2-0.5) = 0.9;
  // -30 (0.2-0.5)(0.2-1) = -7.2
  expect_values(logits[2], {-0.6, 0.9, -7.2}, 1e-4);
}

TEST(Losses, ValuesOnOneSample) {
  auto logits = f64({0.3, -1.2, -10.8}).unsqueeze(0);
  auto label = i64({0});
  double e0 = std::exp(0.3), e1 = std::exp(-1.2), e2 = std::exp(-10.8), z = e0 + e1 + e2;
  double p0 = e0 / z, p1 = e1 / z, p2 = e2 / z;
  EXPECT_NEAR(rating_loss(logits, label, LossKind::Mae, 0).item<double>(), (1 - p0) + p1 + p2, 1e-9);
  EXPECT_NEAR(rating_loss(logits, label, LossKind::CrossEntropy, 0).item<double>(), -std::log(p0), 1e-9);
  double r = 0.1;
  double ls = -((1 - r + r / 3) * std::log(p0) + r / 3 * std::log(p1) + r / 3 * std::log(p2));
  EXPECT_NEAR(rating_loss(logits, label, LossKind::CrossEntropyLabelSmoothing, r).item<double>(), ls, 1e-9);
}

TEST(Losses, WeightedMeanOverSamples) {
  auto logits = f64({2, 0, 0, 0, 2, 0}).view({2, 3});
  auto labels = i64({0, 0});
  auto each = [&](int i) {
    return rating_loss(logits[i].unsqueeze(0), labels.slice(0, i, i + 1), LossKind::Mae, 0).item<double>();
  };
  auto w = f64({1, 3});
  EXPECT_NEAR(rating_loss(logits, labels, LossKind::Mae, 0, w).item<double>(),
              (each(0) + 3 * each(1)) / 4, 1e-9);
  EXPECT_NEAR(rating_loss(logits, labels, LossKind::Mae, 0).item<double>(), (each(0) + each(1)) / 2, 1e-9);
}

TEST(Losses, GradientRaisesUnderratedAndLowersOverratedSegments) {
  // Normalised (0, .3, .6, 1); counts (2,0,2) -> class 0 = [0,.3], class 2 = [.3,1].
  // Segment 1 is rated Good but sits at the boundary; segment 2 is Bad but inside Good's range.
  for (LossKind kind : {LossKind::Mae, LossKind::CrossEntropy, LossKind::CrossEntropyLabelSmoothing}) {
    auto returns = f64({0.0, 0.3, 0.6, 1.0}).requires_grad_(true);
    auto labels = i64({0, 2, 0, 2});
    auto loss = rating_loss(rating_logits(returns, labels, 3, 30.0), labels, kind, 0.1);
    loss.backward();
    auto g = returns.grad();
    EXPECT_LT(g[1].item<double>(), 0) << loss_kind_name(kind) << ": Good segment should go up";
    EXPECT_GT(g[2].item<double>(), 0) << loss_kind_name(kind) << ": Bad segment should go down";
  }
}

TEST(ClassWeights, InverseFrequencyNormalisedToTheLargestClass) {
  auto w = class_weights({6, 3, 1});  // (4/10, 7/10, 9/10) / (4/10)
  ASSERT_EQ(w.size(), 3u);
  EXPECT_NEAR(w[0], 1.0, 1e-12);
  EXPECT_NEAR(w[1], 1.75, 1e-12);
  EXPECT_NEAR(w[2], 2.25, 1e-12);
  EXPECT_EQ(class_weights({5, 0, 5}), (std::vector<double>{1, 1, 1}));  // a class absent
}

TEST(Preference, BradleyTerryCrossEntropy) {
  auto loss = preference_loss(f64({1.0}), f64({0.0}), i64({0}), LossKind::CrossEntropy);
  EXPECT_NEAR(loss.item<double>(), std::log(1 + std::exp(-1.0)), 1e-9);
  auto ra = f64({0.0}).requires_grad_(true);
  auto rb = f64({0.0}).requires_grad_(true);
  preference_loss(ra, rb, i64({1}), LossKind::CrossEntropy).backward();
  EXPECT_GT(ra.grad().item<double>(), 0);  // the preferred one (b) goes up, a goes down
  EXPECT_LT(rb.grad().item<double>(), 0);
}

}  // namespace
}  // namespace erlvlm::reward
