#pragma once
// The image CNN's bf16 inference by hand, with AVX512-BF16 dot products (vdpbf16ps: two
// products per float lane). oneDNN's bf16 kernels ran conv1 (3 input channels) at a fraction of
// the machine's speed and the later layers at about half of what these loops reach
// (bench_reward's BM_ConvBf16Layer: 340-420 GFLOP/s a core, against 422 for vdpbf16ps alone);
// here every layer broadcasts each pair of inputs once against up to 64 filters, accumulates
// in float, and fuses the bias and the ReLU into the store. A torch-free translation unit: the AVX-512
// code is compiled per function (target attributes) and reached only where the CPU has
// AVX512-BF16 (set_inference_bf16 checks it).
#include <cstdint>
#include <cstring>
#include <vector>

namespace erlvlm::reward::kernels {

// float -> bfloat16 bits, rounded to nearest even (as c10::BFloat16; inputs here are finite).
inline uint16_t bf16_bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return static_cast<uint16_t>((u + 0x7FFFu + ((u >> 16) & 1u)) >> 16);
}

// A convolution without padding, max(conv + bias, 0), over channels-last bfloat16 images, for
// one or more banks of filters that read the same input (the members' conv1 all read the
// frame: one pass computes them all).
class ConvBf16 {
 public:
  // weights[b]: bank b's float weights [filters, channels, kernel, kernel] (torch's layout,
  // contiguous), biases[b]: [filters]; filters a multiple of 16. Rounded to bfloat16 here.
  void pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases, int64_t filters,
            int64_t channels, int64_t kernel, int64_t stride);
  int64_t banks() const { return banks_; }
  int64_t filters() const { return filters_; }
  int64_t channels() const { return channels_; }
  int64_t output_size(int64_t input_size) const;

  // `images`: n images [height, width, channels] of bfloat16 bits, contiguous; out[b]: bank
  // b's n x [oh, ow, filters] bfloat16 bits. Runs on the calling thread.
  void run(const uint16_t* images, int64_t n, int64_t height, int64_t width, uint16_t* const* out) const;

 private:
  int64_t filters_ = 0, channels_ = 0, kernel_ = 0, stride_ = 0, banks_ = 0;
  // [kernel row][input pair][block of 16 filters][filter]: the two bf16 weights of a pair of
  // consecutive inputs of the row (kx-major, channels inner, as the images lie); a row of odd
  // length ends with a half pair whose upper weight is 0. Block k is bank k / (filters / 16).
  std::vector<uint32_t> pairs_;
  std::vector<float> bias_;  // [block][filter], bf16-rounded
};

// The whole image reward net of every ensemble member in bf16 (ImageRewardNet's layers:
// convolutions with ReLU, then the linear head and tanh), one image at a time so that each
// image's activations stay in the core's cache.
class ImageNetsBf16 {
 public:
  struct Layer {
    const float* weight;  // [filters, channels, kernel, kernel]
    const float* bias;    // [filters]
    int64_t filters, channels, kernel, stride;
  };
  struct Member {
    std::vector<Layer> convs;  // in order; every member's have the same shapes
    const float* head_weight;  // [filters * s * s] in torch's flatten order (channel-major)
    float head_bias;
  };
  // For square images of `image_size` pixels (the head's input size follows from it).
  void pack(const std::vector<Member>& members, int64_t image_size);
  int64_t members() const { return static_cast<int64_t>(heads_.size()); }

  // Every member's reward of n images [size, size, 3] of bfloat16 bits (channels-last):
  // member m's reward of image i into out[m * member_stride + i]. Runs on the calling thread.
  void rewards(const uint16_t* images, int64_t n, int64_t size, float* out, int64_t member_stride) const;

 private:
  ConvBf16 first_;                            // conv1 of all members (one bank each)
  std::vector<std::vector<ConvBf16>> rest_;   // [member][layer]
  std::vector<std::vector<float>> heads_;     // [member]: bf16-rounded weights, channels-last order
  std::vector<float> head_bias_;
  int64_t image_size_ = 0;
};

}  // namespace erlvlm::reward::kernels
