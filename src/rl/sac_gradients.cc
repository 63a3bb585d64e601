#include "erlvlm/rl/sac_gradients.h"

#include <ATen/Parallel.h>
#include <c10/util/string_utils.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <tuple>

#include "erlvlm/core/error.h"
#include "erlvlm/rl/dense.h"
#include "vector_kernels.h"

namespace erlvlm::rl {
namespace {

// Scratch slots (SacGradients::buffer). Each layer's output has its own slot; the backward
// pass alternates between two delta slots per network.
enum Slot : size_t {
  kCriticInput,
  kOnes,
  kCriticOutputGrad,
  kActorOutputGrad,
  kActionGrad,
  kCriticDelta,                      // + 0, 1
  kActorDelta = kCriticDelta + 2,    // + 0, 1
  kCriticOutput = kActorDelta + 2,   // + layer
  kActorOutput = kCriticOutput + 16  // + layer
};
constexpr size_t kMaxLayers = 16;

// One dense layer of G nets side by side, as views: w [G, in, out], b [G, 1, out], and the
// same views of its gradient buffers (undefined when no gradient is wanted).
struct Layer {
  torch::Tensor w, b, gw, gb;
};

void check_layers(const std::vector<Layer>& layers) {
  if (layers.empty() || layers.size() > kMaxLayers) throw Error("SAC: a network needs 1-16 layers");
}

// Gradient buffers like the parameters (contiguous), kept while the shapes hold.
void ensure_grads(const std::vector<torch::Tensor>& params, std::vector<torch::Tensor>& grads) {
  bool same = grads.size() == params.size();
  for (size_t i = 0; same && i < params.size(); ++i) same = grads[i].sizes() == params[i].sizes();
  if (same) return;
  grads.clear();
  for (const auto& p : params) grads.push_back(torch::empty(p.sizes(), p.options()));
}

void check_same(const torch::Tensor& a, const torch::Tensor& b) {
  if (!a.is_same(b)) throw Error("SAC: a network's parameters are not in the expected order");
}

// The twin critic's layers; parameters() lists w0, b0, w1, b1, ...
std::vector<Layer> critic_layers(TwinCritic& critic, std::vector<torch::Tensor>* grads) {
  const auto params = critic->parameters();
  if (grads) ensure_grads(params, *grads);
  std::vector<Layer> layers;
  for (size_t l = 0; l < critic->weights.size(); ++l) {
    check_same(params.at(2 * l), critic->weights[l]);
    check_same(params.at(2 * l + 1), critic->biases[l]);
    Layer layer{critic->weights[l], critic->biases[l], {}, {}};
    if (grads) layer.gw = (*grads)[2 * l], layer.gb = (*grads)[2 * l + 1];
    layers.push_back(layer);
  }
  check_layers(layers);
  return layers;
}

// The actor's nn::Linear layers as one-net layers (ActorImpl::as_group: y = x W^T + b).
std::vector<Layer> actor_layers(Actor& actor, std::vector<torch::Tensor>* grads) {
  const auto params = actor->parameters();
  if (grads) ensure_grads(params, *grads);
  std::vector<Layer> layers;
  size_t i = 0;
  for (const auto& m : actor->trunk->children()) {
    auto* lin = m->as<torch::nn::Linear>();
    if (!lin) continue;
    check_same(params.at(i), lin->weight);
    check_same(params.at(i + 1), lin->bias);
    Layer layer;
    std::tie(layer.w, layer.b) = ActorImpl::as_group(lin->weight, lin->bias);
    if (grads) std::tie(layer.gw, layer.gb) = ActorImpl::as_group((*grads)[i], (*grads)[i + 1]);
    layers.push_back(layer);
    i += 2;
  }
  check_layers(layers);
  return layers;
}

// y = y + b per row of each net, then ReLU for hidden layers. y [G, B, out], b [G, 1, out].
void add_bias(torch::Tensor& y, const torch::Tensor& b, bool relu) {
  const int64_t batch = y.size(1), out = y.size(2);
  const auto bias = b.contiguous();
  float* yp = y.data_ptr<float>();
  const float* bp = bias.data_ptr<float>();
  for (int64_t g = 0; g < y.size(0); ++g) {
    at::parallel_for(0, batch, 64, [&](int64_t lo, int64_t hi) {
      kernels::add_bias_rows(yp + (g * batch + lo) * out, bp + g * out, hi - lo, out, relu);
    });
  }
}

// ReLU's backward: the gradient survives where the layer's output is positive.
void relu_mask(torch::Tensor& grad, const torch::Tensor& output) {
  float* g = grad.data_ptr<float>();
  const float* h = output.data_ptr<float>();
  at::parallel_for(0, grad.numel(), 16384,
                   [&](int64_t lo, int64_t hi) { kernels::relu_mask(g + lo, h + lo, hi - lo); });
}

// log sqrt(2 pi), and softplus as torch computes it (linear above 20).
const float kLogSqrt2Pi = static_cast<float>(0.5 * std::log(2 * M_PI));
float softplus(float x) { return x > 20.0f ? x : std::log1p(std::exp(x)); }

// Forward through G nets on pass.input [B, in]; pass.outputs[l] gets layer l's output.
void forward(const std::vector<Layer>& layers, SacGradients::Pass& pass,
             const std::function<torch::Tensor(size_t, at::IntArrayRef)>& buffer, size_t slot) {
  const int64_t batch = pass.input.size(0);
  pass.outputs.resize(layers.size());
  for (size_t l = 0; l < layers.size(); ++l) {
    const int64_t groups = layers[l].w.size(0);
    auto y = buffer(slot + l, {groups, batch, layers[l].w.size(2)});
    for (int64_t g = 0; g < groups; ++g) {
      auto yg = y[g];
      sgemm(l == 0 ? pass.input : pass.outputs[l - 1][g], layers[l].w[g], yg);
    }
    add_bias(y, layers[l].b, l + 1 < layers.size());
    pass.outputs[l] = y;
  }
}

// Backward from d loss / d output (dy [G, B, out]): weight and bias gradients into the
// layers' gradient views when `weight_grads`, and when `input_grad` is given, the gradient
// of the shared input's columns [c0, c1) summed over the G nets.
void backward(const std::vector<Layer>& layers, const SacGradients::Pass& pass, torch::Tensor dy,
              bool weight_grads, torch::Tensor* input_grad, int64_t c0, int64_t c1,
              const std::function<torch::Tensor(size_t, at::IntArrayRef)>& buffer, size_t delta_slot) {
  const int64_t batch = pass.input.size(0);
  const auto ones = buffer(kOnes, {1, batch});
  auto delta = dy;
  for (size_t l = layers.size(); l-- > 0;) {
    const Layer& layer = layers[l];
    const int64_t groups = layer.w.size(0);
    if (weight_grads) {
      for (int64_t g = 0; g < groups; ++g) {
        auto gw = layer.gw[g], gb = layer.gb[g];
        sgemm((l == 0 ? pass.input : pass.outputs[l - 1][g]).t(), delta[g], gw);
        sgemm(ones, delta[g], gb);
      }
    }
    if (l > 0) {
      auto prev = buffer(delta_slot + l % 2, {groups, batch, layer.w.size(1)});
      for (int64_t g = 0; g < groups; ++g) {
        auto pg = prev[g];
        sgemm(delta[g], layer.w[g].t(), pg);
      }
      relu_mask(prev, pass.outputs[l - 1]);
      delta = prev;
    } else if (input_grad) {
      for (int64_t g = 0; g < groups; ++g)
        sgemm(delta[g], layer.w[g].slice(0, c0, c1).t(), *input_grad, 1.0f, g == 0 ? 0.0f : 1.0f);
    }
  }
}

}  // namespace

torch::Tensor SacGradients::buffer(size_t slot, at::IntArrayRef sizes) {
  if (slot >= scratch_.size()) scratch_.resize(slot + 1);
  auto& t = scratch_[slot];
  if (!t.defined() || t.sizes() != sizes) {
    t = torch::empty(sizes, torch::kFloat32);
    if (slot == kOnes) t.fill_(1.0f);
  }
  return t;
}

void SacGradients::sample_policy(Actor& actor, const torch::Tensor& obs, Pass& pass) {
  auto buf = [this](size_t s, at::IntArrayRef sizes) { return buffer(s, sizes); };
  const auto layers = actor_layers(actor, nullptr);
  pass.input = obs.contiguous();
  forward(layers, pass, buf, kActorOutput);
  const auto out = pass.outputs.back()[0];  // [B, 2A]: mean | log-std head
  const int64_t batch = out.size(0), dims = out.size(1) / 2;
  noise_ = torch::randn({batch, dims});  // torch's generator, as torch::randn_like(mu) would draw
  if (!action_.defined() || action_.size(0) != batch || action_.size(1) != dims) {
    action_ = torch::empty({batch, dims});
    tanh_s_ = torch::empty({batch, dims});
    std_ = torch::empty({batch, dims});
    log_prob_ = torch::empty({batch});
  }
  const float lo = static_cast<float>(actor->log_std_min), hi = static_cast<float>(actor->log_std_max);
  const float* o = out.data_ptr<float>();
  const float* n = noise_.data_ptr<float>();
  float *a = action_.data_ptr<float>(), *t = tanh_s_.data_ptr<float>(), *sd = std_.data_ptr<float>();
  float* lp = log_prob_.data_ptr<float>();
  const float log2 = std::log(2.0f);
  for (int64_t b = 0; b < batch; ++b) {
    float sum = 0;
    for (int64_t j = 0; j < dims; ++j) {
      const int64_t i = b * dims + j;
      const float mu = o[b * 2 * dims + j], s = o[b * 2 * dims + dims + j];
      t[i] = std::tanh(s);
      // log std squashed into [min, max] (PEBBLE's DiagGaussianActor), reparameterised draw.
      const float log_std = lo + 0.5f * (hi - lo) * (t[i] + 1.0f);
      sd[i] = std::exp(log_std);
      const float pre = mu + n[i] * sd[i];
      a[i] = std::tanh(pre);
      // log N(pre; mu, std) minus the tanh change of variables log(1 - tanh(pre)^2).
      const float z = (pre - mu) * std::exp(-log_std);
      const float correction = 2.0f * (log2 - pre - softplus(-2.0f * pre));
      sum += (-0.5f * z * z - log_std - kLogSqrt2Pi) - correction;
    }
    lp[b] = sum;
  }
}

double SacGradients::critic_loss(Actor& actor, TwinCritic& critic, TwinCritic& target,
                                 const TransitionBatch& batch, const torch::Tensor& reward, double alpha,
                                 double discount) {
  auto buf = [this](size_t s, at::IntArrayRef sizes) { return buffer(s, sizes); };
  const int64_t n = batch.obs.size(0), obs_dim = batch.obs.size(1), act_dim = batch.action.size(1);
  const auto critic_net = critic_layers(critic, &critic_grads_);
  const auto target_net = critic_layers(target, nullptr);

  // y, without gradients: the target nets on (s', a' ~ pi(s')).
  sample_policy(actor, batch.next_obs, actor_pass_);
  auto input = buffer(kCriticInput, {n, obs_dim + act_dim});
  input.slice(1, 0, obs_dim).copy_(batch.next_obs);
  input.slice(1, obs_dim).copy_(action_);
  critic_pass_.input = input;
  forward(target_net, critic_pass_, buf, kCriticOutput);
  std::vector<float> y(n);
  {
    const auto tq = critic_pass_.outputs.back().contiguous();  // [2, B, 1]
    const auto r = reward.contiguous(), not_done = batch.not_done_no_max.contiguous();
    const float *q = tq.data_ptr<float>(), *rp = r.data_ptr<float>(), *nd = not_done.data_ptr<float>();
    const float* lp = log_prob_.data_ptr<float>();
    const float a = static_cast<float>(alpha), gamma = static_cast<float>(discount);
    for (int64_t b = 0; b < n; ++b) y[b] = rp[b] + nd[b] * gamma * (std::min(q[b], q[n + b]) - a * lp[b]);
  }

  // Q(s, a) and d loss / d Q = 2 (Q - y) / B for each net.
  input.slice(1, 0, obs_dim).copy_(batch.obs);
  input.slice(1, obs_dim).copy_(batch.action);
  forward(critic_net, critic_pass_, buf, kCriticOutput);
  auto dq = buffer(kCriticOutputGrad, {2, n, 1});
  double loss = 0;
  {
    const float* q = critic_pass_.outputs.back().data_ptr<float>();
    float* d = dq.data_ptr<float>();
    for (int64_t g = 0; g < 2; ++g) {
      double sum = 0;
      for (int64_t b = 0; b < n; ++b) {
        const float e = q[g * n + b] - y[b];
        sum += static_cast<double>(e) * e;
        d[g * n + b] = 2.0f * e / static_cast<float>(n);
      }
      loss += sum / n;
    }
  }
  backward(critic_net, critic_pass_, dq, true, nullptr, 0, 0, buf, kCriticDelta);
  return loss;
}

SacGradients::ActorLoss SacGradients::actor_loss(Actor& actor, TwinCritic& critic, const torch::Tensor& obs,
                                                 double alpha) {
  auto buf = [this](size_t s, at::IntArrayRef sizes) { return buffer(s, sizes); };
  const int64_t n = obs.size(0), obs_dim = obs.size(1);
  const auto actor_net = actor_layers(actor, &actor_grads_);
  const auto critic_net = critic_layers(critic, nullptr);

  sample_policy(actor, obs, actor_pass_);
  const int64_t act_dim = action_.size(1);
  auto input = buffer(kCriticInput, {n, obs_dim + act_dim});
  input.slice(1, 0, obs_dim).copy_(obs);
  input.slice(1, obs_dim).copy_(action_);
  critic_pass_.input = input;
  forward(critic_net, critic_pass_, buf, kCriticOutput);

  // loss = mean(alpha log pi - min(Q1, Q2)); min's gradient goes to the smaller Q (half to
  // each on a tie, as torch::min does).
  const float a = static_cast<float>(alpha), inv_n = 1.0f / static_cast<float>(n);
  auto dq = buffer(kCriticOutputGrad, {2, n, 1});
  ActorLoss result;
  {
    const float* q = critic_pass_.outputs.back().data_ptr<float>();
    const float* lp = log_prob_.data_ptr<float>();
    float* d = dq.data_ptr<float>();
    double loss = 0, lp_sum = 0;
    for (int64_t b = 0; b < n; ++b) {
      const float q1 = q[b], q2 = q[n + b];
      loss += a * lp[b] - std::min(q1, q2);
      lp_sum += lp[b];
      d[b] = q1 < q2 ? -inv_n : q1 > q2 ? 0.0f : -0.5f * inv_n;
      d[n + b] = q2 < q1 ? -inv_n : q2 > q1 ? 0.0f : -0.5f * inv_n;
    }
    result.loss = loss / n;
    result.mean_log_prob = lp_sum / n;
  }
  auto action_grad = buffer(kActionGrad, {n, act_dim});
  backward(critic_net, critic_pass_, dq, false, &action_grad, obs_dim, obs_dim + act_dim, buf, kCriticDelta);

  // Through the policy head: action = tanh(pre), pre = mu + noise std, log std = lo + (hi -
  // lo) (tanh(s) + 1) / 2. d log pi / d pre = 2 tanh(pre) (the change of variables; the
  // Gaussian term's own dependence cancels, since (pre - mu) / std is the noise), and
  // d log pi / d log std = -1 beyond what flows through pre.
  auto dout = buffer(kActorOutputGrad, {1, n, 2 * act_dim});
  {
    const float lo = static_cast<float>(actor->log_std_min), hi = static_cast<float>(actor->log_std_max);
    const float *ga = action_grad.data_ptr<float>(), *ac = action_.data_ptr<float>();
    const float *nz = noise_.data_ptr<float>(), *sd = std_.data_ptr<float>(), *t = tanh_s_.data_ptr<float>();
    float* d = dout.data_ptr<float>();
    const float w = a * inv_n;  // d loss / d log pi of one sample
    for (int64_t b = 0; b < n; ++b) {
      for (int64_t j = 0; j < act_dim; ++j) {
        const int64_t i = b * act_dim + j;
        const float dpre = ga[i] * (1.0f - ac[i] * ac[i]) + w * 2.0f * ac[i];
        const float dlog_std = dpre * nz[i] * sd[i] - w;
        d[b * 2 * act_dim + j] = dpre;
        d[b * 2 * act_dim + act_dim + j] = dlog_std * 0.5f * (hi - lo) * (1.0f - t[i] * t[i]);
      }
    }
  }
  backward(actor_net, actor_pass_, dout, true, nullptr, 0, 0, buf, kActorDelta);
  return result;
}

void adam_step(torch::optim::Adam& optimizer, const std::vector<torch::Tensor>& grads) {
  auto& group = optimizer.param_groups().at(0);
  const auto& options = static_cast<const torch::optim::AdamOptions&>(group.options());
  if (options.weight_decay() != 0 || options.amsgrad())
    throw Error("adam_step: weight decay and amsgrad are not supported");
  auto& params = group.params();
  if (grads.size() != params.size()) throw Error("adam_step: one gradient per parameter is needed");
  const double beta1 = std::get<0>(options.betas()), beta2 = std::get<1>(options.betas());
  for (size_t i = 0; i < params.size(); ++i) {
    auto& p = params[i];
    const auto& grad = grads[i];
    if (!p.is_contiguous() || !grad.is_contiguous() || grad.sizes() != p.sizes())
      throw Error("adam_step: parameters and gradients must be contiguous and of one shape");
    // The state as torch::optim::Adam keeps it (its key, zero moments on the first step).
    auto& states = optimizer.state();
    const std::string key = c10::guts::to_string(p.unsafeGetTensorImpl());
    auto found = states.find(key);
    if (found == states.end()) {
      auto state = std::make_unique<torch::optim::AdamParamState>();
      state->step(0);
      state->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
      state->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
      found = states.emplace(key, std::move(state)).first;
    }
    auto& state = static_cast<torch::optim::AdamParamState&>(*found->second);
    state.step(state.step() + 1);
    const double correction1 = 1 - std::pow(beta1, state.step());
    const double correction2 = 1 - std::pow(beta2, state.step());
    const kernels::AdamScalars scalars{static_cast<float>(beta1),          static_cast<float>(1 - beta1),
                              static_cast<float>(beta2),          static_cast<float>(1 - beta2),
                              static_cast<float>(std::sqrt(correction2)), static_cast<float>(options.eps()),
                              static_cast<float>(options.lr() / correction1)};
    // One thread: the pass is bound by memory, and splitting it cost more than it saved.
    kernels::adam(p.data_ptr<float>(), state.exp_avg().data_ptr<float>(), state.exp_avg_sq().data_ptr<float>(),
               grad.data_ptr<float>(), p.numel(), scalars);
  }
}

}  // namespace erlvlm::rl
