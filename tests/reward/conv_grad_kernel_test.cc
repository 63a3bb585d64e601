#include "conv_grad_kernel.h"
#include "float_isa.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <thread>

#include "erlvlm/reward/ensemble.h"

namespace erlvlm::reward {
namespace {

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
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "neither AVX-512 nor AVX2 on this CPU";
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
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "neither AVX-512 nor AVX2 on this CPU";
  expect_weight_grads_match(3, 16, 5, 3, 224, 2, true);
  expect_weight_grads_match(16, 32, 3, 2, 74, 2, true);
  expect_weight_grads_match(32, 64, 3, 2, 36, 3, true);
  expect_weight_grads_match(64, 128, 3, 2, 17, 3, true);
  expect_weight_grads_match(7, 48, 1, 1, 9, 2, true);  // bands of several rows; 3 blocks
}

// The AVX2 loops (CPUs without AVX-512: tiles of at most 6 inputs against one block) on every
// CPU that has AVX2, with and without the ReLU.
TEST(ConvWeightGrad, Avx2LoopsMatchAutograd) {
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "no AVX2 on this CPU";
  kernels::Avx2FloatLoopsScope avx2;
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

// The input-gradient kernel (AVX2) against autograd's, over images of height x width.
void expect_input_grads_match(int64_t channels, int64_t filters, int64_t kernel, int64_t stride, int64_t height,
                              int64_t width, int64_t images) {
  SCOPED_TRACE("channels " + std::to_string(channels) + " filters " + std::to_string(filters) + " kernel " +
               std::to_string(kernel) + " stride " + std::to_string(stride) + " size " + std::to_string(height) + "x" +
               std::to_string(width));
  torch::manual_seed(channels + filters + height);
  auto x = torch::rand({images, channels, height, width}).contiguous(torch::MemoryFormat::ChannelsLast).requires_grad_();
  auto w = torch::randn({filters, channels, kernel, kernel}) * 0.1;
  auto y = torch::conv2d(x, w, {}, stride);
  auto dy = torch::randn(y.sizes()).contiguous(torch::MemoryFormat::ChannelsLast);
  y.backward(dy);
  // NaN first: every pixel must be written, those no window reaches with 0.
  auto dx = torch::full(x.sizes(), std::nanf("")).contiguous(torch::MemoryFormat::ChannelsLast);
  kernels::conv_input_grad(dy.data_ptr<float>(), w.data_ptr<float>(), images, height, width, channels, filters, kernel,
                           stride, dx.data_ptr<float>());
  const auto& expected = x.grad();
  EXPECT_LT((dx - expected).abs().max().item<double>(), 1e-4 * expected.abs().max().item<double>());
}

TEST(ConvInputGrad, Avx2LoopsMatchAutogradOnTheNetsShapesAndOthers) {
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "no AVX2 on this CPU";
  kernels::Avx2FloatLoopsScope avx2;
  ASSERT_TRUE(kernels::conv_input_grad_available());
  // The 224 px net's conv2-conv4 (1,296, 289 and 64 output pixels: passes of 6 and tails of 1
  // and 4; the last input row and column of conv2's 74 reached by no window), then images whose
  // pixel counts leave tails of 2, 3 and 5, a stride of 1, and several channel blocks.
  expect_input_grads_match(16, 32, 3, 2, 74, 74, 2);
  expect_input_grads_match(32, 64, 3, 2, 36, 36, 3);
  expect_input_grads_match(64, 128, 3, 2, 17, 17, 2);
  expect_input_grads_match(16, 16, 3, 2, 5, 9, 2);   // 2 x 4 pixels
  expect_input_grads_match(16, 48, 3, 2, 7, 7, 1);   // 9 pixels
  expect_input_grads_match(32, 16, 3, 2, 3, 11, 2);  // one row of 5
  expect_input_grads_match(48, 24, 2, 1, 6, 6, 2);   // stride 1: overlapping windows; 3 blocks
  expect_input_grads_match(16, 16, 1, 2, 7, 5, 1);   // a kernel smaller than the stride: gaps
  expect_input_grads_match(16, 16, 2, 3, 8, 7, 2);
  expect_input_grads_match(16, 32, 5, 3, 11, 10, 2);  // conv1's kernel and stride
}

// Rating fits run the kernel on one thread per half-batch, preference fits on all threads at
// once: calls from two threads give each its own result.
TEST(ConvInputGrad, CallsFromTwoThreadsAtOnceAgree) {
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "no AVX2 on this CPU";
  kernels::Avx2FloatLoopsScope avx2;
  torch::manual_seed(9);
  auto w = torch::randn({32, 16, 3, 3});
  auto dy = torch::randn({4, 36, 36, 32});  // [n][oh][ow][filters]
  std::vector<torch::Tensor> dx(2);
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t)
    threads.emplace_back([&, t] {
      dx[t] = torch::empty({4, 74, 74, 16});
      for (int rep = 0; rep < 3; ++rep)
        kernels::conv_input_grad(dy.data_ptr<float>(), w.data_ptr<float>(), 4, 74, 74, 16, 32, 3, 2, dx[t].data_ptr<float>());
    });
  for (auto& th : threads) th.join();
  auto one = torch::empty({4, 74, 74, 16});
  kernels::conv_input_grad(dy.data_ptr<float>(), w.data_ptr<float>(), 4, 74, 74, 16, 32, 3, 2, one.data_ptr<float>());
  EXPECT_TRUE(torch::equal(dx[0], one));
  EXPECT_TRUE(torch::equal(dx[1], one));
}

// The whole net's gradients in a float fit (the kernel's weight gradients, input gradients by
// hand on AVX2 and oneDNN's on AVX-512) against the same maths written with torch's functional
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
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "neither AVX-512 nor AVX2 on this CPU";
  expect_fit_gradients_are_autograds_own();
}

TEST(ConvWeightGrad, TheNetsFitGradientsAreAutogradsOwnWithTheAvx2Loops) {
  if (!kernels::conv_weight_grad_available()) GTEST_SKIP() << "no AVX2 on this CPU";
  kernels::Avx2FloatLoopsScope avx2;
  expect_fit_gradients_are_autograds_own();
}

}  // namespace
}  // namespace erlvlm::reward
