#include "erlvlm/rl/state_entropy.h"

#include <cmath>

#include "erlvlm/rl/dense.h"

namespace erlvlm::rl {

torch::Tensor knn_distance(const torch::Tensor& queries, const torch::Tensor& reference, int64_t k,
                           int64_t chunk) {
  torch::NoGradGuard no_grad;
  const int64_t n = reference.size(0);
  const int64_t keep = std::min<int64_t>(k + 1, n);
  auto q2 = queries.pow(2).sum(1, true);  // [B,1]
  torch::Tensor best;                      // [B, keep] smallest squared distances so far
  for (int64_t start = 0; start < n; start += chunk) {
    auto r = reference.slice(0, start, std::min(n, start + chunk));
    auto d2 = q2 + r.pow(2).sum(1).unsqueeze(0);  // |q|^2 + |r|^2 - 2 q.r
    sgemm(queries, r.t(), d2, -2.0f, 1.0f);
    auto merged = best.defined() ? torch::cat({best, d2}, 1) : d2;
    best = std::get<0>(merged.topk(std::min<int64_t>(keep, merged.size(1)), 1, /*largest=*/false));
  }
  auto kth = best.select(1, best.size(1) - 1);
  return kth.clamp_min(0).sqrt();
}

void RunningStd::update(const torch::Tensor& x) {
  const double n = static_cast<double>(x.numel());
  if (n == 0) return;
  const double batch_mean = x.mean().item<double>();
  const double batch_var = n > 1 ? x.var().item<double>() : 0.0;
  const double delta = batch_mean - mean;
  const double total = count + n;
  mean += delta * n / total;
  var = (var * count + batch_var * n + delta * delta * count * n / total) / total;
  count = total;
}

double RunningStd::std() const { return std::sqrt(var); }

}  // namespace erlvlm::rl
