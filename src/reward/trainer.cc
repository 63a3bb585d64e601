#include "erlvlm/reward/trainer.h"

#include <ATen/autocast_mode.h>

#include <cmath>
#include <limits>

#include "erlvlm/core/error.h"
#include "erlvlm/reward/rating_model.h"
#include "erlvlm/reward/sampler.h"

namespace erlvlm::reward {

namespace {
// CPU autocast to bfloat16 on this thread while it lives (autocast state is per thread, and a
// split batch runs its halves on two): convolutions and the head compute in bf16 on bf16 copies
// of the float weights, their gradients flow back into the float weights.
struct Bf16Autocast {
  explicit Bf16Autocast(bool on) : on(on) {
    if (!on) return;
    was_enabled = at::autocast::is_cpu_enabled();
    was_dtype = at::autocast::get_autocast_cpu_dtype();
    at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
    at::autocast::set_cpu_enabled(true);
    at::autocast::increment_nesting();
  }
  ~Bf16Autocast() {
    if (!on) return;
    if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
    at::autocast::set_cpu_enabled(was_enabled);
    at::autocast::set_autocast_cpu_dtype(was_dtype);
  }
  Bf16Autocast(const Bf16Autocast&) = delete;
  Bf16Autocast& operator=(const Bf16Autocast&) = delete;
  bool on, was_enabled = false;
  at::ScalarType was_dtype = at::kBFloat16;
};
}  // namespace

RewardTrainer::RewardTrainer(RewardEnsemble& ensemble, const FitSettings& settings)
    : ensemble_(ensemble),
      settings_(settings),
      optimizer_(ensemble.parameters(),
                 torch::optim::AdamOptions(settings.lr).betas(std::make_tuple(0.9, 0.999))),
      rng_(settings.seed) {}

torch::Tensor RewardTrainer::segment_returns(int64_t member, const torch::Tensor& frames,
                                             const std::vector<int64_t>& idx) {
  // frames [N, H, ...] -> the batch's frames [B*H, ...] -> per-frame rewards -> sum over H.
  const int64_t b = static_cast<int64_t>(idx.size()), h = frames.size(1);
  torch::Tensor input;
  const bool bf16 = settings_.bf16 && frames.scalar_type() == torch::kUInt8;
  if (frames.scalar_type() == torch::kUInt8) {
    // Gathered, scaled, channels-last in one pass (bf16 directly: autocast would cast it again).
    image_input(frames, idx.data(), 0, b, input, true, bf16 ? torch::kBFloat16 : torch::kFloat32,
                ensemble_.input_size());
  } else {
    input = frames.index_select(0, torch::tensor(idx, torch::kInt64)).flatten(0, 1);
  }
  Bf16Autocast autocast(bf16);
  return ensemble_.member_rewards(member, input).to(torch::kFloat32).view({b, h}).sum(1);
}

double RewardTrainer::step(const RatedSegments& data,
                           const std::vector<std::vector<int64_t>>& member_batches,
                           const std::vector<double>& weights, PassStats* stats) {
  optimizer_.zero_grad();
  double total = 0;
  const int64_t n = data.num_classes;
  for (int64_t m = 0; m < ensemble_.size(); ++m) {
    const auto& idx = member_batches[m];
    if (idx.empty()) continue;
    std::vector<int64_t> batch_labels(idx.size());
    std::vector<float> batch_weights(idx.size());
    for (size_t j = 0; j < idx.size(); ++j) {
      batch_labels[j] = data.labels[idx[j]];
      batch_weights[j] = weights.empty() ? 1.0f : static_cast<float>(weights[batch_labels[j]]);
    }
    auto labels = torch::tensor(batch_labels, torch::kInt64);
    // With 2+ compute threads the CNN's batch is split in halves, one per core (each half's
    // forward and backward on its own thread with one OpenMP thread): the loss couples the
    // whole batch (return normalisation), so it is computed on the joined returns, and its
    // gradient with respect to each half's returns is sent back down that half's graph.
    // The same maths; the parameter gradients are summed in another order.
    const bool split = ensemble_.spec().kind == NetKind::Cnn && idx.size() >= 2 &&
                       torch::get_num_threads() >= 2;
    torch::Tensor returns;
    std::vector<torch::Tensor> half_returns, half_leaves;
    if (split) {
      const size_t mid = idx.size() / 2;
      const std::vector<int64_t> halves[2] = {std::vector<int64_t>(idx.begin(), idx.begin() + mid),
                                              std::vector<int64_t>(idx.begin() + mid, idx.end())};
      half_returns.resize(2);
      compute::run_per_core(2, [&](int64_t k) { half_returns[k] = segment_returns(m, data.frames, halves[k]); });
      for (auto& r : half_returns) half_leaves.push_back(r.detach().requires_grad_());
      returns = torch::cat(half_leaves);
    } else {
      returns = segment_returns(m, data.frames, idx);
    }
    auto logits = rating_logits(returns, labels, n, settings_.softmax_temp);
    torch::Tensor w;
    if (!weights.empty()) w = torch::tensor(batch_weights, torch::kFloat32);
    auto loss = rating_loss(logits, labels, settings_.loss, settings_.label_smoothing, w);
    // Backward member by member: the gradient of the summed loss, at a third of the memory.
    if (split) {
      auto grads = torch::autograd::grad({loss}, half_leaves);
      compute::run_per_core(2, [&](int64_t k) { half_returns[k].backward(grads[k]); });
    } else {
      loss.backward();
    }
    total += loss.item<double>();
    if (stats) {
      auto predicted = logits.argmax(1);
      auto correct = (predicted == labels).to(torch::kInt64);
      auto ca = correct.accessor<int64_t, 1>();
      for (size_t j = 0; j < idx.size(); ++j) {
        stats->class_accuracy[batch_labels[j]] += ca[j];
        stats->accuracy += ca[j];
      }
    }
  }
  optimizer_.step();
  return total;
}

PassStats RewardTrainer::train_pass(const RatedSegments& data) {
  const int64_t n = data.num_classes;
  const int64_t size = static_cast<int64_t>(data.labels.size());
  if (size == 0) throw Error("no rated segments to learn from");
  if (data.frames.size(0) != size) throw Error("internal: frames and labels differ in count");
  ensemble_.train_mode(true);

  PassStats stats;
  stats.class_counts.assign(n, 0);
  for (auto y : data.labels) {
    if (y < 0 || y >= n) throw Error("rating " + std::to_string(y) + " outside 0.." + std::to_string(n - 1));
    ++stats.class_counts[y];
  }
  stats.class_accuracy.assign(n, 0.0);
  std::vector<double> weights;
  if (settings_.class_weights) weights = class_weights(stats.class_counts);

  // Each member its own order, as in the reference (decorrelates the ensemble).
  std::vector<Batches> orders;
  for (int64_t m = 0; m < ensemble_.size(); ++m)
    orders.push_back(settings_.stratify
                         ? stratified_batches(data.labels, n, settings_.batch_size, rng_)
                         : uniform_batches(size, settings_.batch_size, rng_));
  size_t steps = 0;
  for (const auto& o : orders) steps = std::max(steps, o.size());
  double loss_sum = 0;
  for (size_t s = 0; s < steps; ++s) {
    std::vector<std::vector<int64_t>> member_batches(ensemble_.size());
    for (int64_t m = 0; m < ensemble_.size(); ++m)
      if (s < orders[m].size()) member_batches[m] = orders[m][s];
    loss_sum += step(data, member_batches, weights, &stats);
  }
  stats.steps = static_cast<int64_t>(steps);
  const double members = static_cast<double>(ensemble_.size());
  stats.loss = loss_sum / (members * static_cast<double>(steps));
  stats.accuracy /= members * static_cast<double>(size);
  for (int64_t c = 0; c < n; ++c)
    stats.class_accuracy[c] = stats.class_counts[c] > 0
                                  ? stats.class_accuracy[c] / (members * stats.class_counts[c])
                                  : std::numeric_limits<double>::quiet_NaN();
  return stats;
}

FitSummary RewardTrainer::fit(const RatedSegments& data,
                              const std::function<void(int64_t, const PassStats&)>& on_pass) {
  return fit_passes([&] { return train_pass(data); }, on_pass);
}

FitSummary RewardTrainer::fit_preferences(const torch::Tensor& frames_a, const torch::Tensor& frames_b,
                                          const std::vector<int64_t>& preferred) {
  return fit_passes([&] { return train_preference_pass(frames_a, frames_b, preferred); }, {});
}

FitSummary RewardTrainer::fit_passes(const std::function<PassStats()>& pass_once,
                                     const std::function<void(int64_t, const PassStats&)>& on_pass) {
  FitSummary summary;
  for (int64_t pass = 0; pass < settings_.max_passes; ++pass) {
    summary.passes.push_back(pass_once());
    if (on_pass) on_pass(pass, summary.passes.back());
    if (summary.passes.back().accuracy > settings_.acc_stop && pass > settings_.least_passes &&
        pass + 1 < settings_.max_passes) {
      summary.stopped_early = true;
      break;
    }
  }
  return summary;
}

PassStats RewardTrainer::train_preference_pass(const torch::Tensor& frames_a,
                                               const torch::Tensor& frames_b,
                                               const std::vector<int64_t>& preferred) {
  std::vector<int64_t> usable, labels;
  for (size_t i = 0; i < preferred.size(); ++i)
    if (preferred[i] == 0 || preferred[i] == 1) usable.push_back(static_cast<int64_t>(i));
  PassStats stats;
  stats.class_counts.assign(2, 0);
  stats.class_accuracy.assign(2, 0.0);
  if (usable.empty()) throw Error("no usable preferences (all unsure)");
  for (auto i : usable) ++stats.class_counts[preferred[i]];
  ensemble_.train_mode(true);
  const int64_t size = static_cast<int64_t>(usable.size());
  double loss_sum = 0;
  std::vector<Batches> orders;
  for (int64_t m = 0; m < ensemble_.size(); ++m)
    orders.push_back(uniform_batches(size, settings_.batch_size, rng_));
  for (size_t s = 0; s < orders[0].size(); ++s) {
    optimizer_.zero_grad();
    for (int64_t m = 0; m < ensemble_.size(); ++m) {
      std::vector<int64_t> idx, y;
      for (auto k : orders[m][s]) idx.push_back(usable[k]), y.push_back(preferred[usable[k]]);
      auto target = torch::tensor(y, torch::kInt64);
      auto ra = segment_returns(m, frames_a, idx);
      auto rb = segment_returns(m, frames_b, idx);
      auto loss = preference_loss(ra, rb, target, settings_.loss, settings_.label_smoothing);
      loss.backward();
      loss_sum += loss.item<double>();
      auto correct = (preference_logits(ra, rb).argmax(1) == target).to(torch::kInt64);
      auto ca = correct.accessor<int64_t, 1>();
      for (size_t j = 0; j < y.size(); ++j) stats.class_accuracy[y[j]] += ca[j], stats.accuracy += ca[j];
    }
    optimizer_.step();
    ++stats.steps;
  }
  const double members = static_cast<double>(ensemble_.size());
  stats.loss = loss_sum / (members * stats.steps);
  stats.accuracy /= members * size;
  for (int c = 0; c < 2; ++c)
    stats.class_accuracy[c] = stats.class_counts[c] ? stats.class_accuracy[c] / (members * stats.class_counts[c])
                                                    : std::numeric_limits<double>::quiet_NaN();
  return stats;
}

}  // namespace erlvlm::reward
