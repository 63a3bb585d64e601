#include "erlvlm/reward/ensemble.h"

#include <ATen/autocast_mode.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>

#include "erlvlm/compute/threads.h"
#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/archive_file.h"
#include "conv_infer_kernel.h"
#include "conv_shape.h"
#include "conv_grad_kernel.h"
#include "kernel_level.h"

namespace erlvlm::reward {
namespace fs = std::filesystem;

namespace {
// The reference's fanin_init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in = in*k*k, bias 0.
void fanin_init(torch::nn::Conv2d& conv) {
  torch::NoGradGuard g;
  auto w = conv->weight;
  double fan_in = static_cast<double>(w.size(1) * w.size(2) * w.size(3));
  double bound = 1.0 / std::sqrt(fan_in);
  w.uniform_(-bound, bound);
  conv->bias.zero_();
}
// A training convolution with its ReLU, max(conv(x) + bias, 0), float, channels-last, no
// padding: the forward by hand (ConvF32, the inference's loops; bias and ReLU fused into its
// store), the weight and bias gradients by hand (conv_grad_kernel.h), the input gradient by
// oneDNN (an AVX2 kernel for it gained nothing measurable in a fit step: docs/PERFORMANCE.md).
// Against oneDNN's forward, torch's in-place ReLU and its threshold_backward pass: a faster fit
// step (bench_reward's BM_FitStep; docs/TRAIN.md).
struct ConvReluByHand : torch::autograd::Function<ConvReluByHand> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x_in,
                               const torch::Tensor& weight, const torch::Tensor& bias, int64_t stride) {
    const auto x = x_in.contiguous(torch::MemoryFormat::ChannelsLast);
    const int64_t n = x.size(0), channels = x.size(1), height = x.size(2), width = x.size(3);
    const int64_t filters = weight.size(0), kernel = weight.size(2);
    // Packed per call: the weights change at every optimiser step (a few hundred KB to copy).
    const auto w = weight.detach().contiguous(), b = bias.detach().contiguous();
    kernels::ConvF32 conv;
    conv.pack({w.data_ptr<float>()}, {b.data_ptr<float>()}, filters, channels, kernel, stride);
    const int64_t oh = conv.output_size(height), ow = conv.output_size(width);
    auto out = torch::empty({n, filters, oh, ow}, x.options().memory_format(torch::MemoryFormat::ChannelsLast));
    const float* in = x.data_ptr<float>();
    float* to = out.data_ptr<float>();
    // An image at a time, so that its input stays cached across the passes over the filters.
    at::parallel_for(0, n, 1, [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) {
        float* image_out = to + i * oh * ow * filters;
        conv.run(in + i * height * width * channels, 1, height, width, &image_out);
      }
    });
    ctx->save_for_backward({x, weight, out});
    ctx->saved_data["stride"] = stride;
    return out;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &weight = saved[1], &out = saved[2];
    const int64_t stride = ctx->saved_data["stride"].toInt();
    const auto g = grads[0].contiguous(torch::MemoryFormat::ChannelsLast);
    // The gradient through the ReLU comes out of the weight-gradient kernel, for the input's.
    const bool input_grad = ctx->needs_input_grad(0);
    torch::Tensor dy;
    if (input_grad) dy = torch::empty_like(g);
    auto dw = torch::empty(weight.sizes(), weight.options().memory_format(torch::MemoryFormat::ChannelsLast));
    auto db = torch::empty({weight.size(0)}, weight.options());
    kernels::conv_weight_grad(x.data_ptr<float>(), g.data_ptr<float>(), x.size(0), x.size(2), x.size(3), x.size(1),
                              weight.size(0), weight.size(2), stride, dw.data_ptr<float>(), db.data_ptr<float>(),
                              out.data_ptr<float>(), input_grad ? dy.data_ptr<float>() : nullptr);
    torch::Tensor dx;
    if (input_grad)
      dx = std::get<0>(at::convolution_backward(dy, x, weight, c10::nullopt, {stride, stride}, {0, 0}, {1, 1}, false,
                                                {0, 0}, 1, {true, false, false}));
    return {dx, dw, db, torch::Tensor()};
  }
};

// One of the net's convolutions and its ReLU: in a float fit where the float kernels run
// (kernel_level.h) through ConvReluByHand, otherwise the module's own forward (inference,
// bf16 autocast, baseline CPUs).
torch::Tensor conv_relu(torch::nn::Conv2d& conv, const torch::Tensor& x) {
  const bool fit = kernels::level() >= kernels::level_for(false) && torch::GradMode::is_enabled() && conv->weight.requires_grad() &&
                   x.scalar_type() == torch::kFloat32 && !at::autocast::is_cpu_enabled() &&
                   conv->weight.size(0) % 16 == 0;  // no padding: the net's convolutions have none
  if (!fit) return conv(x).relu_();  // in place: a convolution's backward needs its input, not its output
  return ConvReluByHand::apply(x, conv->weight, conv->bias, (*conv->options.stride())[0]);
}
}  // namespace

int64_t covered_image_size(int64_t image_size) {
  if (image_size < kMinImageSize)
    throw Error("image_size " + std::to_string(image_size) + " is too small for the reward CNN (at least " +
                std::to_string(kMinImageSize) + ")");
  // Covered: each layer's windows end exactly at its input's last row ((in - kernel) % stride == 0).
  auto covered = [](int64_t side) {
    for (const auto& [kernel, stride] : {std::pair<int64_t, int64_t>{5, 3}, {3, 2}, {3, 2}, {3, 2}}) {
      if ((side - kernel) % stride != 0) return false;
      side = conv_output_size(side, kernel, stride);
    }
    return true;
  };
  int64_t size = image_size;
  while (!covered(size)) --size;  // 47 is covered
  return size;
}

ImageRewardNetImpl::ImageRewardNetImpl(int64_t image_size) {
  using torch::nn::Conv2dOptions;
  conv1 = register_module("conv1", torch::nn::Conv2d(Conv2dOptions(3, 16, 5).stride(3)));
  conv2 = register_module("conv2", torch::nn::Conv2d(Conv2dOptions(16, 32, 3).stride(2)));
  conv3 = register_module("conv3", torch::nn::Conv2d(Conv2dOptions(32, 64, 3).stride(2)));
  conv4 = register_module("conv4", torch::nn::Conv2d(Conv2dOptions(64, 128, 3).stride(2)));
  for (auto* c : {&conv1, &conv2, &conv3, &conv4}) fanin_init(*c);
  // Layout: oneDNN runs these convolutions fastest channels-last, which also skips its reorders
  // to and from its blocked format. The values, and so saved models, are layout-independent.
  torch::NoGradGuard no_grad;
  for (auto* c : {&conv1, &conv2, &conv3, &conv4})
    (*c)->weight.set_data((*c)->weight.contiguous(torch::MemoryFormat::ChannelsLast));
  int64_t s = conv_output_size(conv_output_size(conv_output_size(conv_output_size(image_size, 5, 3), 3, 2), 3, 2), 3, 2);
  if (s < 1) throw Error("image_size " + std::to_string(image_size) + " is too small for the reward CNN");
  head = register_module("head", torch::nn::Linear(128 * s * s, 1));
  head->weight.uniform_(-1e-3, 1e-3);  // the reference's init_w: start near reward 0
  head->bias.uniform_(-1e-3, 1e-3);
}

torch::Tensor ImageRewardNetImpl::forward(const torch::Tensor& x) {
  // Every layer channels-last, conv1 included (image_input() writes that layout directly):
  // oneDNN's NCHW conv1 wrote a blocked output that cost a reorder plus a transpose, more than
  // the convolution itself (bench_reward).
  auto h = conv_relu(conv1, x.contiguous(torch::MemoryFormat::ChannelsLast));
  h = conv_relu(conv2, h);
  h = conv_relu(conv3, h);
  h = conv_relu(conv4, h);
  return torch::tanh(head(h.flatten(1))).squeeze(1);
}

MlpRewardNetImpl::MlpRewardNetImpl(int64_t input_dim, int64_t hidden, int64_t layers) {
  body = torch::nn::Sequential();
  int64_t in = input_dim;
  for (int64_t i = 0; i < layers; ++i) {
    body->push_back(torch::nn::Linear(in, hidden));
    body->push_back(torch::nn::LeakyReLU());
    in = hidden;
  }
  body->push_back(torch::nn::Linear(in, 1));
  body->push_back(torch::nn::Tanh());
  register_module("body", body);
}

torch::Tensor MlpRewardNetImpl::forward(const torch::Tensor& x) { return body->forward(x).squeeze(1); }

RewardEnsemble::RewardEnsemble(const NetSpec& spec, uint64_t seed) : spec_(spec) {
  if (spec.kind == NetKind::Cnn) input_size_ = covered_image_size(spec.image_size);
  torch::manual_seed(seed);
  for (int64_t m = 0; m < spec.ensemble_size; ++m) {
    if (spec.kind == NetKind::Cnn) {
      ImageRewardNet net(input_size_);
      modules_.push_back(net.ptr());
      members_.emplace_back(net);
    } else {
      if (spec.input_dim <= 0) throw Error("the MLP reward net needs input_dim > 0");
      MlpRewardNet net(spec.input_dim, spec.hidden, spec.layers);
      modules_.push_back(net.ptr());
      members_.emplace_back(net);
    }
  }
}

std::vector<torch::Tensor> RewardEnsemble::parameters() const {
  std::vector<torch::Tensor> all;
  for (const auto& m : modules_)
    for (auto& p : m->parameters()) all.push_back(p);
  return all;
}

void RewardEnsemble::train_mode(bool on) {
  for (auto& m : modules_) m->train(on);
}

torch::Tensor RewardEnsemble::member_rewards(int64_t member, const torch::Tensor& frames) {
  if (frames.scalar_type() == torch::kUInt8) {
    torch::Tensor input;
    image_input(frames, nullptr, 0, frames.size(0), input, true, torch::kFloat32, input_size_);
    return members_[member].forward(input);
  }
  // bf16 images come from a bf16 fit (reward_fit_precision); anything else runs in float.
  const bool keep = frames.scalar_type() == torch::kFloat32 || frames.scalar_type() == torch::kBFloat16;
  return members_[member].forward(keep ? frames : frames.to(torch::kFloat32));
}

torch::Tensor RewardEnsemble::all_member_rewards(const torch::Tensor& frames, int64_t batch) {
  const bool images = frames.scalar_type() == torch::kUInt8;
  const bool own = images && own_inference();
  if (own) pack_inference_nets();  // before the cores start
  const auto dtype = own && bf16_ ? torch::kBFloat16 : torch::kFloat32;
  c10::InferenceMode guard;
  const int64_t n = frames.size(0);
  auto out = torch::empty({size(), n}, torch::kFloat32);
  for (int64_t start = 0; start < n; start += batch) {
    const int64_t end = std::min(n, start + batch);
    const bool cores = images && spec_.kind == NetKind::Cnn && torch::get_num_threads() >= 2;
    if (cores && end - start >= 2) {
      // One half of the chunk per core, every member on each half; each core converts its
      // half into its slice of the one reused input buffer (sized by the first call).
      image_input(frames, nullptr, start, end - start, input_buffer_, /*fill=*/false, dtype, input_size_);
      const int64_t mid = (end - start) / 2;
      compute::run_per_core(2, [&](int64_t k) {
        const int64_t lo = k == 0 ? 0 : mid, hi = k == 0 ? mid : end - start;
        auto part = input_buffer_.slice(0, lo, hi);
        image_input(frames, nullptr, start + lo, hi - lo, part, true, dtype, input_size_);
        if (own) return own_image_rewards(part, out, start + lo);
        for (int64_t m = 0; m < size(); ++m)
          out[m].slice(0, start + lo, start + hi).copy_(members_[m].forward(part));
      });
    } else {
      // A single image runs fastest on one core: OpenMP's barriers, or the members spread
      // over the cores, cost more than they save (bench_reward's BM_Inference at batch 1).
      const int before = torch::get_num_threads();
      const bool one_core = before >= 2 && spec_.kind == NetKind::Cnn;
      if (one_core) compute::set_omp_threads(1);
      // Images go through the reused buffer: fresh pages cost more than the conversion here.
      if (images) image_input(frames, nullptr, start, end - start, input_buffer_, true, dtype, input_size_);
      auto x = images ? input_buffer_ : frames.slice(0, start, end).to(torch::kFloat32);
      if (own) {
        own_image_rewards(x, out, start);
      } else {
        for (int64_t m = 0; m < size(); ++m) out[m].slice(0, start, end).copy_(members_[m].forward(x));
      }
      if (one_core) compute::set_omp_threads(before);
    }
  }
  return out;
}

void RewardEnsemble::set_inference_bf16(bool on) {
  if (on && !cpu_has_native_bf16())
    throw Error("reward_infer_precision=bf16 needs a CPU with AVX512-BF16 (its kernels use it): use fp32 or auto on this "
                "one (a run made with bf16 resumes with reward_infer_precision=fp32)");
  if (on != bf16_) packed_from_.clear(), bf16_nets_.reset(), f32_nets_.reset(), reference_given_ = false;
  bf16_ = on;
}

void RewardEnsemble::set_reference_frame(const torch::Tensor& frame) {
  if (frame.defined() && (frame.scalar_type() != torch::kUInt8 || frame.dim() != 3 || frame.size(0) != 3 ||
                          frame.size(1) != spec_.image_size || frame.size(2) != spec_.image_size))
    throw Error("internal: a reference frame must be uint8 [3, " + std::to_string(spec_.image_size) + ", " +
                std::to_string(spec_.image_size) + "]");
  reference_frame_ = frame.defined() ? frame.clone() : torch::Tensor();
  reference_given_ = false;
}

bool RewardEnsemble::own_inference() const {
  return spec_.kind == NetKind::Cnn && kernels::level() >= kernels::level_for(bf16_);
}

namespace {
// Every member's layers as the hand-written nets read them; `kept` holds the float, contiguous
// copies the pointers point into, alive while packing.
template <typename T>
std::vector<typename kernels::ImageNets<T>::Member> inference_members(
    const std::vector<std::shared_ptr<torch::nn::Module>>& modules, std::vector<torch::Tensor>& kept) {
  auto flat = [&](const torch::Tensor& t) {
    kept.push_back(t.detach().contiguous());
    return kept.back().data_ptr<float>();
  };
  std::vector<typename kernels::ImageNets<T>::Member> members;
  for (const auto& module : modules) {
    const auto& net = *std::dynamic_pointer_cast<ImageRewardNetImpl>(module);
    typename kernels::ImageNets<T>::Member member;
    for (const auto* conv : {&net.conv1, &net.conv2, &net.conv3, &net.conv4}) {
      const auto& o = (*conv)->options;
      member.convs.push_back({flat((*conv)->weight), flat((*conv)->bias), o.out_channels(), o.in_channels(),
                              (*o.kernel_size())[0], (*o.stride())[0]});
    }
    member.head_weight = flat(net.head->weight);
    member.head_bias = net.head->bias.item<float>();
    members.push_back(member);
  }
  return members;
}
}  // namespace

void RewardEnsemble::pack_inference_nets() {
  if (packed_from_.empty()) {
    float_params_ = parameters();
    packed_from_.assign(float_params_.size(), {nullptr, -1});
  }
  // Called for every batch of rewards: packed again only when a parameter changed.
  bool changed = false;
  for (size_t i = 0; i < float_params_.size(); ++i) {
    const std::pair<const void*, int64_t> from{float_params_[i].data_ptr(), float_params_[i]._version()};
    if (packed_from_[i] != from) changed = true, packed_from_[i] = from;
  }
  if (changed) {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> kept;
    if (bf16_) {
      if (!bf16_nets_) bf16_nets_ = std::make_shared<kernels::ImageNets<uint16_t>>();
      bf16_nets_->pack(inference_members<uint16_t>(modules_, kept), input_size_);
    } else {
      if (!f32_nets_) f32_nets_ = std::make_shared<kernels::ImageNets<float>>();
      f32_nets_->pack(inference_members<float>(modules_, kept), input_size_);
    }
  }
  if (reference_given_) return;
  reference_given_ = true;
  // Converted as every input is (image_input), so that equal frames give equal inputs.
  torch::Tensor input;
  if (reference_frame_.defined())
    image_input(reference_frame_.unsqueeze(0), nullptr, 0, 1, input, true, bf16_ ? torch::kBFloat16 : torch::kFloat32,
                input_size_);
  if (bf16_)
    bf16_nets_->set_reference(input.defined() ? reinterpret_cast<const uint16_t*>(input.data_ptr<at::BFloat16>()) : nullptr);
  else
    f32_nets_->set_reference(input.defined() ? input.data_ptr<float>() : nullptr);
}

void RewardEnsemble::own_image_rewards(const torch::Tensor& images, torch::Tensor& out, int64_t column) {
  if (!images.is_contiguous(torch::MemoryFormat::ChannelsLast) || images.size(1) != 3 ||
      images.size(2) != images.size(3) || !out.is_contiguous())
    throw Error("internal: the reward nets' input must be square channels-last RGB");
  float* to = out.data_ptr<float>() + column;
  if (bf16_)
    bf16_nets_->rewards(reinterpret_cast<const uint16_t*>(images.data_ptr<at::BFloat16>()), images.size(0),
                        images.size(2), to, out.size(1));
  else
    f32_nets_->rewards(images.data_ptr<float>(), images.size(0), images.size(2), to, out.size(1));
}

torch::Tensor RewardEnsemble::mean_rewards(const torch::Tensor& frames, int64_t batch) {
  return all_member_rewards(frames, batch).mean(0);
}

void RewardEnsemble::save(const std::string& dir, const std::string& extra_yaml) const {
  fs::create_directories(dir);
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "format" << YAML::Value << "erlvlm-reward-ensemble-1";
  e << YAML::Key << "net" << YAML::Value << (spec_.kind == NetKind::Cnn ? "cnn" : "mlp");
  e << YAML::Key << "image_size" << YAML::Value << spec_.image_size;
  e << YAML::Key << "input_dim" << YAML::Value << spec_.input_dim;
  e << YAML::Key << "hidden" << YAML::Value << spec_.hidden;
  e << YAML::Key << "layers" << YAML::Value << spec_.layers;
  e << YAML::Key << "ensemble_size" << YAML::Value << spec_.ensemble_size;
  e << YAML::EndMap;
  for (size_t m = 0; m < modules_.size(); ++m) {
    auto path = (fs::path(dir) / ("member_" + std::to_string(m) + ".pt")).string();
    torch::serialize::OutputArchive archive;
    modules_[m]->save(archive);
    save_archive_file(archive, path);
  }
  // model.yaml last: a directory with a model.yaml is complete.
  write_file_atomic((fs::path(dir) / "model.yaml").string(),
                    std::string(e.c_str()) + "\n" + extra_yaml);
}

RewardEnsemble RewardEnsemble::load(const std::string& dir) {
  auto yaml_path = (fs::path(dir) / "model.yaml").string();
  if (!fs::exists(yaml_path)) throw Error(dir + ": not a reward model directory (no model.yaml)");
  const YAML::Node y = load_yaml_file(yaml_path, "model file");
  NetSpec spec;
  try {
    spec.kind = y["net"].as<std::string>() == "mlp" ? NetKind::Mlp : NetKind::Cnn;
    spec.image_size = y["image_size"].as<int64_t>();
    spec.input_dim = y["input_dim"].as<int64_t>();
    spec.hidden = y["hidden"].as<int64_t>();
    spec.layers = y["layers"].as<int64_t>();
    spec.ensemble_size = y["ensemble_size"].as<int64_t>();
  } catch (const YAML::Exception& ex) {
    throw Error(yaml_path + ": missing or bad field (" + ex.msg + ")");
  }
  RewardEnsemble ens(spec);
  for (int64_t m = 0; m < spec.ensemble_size; ++m) {
    auto path = (fs::path(dir) / ("member_" + std::to_string(m) + ".pt")).string();
    if (!fs::exists(path)) throw Error(path + ": missing ensemble member");
    torch::serialize::InputArchive archive;
    load_archive_file(archive, path);
    try {
      ens.modules_[m]->load(archive);
    } catch (const c10::Error& ex) {
      throw Error(path + ": cannot load ensemble member (corrupt or from another model shape)");
    }
  }
  return ens;
}

}  // namespace erlvlm::reward
