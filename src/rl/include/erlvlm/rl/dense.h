#pragma once
// Dense layers for the policy networks, with their matrix products on oneDNN's sgemm.
//
// Why not torch::linear / baddbmm: Debian's libtorch sends float matrix products to OpenBLAS,
// whose 0.3.21 runs its AVX2 (Haswell) kernels on the AVX-512 CPUs this project targets (the
// environment pins OPENBLAS_CORETYPE=Haswell; newer kernels are wrong on some processors).
// oneDNN, already loaded by libtorch for the convolutions, picks its kernels per CPU itself:
// at SAC's shapes (batch 512, 256 units) its sgemm beats OpenBLAS's on one thread and on two
// (bench_rl's BM_Gemm). Same float32 arithmetic, another summation order.
// oneDNN runs on the OpenMP threads (torch::set_num_threads), not on OpenBLAS's pool.
#include <torch/torch.h>

namespace erlvlm::rl {

// y[g] = x[g] . w[g] + b[g] for each group g, like torch::baddbmm(b, x, w), differentiable
// in all three. x [G, B, in], w [G, in, out], b [G, 1, out], all float32 on the CPU. Any of
// them may be a transposed or expanded view (the twin critic feeds both Q nets one input
// through expand; an nn::Linear weight enters as weight.t()): no copies are made for those.
torch::Tensor grouped_linear(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);

// c = alpha a . b + beta c on 2-D float32 views, each row- or column-major (others are copied;
// c must be one of the two).
void sgemm(const torch::Tensor& a, const torch::Tensor& b, torch::Tensor& c, float alpha = 1.0f,
           float beta = 0.0f);

// A float matrix in memory as sgemm reads it: element (i, j) at data[i * ld + j] (row-major)
// or data[j * ld + i] (column-major). Views of rows, columns and the transpose are pointer
// arithmetic, so code running on several threads takes its share without tensor operations.
struct Matrix {
  float* data = nullptr;
  int64_t rows = 0, cols = 0, ld = 0;
  bool column_major = false;

  Matrix t() const { return {data, cols, rows, ld, !column_major}; }
  Matrix row_range(int64_t r0, int64_t r1) const {
    return {data + (column_major ? r0 : r0 * ld), r1 - r0, cols, ld, column_major};
  }
  Matrix col_range(int64_t c0, int64_t c1) const { return t().row_range(c0, c1).t(); }
};

// A 2-D float32 CPU tensor that is row- or column-major as a Matrix (throws otherwise).
Matrix matrix_of(const torch::Tensor& m);

// c = alpha a . b + beta c on oneDNN's sgemm, on the calling thread's OpenMP team (one
// thread inside a parallel region).
void sgemm(const Matrix& a, const Matrix& b, const Matrix& c, float alpha = 1.0f, float beta = 0.0f);

}  // namespace erlvlm::rl
