#include "conv_infer_kernel.h"
#include "float_isa.h"

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>
#include <torch/torch.h>

#include "erlvlm/core/system.h"

namespace erlvlm::reward::kernels {
namespace {

struct Shape {
  int64_t channels, kernel, stride, height, width, banks, filters = 16;
};

// Input memory that ends where an unreadable page begins: a read past the images faults.
template <typename T>
class GuardedImages {
 public:
  explicit GuardedImages(int64_t elements) {
    const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
    const size_t bytes = static_cast<size_t>(elements) * sizeof(T);
    size_ = (bytes + page - 1) / page * page + page;
    base_ = static_cast<char*>(mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0));
    EXPECT_NE(base_, MAP_FAILED);
    EXPECT_EQ(mprotect(base_ + size_ - page, page, PROT_NONE), 0);
    data_ = reinterpret_cast<T*>(base_ + size_ - page - bytes);
  }
  ~GuardedImages() { munmap(base_, size_); }
  T* data() { return data_; }

 private:
  char* base_ = nullptr;
  size_t size_ = 0;
  T* data_ = nullptr;
};

// The kernel's output against torch's float convolution + ReLU of the same values (in bf16:
// rounded to bf16).
template <typename T>
void expect_matches_torch(const Shape& s, int64_t images) {
  constexpr bool bf16 = ConvRelu<T>::kBf16;
  const auto dtype = bf16 ? torch::kBFloat16 : torch::kFloat32;
  SCOPED_TRACE("channels " + std::to_string(s.channels) + " kernel " + std::to_string(s.kernel) + " stride " +
               std::to_string(s.stride) + " " + std::to_string(s.height) + "x" + std::to_string(s.width) +
               " banks " + std::to_string(s.banks) + " filters " + std::to_string(s.filters));
  torch::manual_seed(s.channels * 100 + s.kernel * 10 + s.banks + s.filters);
  auto x = torch::rand({images, s.channels, s.height, s.width}).to(dtype);
  std::vector<torch::Tensor> weights, biases;
  std::vector<const float*> weight_ptrs, bias_ptrs;
  // Weights scaled by the fan-in so that every layer's outputs stay near 1.
  const double scale = 0.3 * std::sqrt(15.0 / static_cast<double>(s.channels * s.kernel * s.kernel));
  for (int64_t m = 0; m < s.banks; ++m) {
    weights.push_back(torch::randn({s.filters, s.channels, s.kernel, s.kernel}) * scale);
    biases.push_back(torch::randn({s.filters}) * 0.1);
    weight_ptrs.push_back(weights.back().data_ptr<float>());
    bias_ptrs.push_back(biases.back().data_ptr<float>());
  }
  ConvRelu<T> conv;
  conv.pack(weight_ptrs, bias_ptrs, s.filters, s.channels, s.kernel, s.stride);
  ASSERT_EQ(conv.banks(), s.banks);
  const int64_t oh = conv.output_size(s.height), ow = conv.output_size(s.width);
  ASSERT_EQ(oh, (s.height - s.kernel) / s.stride + 1);

  auto nhwc = x.permute({0, 2, 3, 1}).contiguous();
  GuardedImages<T> input(nhwc.numel());
  std::memcpy(input.data(), nhwc.data_ptr(), nhwc.numel() * sizeof(T));
  std::vector<torch::Tensor> outs;
  std::vector<T*> out_ptrs;
  for (int64_t m = 0; m < s.banks; ++m) {
    outs.push_back(torch::full({images, oh, ow, s.filters}, 7.0, dtype));  // all overwritten
    out_ptrs.push_back(static_cast<T*>(outs.back().data_ptr()));
  }
  conv.run(input.data(), images, s.height, s.width, out_ptrs.data());

  for (int64_t m = 0; m < s.banks; ++m) {
    auto w = weights[m].to(dtype).to(torch::kFloat32);
    auto b = biases[m].to(dtype).to(torch::kFloat32);
    auto expected = torch::conv2d(x.to(torch::kFloat32), w, b, s.stride).relu().permute({0, 2, 3, 1});
    auto got = outs[m].to(torch::kFloat32);
    // bf16: the float sum rounded once to bf16, within half a bf16 step (2^-9 relative); both:
    // plus float accumulation noise (the sums in another order).
    auto excess = (got - expected).abs() - (expected.abs() * (bf16 ? std::ldexp(1.0, -8) : 1e-5) + 1e-5);
    EXPECT_LE(excess.max().item<double>(), 0.0) << "bank " << m;
    EXPECT_GT((expected > 0).to(torch::kFloat32).mean().item<double>(), 0.2);  // ReLU not all zero
    EXPECT_EQ((got < 0).sum().item<int64_t>(), 0);
  }
}

// The reward CNN's conv1 (3 channels, 5x5, stride 3; rows of 15 inputs: a half pair in bf16)
// for three members at once, then conv2-conv4 as the 224 px net has them (16/32/64 channels into
// 32/64/128 filters; rows of 36, 17 and 8 outputs: full passes and tails). Then even and odd
// row lengths, widths that leave every tail length after the passes, non-square images, bank
// counts around the kernel's group of 4 blocks, and banks of several blocks.
template <typename T>
void expect_every_shape_matches_torch() {
  expect_matches_torch<T>({3, 5, 3, 56, 56, 3}, 3);
  expect_matches_torch<T>({16, 3, 2, 74, 74, 1, 32}, 2);
  expect_matches_torch<T>({32, 3, 2, 36, 36, 1, 64}, 2);
  expect_matches_torch<T>({64, 3, 2, 17, 17, 1, 128}, 2);
  expect_matches_torch<T>({1, 3, 1, 13, 29, 1}, 2);
  expect_matches_torch<T>({2, 3, 2, 20, 35, 2}, 2);
  expect_matches_torch<T>({4, 2, 1, 9, 17, 4}, 2);
  expect_matches_torch<T>({3, 5, 3, 26, 41, 5}, 1);
  expect_matches_torch<T>({5, 3, 1, 7, 30, 2, 48}, 2);  // 6 blocks: a pass of 4 and one of 2
  expect_matches_torch<T>({6, 2, 1, 5, 16, 1, 80}, 1);  // 5 blocks: 4 and 1
  // The nets' own layers run AVX-512 loops with their pixel step fixed at compile time (a fit's
  // conv1 of one member, the inference's of three, conv2-conv4), in passes of 16, 8, 12, 6 and
  // 8 pixels: rows of every length up to two passes, so that each of those loops runs every
  // tail. One output row and two: the AVX2 loops' passes of 6 run across rows, and these
  // images' pixel counts end in every remainder of 6.
  struct Layer { int64_t channels, kernel, stride, banks, filters, pass; };
  for (const Layer l : {Layer{3, 5, 3, 1, 16, 16}, Layer{3, 5, 3, 3, 16, 8}, Layer{16, 3, 2, 1, 32, 12},
                        Layer{32, 3, 2, 1, 64, 6}, Layer{64, 3, 2, 1, 128, 8}})
    for (int64_t height : {l.kernel, l.kernel + l.stride})
      for (int64_t ow = 1; ow <= 2 * l.pass; ++ow) {
        const int64_t width = (ow - 1) * l.stride + l.kernel;
        expect_matches_torch<T>({l.channels, l.kernel, l.stride, height, width, l.banks, l.filters}, 1);
      }
}

TEST(ConvBf16, MatchesTorchOnTheNetsShapesAndOthers) {
  if (!inference_kernels_available(true)) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  expect_every_shape_matches_torch<uint16_t>();
}

TEST(ConvF32, MatchesTorchOnTheNetsShapesAndOthers) {
  if (!inference_kernels_available(false)) GTEST_SKIP() << "neither AVX-512 nor AVX2 on this CPU";
  expect_every_shape_matches_torch<float>();
}

// The AVX2 loops (CPUs without AVX-512) on every CPU that has AVX2: passes of 6 pixels that run
// on across rows, one block of 16 filters at a time, the images above ending in every tail.
TEST(ConvF32, Avx2LoopsMatchTorchOnTheNetsShapesAndOthers) {
  if (!inference_kernels_available(false)) GTEST_SKIP() << "no AVX2 on this CPU";
  Avx2FloatLoopsScope avx2;
  expect_every_shape_matches_torch<float>();
}

TEST(ConvBf16, RefusesToRunUnpackedOrBadShapes) {
  ConvBf16 conv;
  uint16_t pixel[3] = {0, 0, 0};
  uint16_t* out[1] = {pixel};
  EXPECT_ANY_THROW(conv.run(pixel, 1, 1, 1, out));
  float w[3 * 24] = {}, b[24] = {};
  EXPECT_ANY_THROW(conv.pack({w}, {b}, 24, 3, 1, 1));  // filters not a multiple of 16
}

}  // namespace
}  // namespace erlvlm::reward::kernels
