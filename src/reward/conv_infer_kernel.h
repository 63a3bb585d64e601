#pragma once
// The image CNN's inference by hand (and, in float, a fit's forward: ConvReluByHand in
// ensemble.cc), in bfloat16 (AVX512-BF16 dot products, vdpbf16ps: two products per float lane)
// or in float (AVX-512 FMAs, or AVX2's on CPUs without AVX-512). Every layer broadcasts each
// input (a pair of them in bf16) once against up to 64 filters, accumulates in float, and fuses
// the bias and the ReLU into the store; oneDNN's kernels ran conv1 (3 input channels) at a
// fraction of the machine's speed and the later layers at about half of these loops' (bench_reward's
// BM_ConvLayer, docs/PERFORMANCE.md). Given a reference image (a run's first frame), ImageNets
// computes only the boxes of each layer that an image's differences from it reach
// (ConvRelu::run_box, image_nets_reference.cc): the same rewards bit for bit, faster relabelling.
// Torch-free. Which loops run is kernel_level.h's one choice: level() >= level_for(bf16), each
// instruction set's loops in a file of their own (conv_infer_avx512.cc, conv_infer_avx2.cc).
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include "erlvlm/core/aligned_vector.h"

namespace erlvlm::reward::kernels {

// float -> bfloat16 bits, rounded to nearest even (as c10::BFloat16; inputs here are finite).
inline uint16_t bf16_bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return static_cast<uint16_t>((u + 0x7FFFu + ((u >> 16) & 1u)) >> 16);
}

// The element type of a precision's images and activations: bfloat16 bits (uint16_t) or float.
// A convolution without padding, max(conv + bias, 0), over channels-last images, for one or
// more banks of filters that read the same input (the members' conv1 all read the frame: one
// pass computes them all).
template <typename T>
class ConvRelu {
  static_assert(std::is_same_v<T, uint16_t> || std::is_same_v<T, float>, "bf16 bits or float");

 public:
  static constexpr bool kBf16 = std::is_same_v<T, uint16_t>;
  // A unit of the packed weights (see units_): one float, or a bf16 pair in one word.
  using Unit = std::conditional_t<kBf16, uint32_t, float>;
  // Units per kernel row of `inputs` inputs, counting a bf16 half pair.
  static constexpr int64_t units_per_row(int64_t inputs) { return kBf16 ? (inputs + 1) / 2 : inputs; }
  // weights[b]: bank b's float weights [filters, channels, kernel, kernel] (torch's layout,
  // contiguous), biases[b]: [filters]; filters a multiple of 16. Rounded to bfloat16 in bf16.
  void pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases, int64_t filters,
            int64_t channels, int64_t kernel, int64_t stride);
  int64_t banks() const { return banks_; }
  int64_t filters() const { return filters_; }
  int64_t channels() const { return channels_; }
  int64_t kernel() const { return kernel_; }
  int64_t stride() const { return stride_; }
  int64_t output_size(int64_t input_size) const;

  // `images`: n images [height, width, channels], contiguous; out[b]: bank b's n x [oh, ow,
  // filters]. Runs on the calling thread.
  void run(const T* images, int64_t n, int64_t height, int64_t width, T* const* out) const;
  // Output pixels [y0, y1) x [x0, x1) of one image, into out[b] laid out as the whole output
  // [oh, ow, filters]; the others are left as they are. Each pixel is the same sum, in the
  // same order, as run() makes it.
  struct Box {
    int64_t y0, y1, x0, x1;
  };
  void run_box(const T* image, int64_t height, int64_t width, T* const* out, const Box& box) const;

 private:
  // run()'s loops over images whose rows lie `row_stride` elements apart, output rows
  // `out_pitch` apart from element `out_offset` of each bank on.
  void run_strided(const T* images, int64_t n, int64_t height, int64_t width, int64_t row_stride, T* const* out,
                   int64_t out_offset, int64_t out_pitch) const;
  int64_t filters_ = 0, channels_ = 0, kernel_ = 0, stride_ = 0, banks_ = 0;
  // [kernel row][unit][block of 16 filters][filter]. In float a unit is one input of the row
  // (kx-major, channels inner, as the images lie); in bf16 it is a pair of consecutive inputs,
  // their two bf16 weights in one word, and a row of odd length ends with a half pair whose
  // upper weight is 0. Block k is bank k / (filters / 16).
  CacheAlignedVector<Unit> units_;  // on cache lines, as the loops load whole lines of them
  CacheAlignedVector<float> bias_;  // [block][filter], bf16-rounded in bf16
};
using ConvBf16 = ConvRelu<uint16_t>;
using ConvF32 = ConvRelu<float>;

// The whole image reward net of every ensemble member (ImageRewardNet's layers: convolutions
// with ReLU, then the linear head and tanh), one image at a time so that each image's
// activations stay in the core's cache.
template <typename T>
class ImageNets {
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

  // Every member's reward of n images [size, size, 3] (channels-last): member m's reward of
  // image i into out[m * member_stride + i]. Runs on the calling thread.
  void rewards(const T* images, int64_t n, int64_t size, float* out, int64_t member_stride) const;

  // The image most inputs resemble, [size, size, 3] (a run's first frame: its camera is fixed,
  // and most of every later frame repeats it); null forgets it. rewards() then finds the box of
  // pixels where each image differs from it, computes in each layer only the outputs whose
  // windows reach what changed, and takes the others from the reference's activations, kept
  // here (pack() computes them again). The rewards are bit for bit those without a
  // reference: every output is the same sum in the same order (ConvRelu::run_box).
  void set_reference(const T* image);
  bool has_reference() const { return !reference_image_.empty(); }

 private:
  using Box = typename ConvRelu<T>::Box;
  // One image's activations: conv1 of every member, then [member][layer] for the others.
  struct Activations {
    CacheAlignedVector<T> first;
    std::vector<std::vector<CacheAlignedVector<T>>> rest;
  };
  // The image's rewards, given `acts` holding the activations of an image that differs from
  // it only within `changed` (input pixels): each layer's outputs that the change reaches are
  // computed into `acts` and their boxes appended to `computed` (conv1's, then each member's
  // layers in order). A full box computes everything.
  void forward_in_place(const T* image, const Box& changed, Activations& acts, float* out, int64_t member_stride,
                        std::vector<Box>* computed) const;
  void rewards_against_reference(const T* images, int64_t n, float* out, int64_t member_stride) const;
  // One image's rewards without a reference: out[m * member_stride] for member m.
  void image_rewards(const T* image, float* out, int64_t member_stride) const;
  void compute_reference();
  int64_t first_offset(int64_t m) const;  // member m's conv1 outputs in Activations::first
  float member_reward(int64_t m, const T* last) const;  // the head and tanh on the last activations

  ConvRelu<T> first_;                           // conv1 of all members (one bank each)
  std::vector<std::vector<ConvRelu<T>>> rest_;  // [member][layer]
  std::vector<CacheAlignedVector<float>> heads_;      // [member]: channels-last order, bf16-rounded in bf16
  std::vector<float> head_bias_;
  int64_t image_size_ = 0;
  std::vector<int64_t> sides_;  // each layer's output side: conv1, then the others
  std::vector<T> reference_image_;
  Activations reference_;
  std::vector<float> reference_rewards_;  // [member]
  uint64_t reference_id_ = 0;             // new for every reference computed: threads' copies follow it
};
using ImageNetsBf16 = ImageNets<uint16_t>;
using ImageNetsF32 = ImageNets<float>;

}  // namespace erlvlm::reward::kernels
