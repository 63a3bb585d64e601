#include "erlvlm/reward/rating_model.h"

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::reward {

torch::Tensor normalise_returns(const torch::Tensor& returns) {
  auto lo = returns.min();
  auto hi = returns.max();
  return (returns - lo) / (hi - lo + 1e-6);
}

torch::Tensor class_boundaries(const torch::Tensor& normalised, const torch::Tensor& labels,
                               int64_t num_classes) {
  torch::NoGradGuard no_grad;
  auto sorted = std::get<0>(normalised.detach().to(torch::kFloat64).sort());
  auto counts = torch::bincount(labels.to(torch::kInt64), {}, num_classes);
  auto cumulative = counts.cumsum(0);
  auto sorted_acc = sorted.accessor<double, 1>();
  auto cum_acc = cumulative.accessor<int64_t, 1>();
  auto bounds = torch::zeros({num_classes + 1}, torch::kFloat64);
  auto b = bounds.accessor<double, 1>();
  for (int64_t i = 0; i + 1 < num_classes; ++i) {
    int64_t rank = cum_acc[i] - 1;
    b[i + 1] = rank >= 0 ? sorted_acc[rank] : 0.0;  // no sample in classes <= i: boundary at 0
  }
  b[num_classes] = 1.0;
  return bounds.to(normalised.scalar_type());
}

torch::Tensor rating_logits(const torch::Tensor& returns, const torch::Tensor& labels,
                            int64_t num_classes, double softmax_temp) {
  auto r = normalise_returns(returns).unsqueeze(1);  // [B,1]
  auto bounds = class_boundaries(r.squeeze(1), labels, num_classes);
  auto lower = bounds.slice(0, 0, num_classes).unsqueeze(0);  // [1,n]
  auto upper = bounds.slice(0, 1, num_classes + 1).unsqueeze(0);
  return -softmax_temp * (r - lower) * (r - upper);
}

std::vector<double> class_weights(const std::vector<int64_t>& counts) {
  std::vector<double> w(counts.size(), 1.0);
  int64_t total = 0;
  for (auto c : counts) total += c;
  if (total == 0 || std::any_of(counts.begin(), counts.end(), [](int64_t c) { return c == 0; }))
    return w;
  double lowest = 1e300;
  for (size_t i = 0; i < counts.size(); ++i) {
    w[i] = static_cast<double>(total - counts[i]) / total;
    lowest = std::min(lowest, w[i]);
  }
  if (lowest <= 0) return std::vector<double>(counts.size(), 1.0);  // a single class
  for (auto& x : w) x /= lowest;
  return w;
}

namespace {
torch::Tensor reduce(const torch::Tensor& per_sample, const torch::Tensor& weights) {
  if (!weights.defined()) return per_sample.mean();
  return (per_sample * weights).sum() / weights.sum();
}
}  // namespace

torch::Tensor rating_loss(const torch::Tensor& logits, const torch::Tensor& labels, LossKind kind,
                          double label_smoothing, const torch::Tensor& sample_weights) {
  const int64_t n = logits.size(1);
  auto onehot = torch::one_hot(labels.to(torch::kInt64), n).to(logits.scalar_type());
  switch (kind) {
    case LossKind::Mae: {
      auto p = torch::softmax(logits, 1);
      return reduce((onehot - p).abs().sum(1), sample_weights);
    }
    case LossKind::CrossEntropy:
      return reduce(-(onehot * torch::log_softmax(logits, 1)).sum(1), sample_weights);
    case LossKind::CrossEntropyLabelSmoothing: {
      auto target = onehot * (1.0 - label_smoothing) + label_smoothing / n;
      return reduce(-(target * torch::log_softmax(logits, 1)).sum(1), sample_weights);
    }
  }
  throw Error("unknown loss kind");
}

torch::Tensor preference_logits(const torch::Tensor& returns_a, const torch::Tensor& returns_b) {
  return torch::stack({returns_a, returns_b}, 1);
}

torch::Tensor preference_loss(const torch::Tensor& returns_a, const torch::Tensor& returns_b,
                              const torch::Tensor& preferred, LossKind kind,
                              double label_smoothing) {
  return rating_loss(preference_logits(returns_a, returns_b), preferred, kind, label_smoothing);
}

}  // namespace erlvlm::reward
