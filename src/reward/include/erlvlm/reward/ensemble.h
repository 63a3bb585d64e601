#pragma once
// Reward networks and their ensemble.
//
// Image net (ERL-VLM / RL-VLM-F): 4 conv layers (kernels 5,3,3,3; strides 3,2,2,2; channels
// 16,32,64,128; no padding; ReLU), flatten, one linear to 1, tanh; RGB in [0,1].
// State-action net: `layers` x `hidden` linear + LeakyReLU, linear to 1, tanh.
// The ensemble's reward is the mean of its members.
#include <torch/torch.h>

#include <functional>
#include <string>
#include <vector>

#include "erlvlm/compute/threads.h"
#include "erlvlm/reward/config.h"

namespace erlvlm::reward {
namespace kernels {
template <typename T>
class ImageNets;
}

struct ImageRewardNetImpl : torch::nn::Module {
  explicit ImageRewardNetImpl(int64_t image_size);
  torch::Tensor forward(const torch::Tensor& images);  // [B,3,S,S] float in [0,1] -> [B]
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, conv4{nullptr};
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(ImageRewardNet);

struct MlpRewardNetImpl : torch::nn::Module {
  MlpRewardNetImpl(int64_t input_dim, int64_t hidden, int64_t layers);
  torch::Tensor forward(const torch::Tensor& inputs);  // [B,D] -> [B]
  torch::nn::Sequential body{nullptr};
};
TORCH_MODULE(MlpRewardNet);

// Smallest square image the conv stack accepts (each layer's output must be >= 1 pixel).
constexpr int64_t kMinImageSize = 47;

// The conv stack reads every input pixel only at sizes 47 + 24k (47, 71, 95, ..., 215, 239): at
// any other its strides leave the last rows and columns unread (at 64 px rows and columns
// 47-63, at 224 px 215-223). The largest such size <= image_size, which builds the same net
// (the same layers and head) as image_size; RewardEnsemble resizes its frames to it by area, so
// every pixel a user gives reaches the reward. Throws below kMinImageSize.
int64_t covered_image_size(int64_t image_size);

class RewardEnsemble {
 public:
  explicit RewardEnsemble(const NetSpec& spec, uint64_t seed = 1);

  const NetSpec& spec() const { return spec_; }
  // The image CNN's input side: covered_image_size(spec().image_size). Frames of image_size
  // are resized to it (image_input); 0 for the MLP.
  int64_t input_size() const { return input_size_; }
  int64_t size() const { return static_cast<int64_t>(members_.size()); }
  std::vector<torch::Tensor> parameters() const;

  // Per-frame rewards of member m. `frames` is uint8 [B,3,S,S] (images, scaled to [0,1] here),
  // float images from image_input(), or float [B,D] (state-action vectors). Keeps autograd
  // unless called under NoGradGuard.
  torch::Tensor member_rewards(int64_t member, const torch::Tensor& frames);

  // Inference, no gradient: rewards of every member [E,B] and their mean [B], in chunks of
  // `batch` frames so memory stays bounded.
  torch::Tensor all_member_rewards(const torch::Tensor& frames, int64_t batch = 256);
  torch::Tensor mean_rewards(const torch::Tensor& frames, int64_t batch = 256);

  // The image CNN's inference (rewards of uint8 frames) runs every layer by hand
  // (src/reward/conv_infer_kernel.h) where the CPU has AVX-512, in float, or with
  // set_inference_bf16(true) in bfloat16 (weights, activations; sums in float): faster on an
  // AVX512-BF16 CPU (bench_reward's BM_Inference), rewards within 3e-3 of float
  // (reward_infer_precision; tests/reward/ensemble_test.cc measures it). Training stays float
  // (torch's modules): the packed copy of the weights follows every change of the float ones
  // (optimiser steps, load). bf16 throws where the CPU has no AVX512-BF16.
  void set_inference_bf16(bool on);
  bool inference_bf16() const { return bf16_; }

  // The frame that most frames resemble, uint8 [3, S, S] (a run's first: the camera is fixed);
  // undefined forgets it. The hand-written inference then computes, layer by layer, only the
  // outputs that a frame's differences from it reach (kernels::ImageNets::set_reference): the
  // same rewards bit for bit, in a fraction of the time where little moved.
  void set_reference_frame(const torch::Tensor& frame);
  bool has_reference_frame() const { return reference_frame_.defined(); }

  void train_mode(bool on);

  // A model directory: model.yaml (the spec, enough to rebuild) + member_<i>.pt.
  void save(const std::string& dir, const std::string& extra_yaml = "") const;
  static RewardEnsemble load(const std::string& dir);

 private:
  NetSpec spec_;
  int64_t input_size_ = 0;
  std::vector<torch::nn::AnyModule> members_;
  std::vector<std::shared_ptr<torch::nn::Module>> modules_;
  torch::Tensor input_buffer_;  // reused input of all_member_rewards (float or bf16)
  // The hand-written nets: every member's weights packed (in bf16 with set_inference_bf16), and
  // per float parameter the (storage, version) they were packed from; any in-place change bumps
  // a tensor's version, and the nets are packed again.
  bool bf16_ = false;
  std::vector<torch::Tensor> float_params_;
  std::vector<std::pair<const void*, int64_t>> packed_from_;
  std::shared_ptr<kernels::ImageNets<uint16_t>> bf16_nets_;
  std::shared_ptr<kernels::ImageNets<float>> f32_nets_;
  torch::Tensor reference_frame_;  // set_reference_frame's, uint8 [3, S, S]
  bool reference_given_ = true;    // whether the nets of the precision set have reference_frame_
  // Whether the image CNN's inference runs by hand on this CPU (in the precision set).
  bool own_inference() const;
  // Packs the nets of the precision set where a parameter changed since they were packed,
  // and gives them the reference frame where they lack it.
  void pack_inference_nets();
  // Every member's rewards of images [n,3,S,S] (channels-last, float or bf16 as set) into
  // columns [column, column + n) of out [E, N], on the calling thread.
  void own_image_rewards(const torch::Tensor& images, torch::Tensor& out, int64_t column);
};

// The image CNN's input: the frames of rows [first, first + count) of `images` (uint8
// [N, ..., 3, S, S]; the dims between N and the channels are frames of one row, e.g. a
// segment's H) written into `out` (float [count * frames, 3, size, size], channels-last,
// resized here) scaled to [0, 1]. size 0 keeps S; a size < S (square frames) resizes by area,
// every input pixel counting with its overlap (RewardEnsemble gives input_size()). `rows`,
// when given, picks the rows instead (rows[first..]); with fill = false `out` is only sized.
// dtype kBFloat16 writes bfloat16 (round to nearest even). One pass per frame: an
// index_select, a channels-last transpose and a float conversion each streamed the whole batch
// through memory (bench_reward's BM_ImageInput).
void image_input(const torch::Tensor& images, const int64_t* rows, int64_t first, int64_t count,
                 torch::Tensor& out, bool fill = true, torch::ScalarType dtype = torch::kFloat32, int64_t size = 0);
torch::Tensor image_input(const torch::Tensor& images, const std::vector<int64_t>& rows, int64_t size = 0);

}  // namespace erlvlm::reward
