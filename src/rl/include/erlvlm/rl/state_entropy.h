#pragma once
// PEBBLE's intrinsic reward for unsupervised pre-training: the distance from a state to its
// k-th nearest neighbour among the stored states (a particle estimate of state entropy).
#include <torch/torch.h>

namespace erlvlm::rl {

// Distance of each row of `queries` [B, D] to its k-th nearest neighbour among `reference`
// [N, D], counting the query itself if it is in the reference set (PEBBLE's kthvalue(k + 1)).
// Distances come from one matrix product (|q|^2 + |r|^2 - 2 q.r), in chunks of the reference
// set, keeping a running k+1 smallest: memory B x chunk, not B x N x D.
torch::Tensor knn_distance(const torch::Tensor& queries, const torch::Tensor& reference, int64_t k,
                           int64_t chunk = 16384);

// Running standard deviation (Chan et al.'s parallel update) for normalising the intrinsic
// reward. (The reference's running mean adds batch_count / total instead of multiplying the
// delta by it; only the std is used, and it is computed correctly here.)
class RunningStd {
 public:
  void update(const torch::Tensor& x);
  double std() const;
  double mean = 0, var = 1, count = 1e-4;
};

}  // namespace erlvlm::rl
