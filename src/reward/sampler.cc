#include "erlvlm/reward/sampler.h"

#include <algorithm>
#include <numeric>

namespace erlvlm::reward {

Batches uniform_batches(int64_t n, int64_t batch_size, std::mt19937_64& rng) {
  std::vector<int64_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  Batches batches;
  for (int64_t start = 0; start < n; start += batch_size)
    batches.emplace_back(order.begin() + start, order.begin() + std::min(n, start + batch_size));
  return batches;
}

Batches stratified_batches(const std::vector<int64_t>& labels, int64_t num_classes,
                           int64_t batch_size, std::mt19937_64& rng) {
  const int64_t n = static_cast<int64_t>(labels.size());
  if (n == 0) return {};
  std::vector<std::vector<int64_t>> pool(num_classes);
  for (int64_t i = 0; i < n; ++i) pool[labels[i]].push_back(i);
  for (auto& p : pool) std::shuffle(p.begin(), p.end(), rng);

  const int64_t num_batches = (n + batch_size - 1) / batch_size;
  std::vector<int64_t> count(num_classes), per_batch(num_classes), remainder(num_classes);
  for (int64_t c = 0; c < num_classes; ++c) {
    count[c] = static_cast<int64_t>(pool[c].size());
    per_batch[c] = count[c] / num_batches;
    remainder[c] = count[c] - per_batch[c] * num_batches;
  }
  std::vector<int64_t> by_size(num_classes);  // classes, fewest samples first
  std::iota(by_size.begin(), by_size.end(), 0);
  std::stable_sort(by_size.begin(), by_size.end(),
                   [&](int64_t a, int64_t b) { return count[a] < count[b]; });
  const int64_t majority = by_size.back();

  std::vector<size_t> next(num_classes, 0);  // cursor into each class's shuffled pool
  auto take = [&](int64_t c, int64_t k, std::vector<int64_t>& batch) {
    k = std::min<int64_t>(k, static_cast<int64_t>(pool[c].size() - next[c]));
    for (int64_t j = 0; j < k; ++j) batch.push_back(pool[c][next[c]++]);
  };

  Batches batches;
  for (int64_t b = 0; b + 1 < num_batches; ++b) {
    std::vector<int64_t> batch;
    for (int64_t c : by_size) take(c, per_batch[c], batch);
    for (int64_t c : by_size) {  // one more from each class with a remainder, minority first
      if (static_cast<int64_t>(batch.size()) >= batch_size) break;
      if (remainder[c] > 0) {
        take(c, 1, batch);
        --remainder[c];
      }
    }
    take(majority, batch_size - static_cast<int64_t>(batch.size()), batch);
    std::shuffle(batch.begin(), batch.end(), rng);
    batches.push_back(std::move(batch));
  }
  // The rest, cut to batch_size (normally a single last batch).
  std::vector<int64_t> rest;
  for (int64_t c : by_size) take(c, n, rest);
  std::shuffle(rest.begin(), rest.end(), rng);
  for (size_t start = 0; start < rest.size(); start += batch_size)
    batches.emplace_back(rest.begin() + start,
                         rest.begin() + std::min(rest.size(), start + batch_size));
  return batches;
}

}  // namespace erlvlm::reward
