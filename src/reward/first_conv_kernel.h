#pragma once
// The image CNN's first convolution (3 input channels) for bf16 inference, by hand with
// AVX512-BF16 dot products. With 3 input channels oneDNN's bf16 kernels run it at a fraction of
// the machine's speed: it took ~43% of a member's bf16 inference here although it does ~30% of
// the arithmetic. This kernel computes every member's filters from one load of each input
// pair, accumulates in float, and fuses the bias and the ReLU into the store. Its own
// translation unit without torch: the AVX-512 code is compiled per function (target
// attributes) and reached only where the CPU has AVX512-BF16 (set_inference_bf16 checks it).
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

class FirstConvBf16 {
 public:
  static constexpr int64_t kFilters = 16;  // per member: one AVX-512 register of floats

  // Each member's float weights [16, channels, kernel, kernel] (contiguous, in that order) and
  // bias [16]; they are rounded to bfloat16 as the bf16 copy of the net is.
  void pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases,
            int64_t channels, int64_t kernel, int64_t stride);
  int64_t members() const { return members_; }
  int64_t output_size(int64_t input_size) const;

  // `images`: n images [height, width, channels] of bfloat16 bits, contiguous (the
  // channels-last layout); out[m]: member m's n x [oh, ow, 16] bfloat16 bits,
  // max(conv + bias, 0). Runs on the calling thread.
  void run(const uint16_t* images, int64_t n, int64_t height, int64_t width, uint16_t* const* out) const;

 private:
  int64_t channels_ = 0, kernel_ = 0, stride_ = 0, members_ = 0;
  // [kernel row][input pair][member][filter]: the two bf16 weights of a pair of consecutive
  // inputs of the row (kx-major, channels inner, as the images lie); a row of odd length ends
  // with a half pair whose upper weight is 0.
  std::vector<uint32_t> pairs_;
  std::vector<float> bias_;  // [member][filter], bf16-rounded
};

}  // namespace erlvlm::reward::kernels
