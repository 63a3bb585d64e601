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

// Scratch slots (SacGradients::buffer): one per layer output and per layer delta.
constexpr size_t kMaxLayers = 16;
enum Slot : size_t {
  kCriticInput,
  kOnes,
  kCriticOutputGrad,
  kActorOutputGrad,
  kActionGrad,
  kCriticDelta,                               // + layer
  kActorDelta = kCriticDelta + kMaxLayers,    // + layer
  kCriticOutput = kActorDelta + kMaxLayers,   // + layer
  kActorOutput = kCriticOutput + kMaxLayers,  // + layer
};

// The update is a sequence of phases, each split into kTasks independent tasks: the twin
// critic's two nets, or halves of the one actor's batch rows or of its layers' columns. The
// tasks run on the OpenMP threads, each task's products on its own thread (oneDNN's sgemm is
// single-threaded inside a parallel region). When the two cores split every product instead,
// about a quarter of their time went to waiting at each product's end (perf: 27% of samples
// in libgomp); as tasks the update is faster on two threads (bench_rl's BM_SacUpdate). The
// split is fixed, not taken from the thread count, so an update computes the same numbers on
// one thread or two.
constexpr int64_t kTasks = 2;

template <class Task>
void run_tasks(const Task& task) {
  at::parallel_for(0, kTasks, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) task(t);
  });
}

// The pieces of a phase over `nets` nets that task `task` computes: (net, part of parts), with
// each net cut into parts so that there are at least kTasks pieces.
template <class Piece>
void for_each_piece(int64_t task, int64_t nets, const Piece& piece) {
  const int64_t parts = std::max<int64_t>(1, kTasks / nets);
  for (int64_t k = task; k < nets * parts; k += kTasks) piece(k / parts, k % parts, parts);
}

// Where part `part` of `parts` of n items begins.
int64_t share(int64_t n, int64_t part, int64_t parts) { return n * part / parts; }

// One dense layer of G nets side by side: per net its weight [in, out], bias [1, out], and
// the same for its gradient buffers (empty when no gradient is wanted).
struct Layer {
  int64_t nets = 0, out = 0;
  std::vector<Matrix> w, b, gw, gb;
};

void check_layers(const std::vector<Layer>& layers) {
  if (layers.empty() || layers.size() > kMaxLayers) throw Error("SAC: a network needs 1-16 layers");
}

// w [G, in, out], b [G, 1, out] and gradient views like them (undefined: none) as a Layer.
Layer layer_of(const torch::Tensor& w, const torch::Tensor& b, const torch::Tensor& gw, const torch::Tensor& gb) {
  Layer layer{w.size(0), w.size(2), {}, {}, {}, {}};
  for (int64_t g = 0; g < layer.nets; ++g) {
    layer.w.push_back(matrix_of(w[g]));
    layer.b.push_back(matrix_of(b[g]));
    if (gw.defined()) layer.gw.push_back(matrix_of(gw[g])), layer.gb.push_back(matrix_of(gb[g]));
  }
  return layer;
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
    layers.push_back(layer_of(critic->weights[l], critic->biases[l], grads ? (*grads)[2 * l] : torch::Tensor(),
                              grads ? (*grads)[2 * l + 1] : torch::Tensor()));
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
    const auto [w, b] = ActorImpl::as_group(lin->weight, lin->bias);
    torch::Tensor gw, gb;
    if (grads) std::tie(gw, gb) = ActorImpl::as_group((*grads)[i], (*grads)[i + 1]);
    layers.push_back(layer_of(w, b, gw, gb));
    i += 2;
  }
  check_layers(layers);
  return layers;
}

// Net g's rows of a [G, B, width] contiguous buffer.
Matrix net_rows(const torch::Tensor& t, int64_t g) { return matrix_of(t[g]); }

// log sqrt(2 pi), and softplus as torch computes it (linear above 20).
const float kLogSqrt2Pi = static_cast<float>(0.5 * std::log(2 * M_PI));
float softplus(float x) { return x > 20.0f ? x : std::log1p(std::exp(x)); }

using Buffer = std::function<torch::Tensor(size_t, at::IntArrayRef)>;

// Forward through G nets on pass.input [B, in]; pass.outputs[l] gets layer l's output
// [G, B, out] (after ReLU for hidden layers). Each piece runs its rows of one net through
// every layer, then `rows_done(r0, r1)` when given.
void forward(const std::vector<Layer>& layers, SacGradients::Pass& pass, const Buffer& buffer, size_t slot,
             const std::function<void(int64_t, int64_t)>& rows_done = {}) {
  const int64_t batch = pass.input.size(0), nets = layers[0].nets;
  pass.outputs.resize(layers.size());
  std::vector<std::vector<Matrix>> outputs(layers.size());
  for (size_t l = 0; l < layers.size(); ++l) {
    pass.outputs[l] = buffer(slot + l, {nets, batch, layers[l].out});
    for (int64_t g = 0; g < nets; ++g) outputs[l].push_back(net_rows(pass.outputs[l], g));
  }
  const Matrix input = matrix_of(pass.input);
  run_tasks([&](int64_t task) {
    for_each_piece(task, nets, [&](int64_t g, int64_t part, int64_t parts) {
      const int64_t r0 = share(batch, part, parts), r1 = share(batch, part + 1, parts);
      for (size_t l = 0; l < layers.size(); ++l) {
        const Matrix y = outputs[l][g].row_range(r0, r1);
        sgemm((l == 0 ? input : outputs[l - 1][g]).row_range(r0, r1), layers[l].w[g], y);
        kernels::add_bias_rows(y.data, layers[l].b[g].data, y.rows, y.cols, l + 1 < layers.size());
      }
      if (rows_done) rows_done(r0, r1);
    });
  });
}

// Backward from d loss / d output (dy [G, B, out]), a layer at a time: each piece computes
// its columns of the layer's weight and bias gradients (when `weight_grads`) and its rows of
// the delta below; below the first layer, when `input_grad` [G, B, c1 - c0] is given, each
// net's gradient of the shared input's columns [c0, c1) (the caller sums over the nets).
void backward(const std::vector<Layer>& layers, const SacGradients::Pass& pass, const torch::Tensor& dy,
              bool weight_grads, const torch::Tensor* input_grad, int64_t c0, int64_t c1, const Buffer& buffer,
              size_t delta_slot) {
  const int64_t batch = pass.input.size(0), nets = layers[0].nets;
  const Matrix ones = matrix_of(buffer(kOnes, {1, batch}));
  // deltas[l][g]: d loss / d (layer l's output before its ReLU) of net g.
  std::vector<std::vector<Matrix>> deltas(layers.size()), outputs(layers.size());
  std::vector<Matrix> input_grads;
  for (size_t l = 0; l < layers.size(); ++l) {
    const auto delta = l + 1 == layers.size() ? dy : buffer(delta_slot + l, {nets, batch, layers[l].out});
    for (int64_t g = 0; g < nets; ++g) {
      deltas[l].push_back(net_rows(delta, g));
      outputs[l].push_back(net_rows(pass.outputs[l], g));
    }
  }
  if (input_grad)
    for (int64_t g = 0; g < nets; ++g) input_grads.push_back(net_rows(*input_grad, g));
  const Matrix input = matrix_of(pass.input);
  for (size_t l = layers.size(); l-- > 0;) {
    const Layer& layer = layers[l];
    run_tasks([&](int64_t task) {
      for_each_piece(task, nets, [&](int64_t g, int64_t part, int64_t parts) {
        const Matrix& delta = deltas[l][g];
        if (weight_grads) {
          const int64_t o0 = share(layer.out, part, parts), o1 = share(layer.out, part + 1, parts);
          const Matrix below = l == 0 ? input : outputs[l - 1][g];
          sgemm(below.t(), delta.col_range(o0, o1), layer.gw[g].col_range(o0, o1));
          sgemm(ones, delta.col_range(o0, o1), layer.gb[g].col_range(o0, o1));
        }
        const int64_t r0 = share(batch, part, parts), r1 = share(batch, part + 1, parts);
        if (l > 0) {
          const Matrix prev = deltas[l - 1][g].row_range(r0, r1);
          sgemm(delta.row_range(r0, r1), layer.w[g].t(), prev);
          kernels::relu_mask(prev.data, outputs[l - 1][g].row_range(r0, r1).data, prev.rows * prev.cols);
        } else if (input_grad) {
          sgemm(delta.row_range(r0, r1), layer.w[g].row_range(c0, c1).t(), input_grads[g].row_range(r0, r1));
        }
      });
    });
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
  const int64_t batch = obs.size(0), dims = layers.back().out / 2;  // mean | log-std head
  noise_ = torch::randn({batch, dims});  // torch's generator, as torch::randn_like(mu) would draw
  if (!action_.defined() || action_.size(0) != batch || action_.size(1) != dims) {
    action_ = torch::empty({batch, dims});
    tanh_s_ = torch::empty({batch, dims});
    std_ = torch::empty({batch, dims});
    log_prob_ = torch::empty({batch});
  }
  const float lo = static_cast<float>(actor->log_std_min), hi = static_cast<float>(actor->log_std_max);
  const float* n = noise_.data_ptr<float>();
  float *a = action_.data_ptr<float>(), *t = tanh_s_.data_ptr<float>(), *sd = std_.data_ptr<float>();
  float* lp = log_prob_.data_ptr<float>();
  const float log2 = std::log(2.0f);
  pass.input = obs.contiguous();
  // The head on each task's rows as soon as the trunk has them.
  forward(layers, pass, buf, kActorOutput, [&](int64_t r0, int64_t r1) {
    const float* o = pass.outputs.back().data_ptr<float>();
    for (int64_t b = r0; b < r1; ++b) {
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
  });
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
  // Each Q net's gradient of the action, then their sum.
  const auto net_action_grads = buffer(kActionGrad, {2, n, act_dim});
  backward(critic_net, critic_pass_, dq, false, &net_action_grads, obs_dim, obs_dim + act_dim, buf, kCriticDelta);
  const auto action_grad = net_action_grads[0] + net_action_grads[1];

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

namespace {

// adam_step in two halves: the constructor checks the gradients and advances the optimiser's
// state (step counts, bias corrections); apply() then updates a share of every parameter's
// elements, so one step can be spread over the tasks.
class AdamStep {
 public:
  AdamStep(torch::optim::Adam& optimizer, const std::vector<torch::Tensor>& grads);
  // Elements [n part / parts, n (part + 1) / parts) of each parameter.
  void apply(int64_t part, int64_t parts) const;

 private:
  struct Param {
    float *w, *m, *v;
    const float* g;
    int64_t n;
    kernels::AdamScalars scalars;
  };
  std::vector<Param> params_;
};

AdamStep::AdamStep(torch::optim::Adam& optimizer, const std::vector<torch::Tensor>& grads) {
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
    params_.push_back({p.data_ptr<float>(), state.exp_avg().data_ptr<float>(), state.exp_avg_sq().data_ptr<float>(),
                       grad.data_ptr<float>(), p.numel(), scalars});
  }
}

void AdamStep::apply(int64_t part, int64_t parts) const {
  for (const auto& p : params_) {
    const int64_t lo = share(p.n, part, parts), hi = share(p.n, part + 1, parts);
    kernels::adam(p.w + lo, p.m + lo, p.v + lo, p.g + lo, hi - lo, p.scalars);
  }
}

}  // namespace

void adam_step(torch::optim::Adam& optimizer, const std::vector<torch::Tensor>& grads) {
  const AdamStep step(optimizer, grads);
  // Elementwise, so any split gives the same numbers; one region for all the parameters.
  run_tasks([&](int64_t task) { step.apply(task, kTasks); });
}

}  // namespace erlvlm::rl
