#include "erlvlm/rl/state_entropy.h"

#include <algorithm>
#include <cmath>

#include "erlvlm/rl/dense.h"

namespace erlvlm::rl {

torch::Tensor knn_distance(const torch::Tensor& queries, const torch::Tensor& reference, int64_t k,
                           int64_t chunk) {
  torch::NoGradGuard no_grad;
  const int64_t n = reference.size(0), b = queries.size(0);
  const int64_t keep = std::min<int64_t>(k + 1, n);
  // Buffers reused from call to call: `buffer` holds [B, the k+1 smallest so far | a chunk's
  // distances], contiguous at each chunk's width (topk reads it whole, as it read torch::cat's).
  // Tensors sized by the stored states, which grow every step, had left libtorch's block
  // cache (compute/cpu_memory.h) full of freed blocks that no later, larger call fits: ~4 GB
  // of the PEBBLE phase's resident memory.
  thread_local torch::Tensor buffer, squares;  // squares: a chunk's elements squared
  if (!buffer.defined() || buffer.numel() < b * (k + 1 + chunk)) buffer = torch::empty({b * (k + 1 + chunk)});
  if (!squares.defined() || squares.numel() < chunk * reference.size(1)) squares = torch::empty({chunk * reference.size(1)});
  auto q2 = queries.pow(2).sum(1, true);  // [B,1]
  torch::Tensor smallest;                  // [B, <= k+1] smallest squared distances so far
  for (int64_t start = 0; start < n; start += chunk) {
    const int64_t m = std::min(n, start + chunk) - start, best = smallest.defined() ? smallest.size(1) : 0;
    auto merged = buffer.narrow(0, 0, b * (best + m)).view({b, best + m});
    if (best > 0) merged.narrow(1, 0, best).copy_(smallest);
    auto r = reference.slice(0, start, start + m);
    auto r_squared = squares.narrow(0, 0, r.numel()).view(r.sizes());
    torch::pow_out(r_squared, r, 2);
    auto d2 = merged.narrow(1, best, m);
    torch::add_out(d2, q2, r_squared.sum(1).unsqueeze(0));  // |q|^2 + |r|^2 - 2 q.r
    sgemm(queries, r.t(), d2, -2.0f, 1.0f);
    smallest = std::get<0>(merged.topk(std::min<int64_t>(keep, best + m), 1, /*largest=*/false));
  }
  auto kth = smallest.select(1, smallest.size(1) - 1);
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
