#include "erlvlm/rl/dense.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <mutex>
#include <set>

#include "erlvlm/core/error.h"

using namespace erlvlm::rl;

namespace {

// A [rows, cols] view that is row-major, or column-major (the transpose of a row-major tensor).
torch::Tensor matrix(int64_t rows, int64_t cols, bool column_major) {
  return column_major ? torch::randn({cols, rows}).t() : torch::randn({rows, cols});
}

}  // namespace

TEST(Sgemm, MatchesTorchForEveryLayoutOfItsOperands) {
  torch::manual_seed(0);
  for (int layout = 0; layout < 8; ++layout) {
    auto a = matrix(37, 19, layout & 1);
    auto b = matrix(19, 23, layout & 2);
    auto c = matrix(37, 23, layout & 4);
    auto expected = 0.5 * torch::mm(a, b) + 2.0 * c;
    sgemm(a, b, c, 0.5f, 2.0f);
    EXPECT_TRUE(torch::allclose(c, expected, 1e-4, 1e-4)) << "layout " << layout;
  }
}

TEST(Sgemm, CopiesOperandsThatAreNeitherLayoutAndHandlesVectors) {
  torch::manual_seed(1);
  auto a = torch::randn({20, 30}).slice(1, 0, 30, 2);  // every other column: stride 2
  auto b = torch::randn({15, 1});
  auto c = torch::zeros({20, 1});
  sgemm(a, b, c);
  EXPECT_TRUE(torch::allclose(c, torch::mm(a, b), 1e-4, 1e-4));
  auto row = torch::randn({1, 15});
  auto out = torch::zeros({1, 1});
  sgemm(row, b, out);
  EXPECT_NEAR(out.item<float>(), torch::mm(row, b).item<float>(), 1e-4);
}

TEST(Sgemm, RejectsMismatchedShapesAndOtherTypes) {
  auto c = torch::zeros({3, 4});
  EXPECT_THROW(sgemm(torch::zeros({3, 5}), torch::zeros({6, 4}), c), erlvlm::Error);
  auto d = torch::zeros({3, 4}, torch::kFloat64);
  EXPECT_THROW(sgemm(torch::zeros({3, 5}), torch::zeros({5, 4}), d), erlvlm::Error);
}

// The twin critic's case: one input expanded to both groups, [G, in, out] weights.
TEST(GroupedLinear, ForwardAndGradientsMatchBaddbmm) {
  torch::manual_seed(2);
  auto x0 = torch::randn({1, 64, 43}, torch::requires_grad());
  auto w0 = torch::randn({2, 43, 32}, torch::requires_grad());
  auto b0 = torch::randn({2, 1, 32}, torch::requires_grad());
  auto x1 = x0.detach().clone().requires_grad_();
  auto w1 = w0.detach().clone().requires_grad_();
  auto b1 = b0.detach().clone().requires_grad_();
  auto weights = torch::randn({2, 64, 32});

  auto y0 = torch::baddbmm(b0, x0.expand({2, -1, -1}), w0);
  auto y1 = grouped_linear(x1.expand({2, -1, -1}), w1, b1);
  ASSERT_TRUE(torch::allclose(y1, y0, 1e-4, 1e-4));
  (torch::relu(y0) * weights).sum().backward();
  (torch::relu(y1) * weights).sum().backward();
  EXPECT_TRUE(torch::allclose(x1.grad(), x0.grad(), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(w1.grad(), w0.grad(), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(b1.grad(), b0.grad(), 1e-4, 1e-4));
}

// The actor's case: an nn::Linear weight [out, in] enters transposed; its gradient must come
// back in the parameter's own (contiguous) layout, and frozen inputs get none.
TEST(GroupedLinear, TransposedWeightGetsItsGradientInItsOwnLayout) {
  torch::manual_seed(3);
  torch::nn::Linear lin(10, 6);
  auto x = torch::randn({1, 8, 10});
  auto y = grouped_linear(x, lin->weight.t().unsqueeze(0), lin->bias.view({1, 1, -1}));
  auto expected = lin->forward(x.squeeze(0));
  ASSERT_TRUE(torch::allclose(y.squeeze(0), expected, 1e-5, 1e-5));
  y.pow(2).sum().backward();
  auto w_ref = lin->weight.detach().clone().requires_grad_();
  auto b_ref = lin->bias.detach().clone().requires_grad_();
  torch::nn::functional::linear(x.squeeze(0), w_ref, b_ref).pow(2).sum().backward();
  EXPECT_TRUE(lin->weight.grad().is_contiguous());
  EXPECT_TRUE(torch::allclose(lin->weight.grad(), w_ref.grad(), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(lin->bias.grad(), b_ref.grad(), 1e-4, 1e-4));
  EXPECT_FALSE(x.grad().defined());
}

TEST(GroupedLinear, RejectsMismatchedShapes) {
  EXPECT_THROW(grouped_linear(torch::zeros({2, 4, 3}), torch::zeros({2, 5, 6}), torch::zeros({2, 1, 6})),
               erlvlm::Error);
  EXPECT_THROW(grouped_linear(torch::zeros({2, 4, 5}), torch::zeros({2, 5, 6}), torch::zeros({2, 6})),
               erlvlm::Error);
}

// The pointer form the SAC update's tasks use: a product on row and column ranges of any
// layout writes exactly its block of the output and matches torch on the same slices.
TEST(Sgemm, MatrixRangesOfEitherLayoutMatchTorchAndWriteOnlyTheirBlock) {
  torch::manual_seed(1);
  for (int layout = 0; layout < 8; ++layout) {
    auto a = matrix(7, 6, layout & 1), b = matrix(6, 9, layout & 2), c = matrix(8, 10, layout & 4);
    const auto before = c.clone();
    sgemm(matrix_of(a).row_range(2, 5).t().row_range(1, 4).t(),  // a[2:5, 1:4]
          matrix_of(b).row_range(1, 4).col_range(3, 8),           // b[1:4, 3:8]
          matrix_of(c).row_range(4, 7).col_range(2, 7), 1.0f, 0.0f);
    const auto want = torch::mm(a.slice(0, 2, 5).slice(1, 1, 4), b.slice(0, 1, 4).slice(1, 3, 8));
    EXPECT_TRUE(torch::allclose(c.slice(0, 4, 7).slice(1, 2, 7), want, 1e-5, 1e-5)) << "layout " << layout;
    auto outside = torch::ones({8, 10}, torch::kBool);
    outside.slice(0, 4, 7).slice(1, 2, 7).fill_(false);
    EXPECT_TRUE(torch::equal(c.masked_select(outside), before.masked_select(outside))) << "layout " << layout;
  }
}

// ATen's at::parallel_for is a plain loop in code compiled without OpenMP: the build must
// compile the project with it, or the SAC update's tasks and the relabelling's decoding run on
// one core.
TEST(OpenMp, ParallelForInTheProjectsCodeRunsOnTwoThreads) {
  const int before = at::get_num_threads();
  at::set_num_threads(2);
  std::set<int> threads;
  std::mutex mutex;
  at::parallel_for(0, 2, 1, [&](int64_t, int64_t) {
    std::lock_guard<std::mutex> lock(mutex);
    threads.insert(at::get_thread_num());
  });
  at::set_num_threads(before);
  EXPECT_EQ(threads.size(), 2u);
}
