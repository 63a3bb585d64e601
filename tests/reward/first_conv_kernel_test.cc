#include "first_conv_kernel.h"

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>
#include <torch/torch.h>

#include "erlvlm/core/system.h"

namespace erlvlm::reward::kernels {
namespace {

struct Shape {
  int64_t channels, kernel, stride, height, width, members;
};

// Input memory that ends where an unreadable page begins: a read past the images faults.
class GuardedImages {
 public:
  explicit GuardedImages(int64_t elements) {
    const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
    const size_t bytes = static_cast<size_t>(elements) * sizeof(uint16_t);
    size_ = (bytes + page - 1) / page * page + page;
    base_ = static_cast<char*>(mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0));
    EXPECT_NE(base_, MAP_FAILED);
    EXPECT_EQ(mprotect(base_ + size_ - page, page, PROT_NONE), 0);
    data_ = reinterpret_cast<uint16_t*>(base_ + size_ - page - bytes);
  }
  ~GuardedImages() { munmap(base_, size_); }
  uint16_t* data() { return data_; }

 private:
  char* base_ = nullptr;
  size_t size_ = 0;
  uint16_t* data_ = nullptr;
};

// The kernel's output against torch's float convolution + ReLU of the same bf16-rounded values.
void expect_matches_torch(const Shape& s, int64_t images) {
  SCOPED_TRACE("channels " + std::to_string(s.channels) + " kernel " + std::to_string(s.kernel) + " stride " +
               std::to_string(s.stride) + " " + std::to_string(s.height) + "x" + std::to_string(s.width) +
               " members " + std::to_string(s.members));
  torch::manual_seed(s.channels * 100 + s.kernel * 10 + s.members);
  auto x = torch::rand({images, s.channels, s.height, s.width}).to(torch::kBFloat16);
  std::vector<torch::Tensor> weights, biases;
  std::vector<const float*> weight_ptrs, bias_ptrs;
  for (int64_t m = 0; m < s.members; ++m) {
    weights.push_back(torch::randn({16, s.channels, s.kernel, s.kernel}) * 0.3);
    biases.push_back(torch::randn({16}) * 0.1);
    weight_ptrs.push_back(weights.back().data_ptr<float>());
    bias_ptrs.push_back(biases.back().data_ptr<float>());
  }
  FirstConvBf16 conv;
  conv.pack(weight_ptrs, bias_ptrs, s.channels, s.kernel, s.stride);
  ASSERT_EQ(conv.members(), s.members);
  const int64_t oh = conv.output_size(s.height), ow = conv.output_size(s.width);
  ASSERT_EQ(oh, (s.height - s.kernel) / s.stride + 1);

  auto nhwc = x.permute({0, 2, 3, 1}).contiguous();
  GuardedImages input(nhwc.numel());
  std::memcpy(input.data(), nhwc.data_ptr<at::BFloat16>(), nhwc.numel() * sizeof(uint16_t));
  std::vector<torch::Tensor> outs;
  std::vector<uint16_t*> out_ptrs;
  for (int64_t m = 0; m < s.members; ++m) {
    outs.push_back(torch::full({images, oh, ow, 16}, 7.0, torch::kBFloat16));  // all overwritten
    out_ptrs.push_back(reinterpret_cast<uint16_t*>(outs.back().data_ptr<at::BFloat16>()));
  }
  conv.run(input.data(), images, s.height, s.width, out_ptrs.data());

  for (int64_t m = 0; m < s.members; ++m) {
    auto w = weights[m].to(torch::kBFloat16).to(torch::kFloat32);
    auto b = biases[m].to(torch::kBFloat16).to(torch::kFloat32);
    auto expected = torch::conv2d(x.to(torch::kFloat32), w, b, s.stride).relu().permute({0, 2, 3, 1});
    auto got = outs[m].to(torch::kFloat32);
    // The float sum rounded once to bf16: within half a bf16 step (2^-9 relative) plus float
    // accumulation noise.
    auto excess = (got - expected).abs() - (expected.abs() * std::ldexp(1.0, -8) + 1e-5);
    EXPECT_LE(excess.max().item<double>(), 0.0) << "member " << m;
    EXPECT_GT((expected > 0).to(torch::kFloat32).mean().item<double>(), 0.2);  // ReLU not all zero
    EXPECT_EQ((got < 0).sum().item<int64_t>(), 0);
  }
}

TEST(FirstConvBf16, MatchesTorchOnTheNetsShapeAndOthers) {
  if (!cpu_has_native_bf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  // The reward CNN's conv1 (3 channels, 5x5, stride 3; rows of 15 inputs: a half pair), three
  // members; then even and odd row lengths, widths that leave a tail after blocks of 8 output
  // pixels, non-square images, and member counts around the kernel's group of 3.
  expect_matches_torch({3, 5, 3, 56, 56, 3}, 3);
  expect_matches_torch({1, 3, 1, 13, 29, 1}, 2);
  expect_matches_torch({2, 3, 2, 20, 35, 2}, 2);
  expect_matches_torch({4, 2, 1, 9, 17, 4}, 2);
  expect_matches_torch({3, 5, 3, 26, 41, 5}, 1);
}

TEST(FirstConvBf16, RefusesToRunUnpacked) {
  FirstConvBf16 conv;
  uint16_t pixel[3] = {0, 0, 0};
  uint16_t* out[1] = {pixel};
  EXPECT_ANY_THROW(conv.run(pixel, 1, 1, 1, out));
}

}  // namespace
}  // namespace erlvlm::reward::kernels
