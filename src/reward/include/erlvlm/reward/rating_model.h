#pragma once
// The rating model of the paper's eq. 1 and the losses of eqs. 2-3.
//
// In a batch, each segment's predicted return R is min-max normalised to R~ in [0, 1]. Class
// boundaries 0 = b_0 <= b_1 <= ... <= b_n = 1 are chosen so that the batch's label counts are
// reproduced: with the normalised returns sorted ascending and C_i = (number of labels <= i),
// b_{i+1} = sorted[C_i - 1] (or 0 when C_i = 0, i.e. when every class up to i is absent; the
// reference indexes sorted[-1] there, which is the maximum: a bug). The boundaries are
// constants for the gradient, as in the reference. Class i's logit is
//   -k (R~ - b_i)(R~ - b_{i+1})
// positive inside the class's interval; P = softmax over classes.
#include <torch/torch.h>

#include <vector>

#include "erlvlm/reward/config.h"

namespace erlvlm::reward {

// Boundaries b_0..b_n (n+1 values) for normalised returns `normalised` [B] and labels [B].
torch::Tensor class_boundaries(const torch::Tensor& normalised, const torch::Tensor& labels,
                               int64_t num_classes);

// Min-max normalisation within the batch (eps 1e-6 as in the reference; a constant batch maps
// to 0).
torch::Tensor normalise_returns(const torch::Tensor& returns);

// Logits [B, n] of the rating model for predicted segment returns [B] and labels [B] (int64).
torch::Tensor rating_logits(const torch::Tensor& returns, const torch::Tensor& labels,
                            int64_t num_classes, double softmax_temp);

// Per-class weights w_i = (N - count_i) / N divided by their minimum, from the whole dataset's
// counts; all ones when some class is absent (as in the reference).
std::vector<double> class_weights(const std::vector<int64_t>& counts);

// Loss over a batch: mean over samples of the per-sample loss, or the weighted mean
// sum_j w_j l_j / sum_j w_j when `sample_weights` is defined.
//   Mae:  l = sum_i |onehot_i - P_i|               (paper eq. 3; the reference's unweighted
//                                                   F.l1_loss also divides by n: a constant)
//   CE:   l = -log P_y                              (eq. 2)
//   CE-LS: l = -sum_i t_i log P_i, t = (1 - r) onehot + r / n
torch::Tensor rating_loss(const torch::Tensor& logits, const torch::Tensor& labels, LossKind kind,
                          double label_smoothing, const torch::Tensor& sample_weights = {});

// Bradley-Terry preference model (RL-VLM-F): logits [B, 2] = (R_a, R_b); `preferred` [B] is 0
// or 1 (the better segment); unsure answers must be dropped before.
torch::Tensor preference_logits(const torch::Tensor& returns_a, const torch::Tensor& returns_b);
torch::Tensor preference_loss(const torch::Tensor& returns_a, const torch::Tensor& returns_b,
                              const torch::Tensor& preferred, LossKind kind,
                              double label_smoothing = 0.0);

}  // namespace erlvlm::reward
