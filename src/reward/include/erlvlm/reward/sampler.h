#pragma once
// Mini-batch orders over a rating dataset for one pass of reward learning.
#include <cstdint>
#include <random>
#include <vector>

namespace erlvlm::reward {

using Batches = std::vector<std::vector<int64_t>>;

// A random permutation cut into batches of `batch_size` (the last may be smaller).
Batches uniform_batches(int64_t dataset_size, int64_t batch_size, std::mt19937_64& rng);

// Stratified batches (ERL-VLM): with B = ceil(N / batch_size) batches, each of the first B-1
// takes floor(count_i / B) samples of every class i, then tops up with one more sample from
// each class that still has a remainder, minority classes first, then fills from the majority
// class; what is left forms the last batch(es). So every batch holds every class that has at
// least B samples, and a rare class is spread one per batch instead of clumping.
// Every index appears exactly once; no batch exceeds batch_size.
Batches stratified_batches(const std::vector<int64_t>& labels, int64_t num_classes,
                           int64_t batch_size, std::mt19937_64& rng);

}  // namespace erlvlm::reward
