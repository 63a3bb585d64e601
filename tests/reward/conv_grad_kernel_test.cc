#include "conv_grad_kernel.h"
#include "kernel_level.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <thread>

#include "erlvlm/reward/ensemble.h"

namespace erlvlm::reward {
namespace {

bool float_kernels_skip() { return kernels::level() < kernels::level_for(false); }

// The kernel's weight and bias gradients against autograd's through torch's convolution, and
// with `relu` through max(conv + bias, 0) (the kernel also writing the gradient through it).
void expect_weight_grads_match(int64_t channels, int64_t filters, int64_t kernel, int64_t stride, int64_t size,
                               int64_t images, bool relu = false) {
  SCOPED_TRACE("channels " + std::to_string(channels) + " filters " + std::to_string(filters) + " kernel " +
               std::to_string(kernel) + " stride " + std::to_string(stride) + " size " + std::to_string(size) +
               (relu ? " relu" : ""));
  torch::manual_seed(channels + filters + kernel);
  auto x = torch::rand({images, channels, size, size}).contiguous(torch::MemoryFormat::ChannelsLast);
  auto w = (torch::randn({filters, channels, kernel, kernel}) * 0.1).requires_grad_();
  auto b = torch::randn({filters}).requires_grad_();
  auto y = torch::conv2d(x, w, b, stride);
  if (relu) y = y.relu().contiguous(torch::MemoryFormat::ChannelsLast);
  auto dy = torch::randn(y.sizes()).contiguous(torch::MemoryFormat::ChannelsLast);
  y.backward(dy);

  auto dw = torch::empty({filters, kernel, kernel, channels});
  auto db = torch::empty({filters});
  auto relu_dy = torch::full(y.sizes(), 7.0f).contiguous(torch::MemoryFormat::ChannelsLast);
  const auto relu_out = y.detach();
  kernels::conv_weight_grad(x.data_ptr<float>(), dy.data_ptr<float>(), images, size, size, channels, filters, kernel,
                            stride, dw.data_ptr<float>(), db.data_ptr<float>(),
                            relu ? relu_out.data_ptr<float>() : nullptr, relu ? relu_dy.data_ptr<float>() : nullptr);
  if (relu) {
    const auto expected_dy = torch::threshold_backward(dy, relu_out, 0);
    EXPECT_TRUE(torch::equal(relu_dy, expected_dy));
    const double passed = (expected_dy != 0).to(torch::kFloat64).mean().item<double>();
    EXPECT_GT(passed, 0.2);  // the ReLU both passes and blocks a good share
    EXPECT_LT(passed, 0.8);
  }
  auto expected_w = w.grad().permute({0, 2, 3, 1});  // [filters][ky][kx][channels], as dw
  const double scale = expected_w.abs().max().item<double>();
  EXPECT_LT((dw - expected_w).abs().max().item<double>(), 1e-4 * scale);
  EXPECT_LT((db - b.grad()).abs().max().item<double>(), 1e-4 * b.grad().abs().max().item<double>());
}

TEST(ConvWeightGrad, MatchesAutogradOnTheNetsShapesAndOthers) {
  if (float_kernels_skip()) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  // The 224 px net's four layers (kernel rows of 15, 48, 96 and 192 inputs: tiles of 15, 12
  // and 6 against 1, 2 and 4 filter blocks), then rows that only small tiles divide.
  expect_weight_grads_match(3, 16, 5, 3, 224, 2);
  expect_weight_grads_match(16, 32, 3, 2, 74, 2);
  expect_weight_grads_match(32, 64, 3, 2, 36, 3);
  expect_weight_grads_match(64, 128, 3, 2, 17, 3);
  expect_weight_grads_match(7, 48, 1, 1, 9, 2);   // a row of 7: tiles of 1; 3 blocks
  expect_weight_grads_match(5, 16, 2, 1, 10, 2);  // a row of 10: tiles of 5
}

// Through the ReLU (the fit's layers: the gradient masked band by band, as the tiles read it).
TEST(ConvWeightGrad, ThroughTheReluMatchesAutogradAndWritesItsGradient) {
  if (float_kernels_skip()) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  expect_weight_grads_match(3, 16, 5, 3, 224, 2, true);
  expect_weight_grads_match(16, 32, 3, 2, 74, 2, true);
  expect_weight_grads_match(32, 64, 3, 2, 36, 3, true);
  expect_weight_grads_match(64, 128, 3, 2, 17, 3, true);
  expect_weight_grads_match(7, 48, 1, 1, 9, 2, true);  // bands of several rows; 3 blocks
}

// The AVX2 loops (CPUs without AVX-512: tiles of at most 6 inputs against one block) on every
// CPU that has AVX2, with and without the ReLU.
TEST(ConvWeightGrad, Avx2LoopsMatchAutograd) {
  if (float_kernels_skip()) GTEST_SKIP() << "no AVX2 at this CPU level";
  kernels::LevelCap avx2(CpuLevel::Avx2);
  for (bool relu : {false, true}) {
    expect_weight_grads_match(3, 16, 5, 3, 224, 2, relu);  // tiles of 5
    expect_weight_grads_match(16, 32, 3, 2, 74, 2, relu);  // 6, two blocks
    expect_weight_grads_match(64, 128, 3, 2, 17, 3, relu);
    expect_weight_grads_match(7, 48, 1, 1, 9, 2, relu);    // tiles of 1; 3 blocks
    expect_weight_grads_match(2, 16, 2, 1, 10, 2, relu);   // a row of 4: tiles of 4
    expect_weight_grads_match(3, 16, 1, 1, 6, 1, relu);    // a row of 3: tiles of 3
    expect_weight_grads_match(7, 16, 2, 1, 9, 2, relu);    // a row of 14: tiles of 2
  }
}

// The whole net's gradients in a float fit (the kernel's weight gradients, oneDNN's input
// gradients) against the same maths written with torch's functional
// convolution.
void expect_fit_gradients_are_autograds_own() {
  torch::manual_seed(5);
  ImageRewardNet net(64);
  auto x = torch::rand({6, 3, 64, 64}).contiguous(torch::MemoryFormat::ChannelsLast);
  auto target = torch::rand({6});
  ((net->forward(x) - target).pow(2)).sum().backward();
  std::vector<torch::Tensor> own;
  for (auto& p : net->parameters()) own.push_back(p.grad().clone()), p.mutable_grad().zero_();

  auto h = x;
  for (auto* conv : {&net->conv1, &net->conv2, &net->conv3, &net->conv4})
    h = torch::conv2d(h, (*conv)->weight, (*conv)->bias, (*(*conv)->options.stride())[0]).relu();
  ((torch::tanh(net->head(h.flatten(1))).squeeze(1) - target).pow(2)).sum().backward();
  const auto params = net->parameters();
  ASSERT_EQ(params.size(), own.size());
  for (size_t i = 0; i < params.size(); ++i) {
    const auto& expected = params[i].grad();
    ASSERT_GT(expected.abs().max().item<double>(), 0.0) << "parameter " << i;
    EXPECT_LT((own[i] - expected).abs().max().item<double>(), 1e-4 * expected.abs().max().item<double>())
        << "parameter " << i;
  }
}

TEST(ConvWeightGrad, TheNetsFitGradientsAreAutogradsOwn) {
  if (float_kernels_skip()) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  expect_fit_gradients_are_autograds_own();
}

TEST(ConvWeightGrad, TheNetsFitGradientsAreAutogradsOwnWithTheAvx2Loops) {
  if (float_kernels_skip()) GTEST_SKIP() << "no AVX2 at this CPU level";
  kernels::LevelCap avx2(CpuLevel::Avx2);
  expect_fit_gradients_are_autograds_own();
}

}  // namespace
}  // namespace erlvlm::reward
