#include "erlvlm/rl/dense.h"

#include <dnnl.h>

#include <optional>

#include "erlvlm/core/error.h"

namespace erlvlm::rl {
namespace {

// How oneDNN's row-major sgemm reads a 2-D view: its memory as a row-major matrix with
// leading dimension ld, transposed when the view is column-major.
struct Operand {
  bool transposed;
  int64_t ld;
};

// A dimension of size 1 takes any stride, so both layouts are checked on what matters.
std::optional<Operand> operand_of(const torch::Tensor& m) {
  const int64_t rows = m.size(0), cols = m.size(1), s0 = m.stride(0), s1 = m.stride(1);
  if ((cols == 1 || s1 == 1) && (rows == 1 || s0 >= cols)) return Operand{false, rows == 1 ? cols : s0};
  if ((rows == 1 || s0 == 1) && (cols == 1 || s1 >= rows)) return Operand{true, cols == 1 ? rows : s1};
  return std::nullopt;
}

void check_float_matrix(const torch::Tensor& m, const char* what) {
  if (m.dim() != 2 || m.scalar_type() != torch::kFloat32 || !m.device().is_cpu())
    throw Error(std::string("sgemm: ") + what + " must be a 2-D float32 CPU tensor");
}

struct GroupedLinearFunction : torch::autograd::Function<GroupedLinearFunction> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               const torch::Tensor& w, const torch::Tensor& b) {
    ctx->save_for_backward({x, w});
    const int64_t groups = w.size(0);
    auto y = torch::empty({groups, x.size(1), w.size(2)}, x.options());
    y.copy_(b.expand_as(y));  // the product is added to the broadcast bias (beta = 1)
    for (int64_t g = 0; g < groups; ++g) {
      auto yg = y[g];
      sgemm(x[g], w[g], yg, 1.0f, 1.0f);
    }
    return y;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& x = saved[0];
    const auto& w = saved[1];
    const auto& gy = grads[0];
    const int64_t groups = w.size(0);
    torch::Tensor gx, gw, gb;
    if (ctx->needs_input_grad(0)) {
      gx = torch::empty({groups, x.size(1), x.size(2)}, x.options());
      for (int64_t g = 0; g < groups; ++g) {
        auto out = gx[g];
        sgemm(gy[g], w[g].t(), out);
      }
    }
    if (ctx->needs_input_grad(1)) {
      // In w's own layout, so an nn::Linear weight's gradient arrives contiguous.
      gw = w.is_non_overlapping_and_dense() ? torch::empty_strided(w.sizes(), w.strides(), w.options())
                                            : torch::empty(w.sizes(), w.options());
      for (int64_t g = 0; g < groups; ++g) {
        auto out = gw[g];
        sgemm(x[g].t(), gy[g], out);
      }
    }
    if (ctx->needs_input_grad(2)) gb = gy.sum(1, true);
    return {gx, gw, gb};
  }
};

}  // namespace

Matrix matrix_of(const torch::Tensor& m) {
  check_float_matrix(m, "a matrix");
  auto op = operand_of(m);
  if (!op) throw Error("sgemm: a matrix must be a row- or column-major view");
  return {m.data_ptr<float>(), m.size(0), m.size(1), op->ld, op->transposed};
}

void sgemm(const Matrix& a, const Matrix& b, const Matrix& c, float alpha, float beta) {
  const int64_t m = a.rows, k = a.cols, n = b.cols;
  if (b.rows != k || c.rows != m || c.cols != n)
    throw Error("sgemm: shapes [" + std::to_string(m) + "," + std::to_string(k) + "] . [" +
                std::to_string(b.rows) + "," + std::to_string(n) + "] -> [" + std::to_string(c.rows) + "," +
                std::to_string(c.cols) + "] do not match");
  if (m == 0 || n == 0) return;
  if (c.column_major) {  // c^T = b^T a^T, and c^T is row-major
    sgemm(b.t(), a.t(), c.t(), alpha, beta);
    return;
  }
  if (k == 0) {  // no product: c = beta c (beta 0 overwrites, as in BLAS)
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < n; ++j) c.data[i * c.ld + j] = beta == 0.0f ? 0.0f : beta * c.data[i * c.ld + j];
    return;
  }
  const auto status = dnnl_sgemm(a.column_major ? 'T' : 'N', b.column_major ? 'T' : 'N', m, n, k, alpha, a.data,
                                 a.ld, b.data, b.ld, beta, c.data, c.ld);
  if (status != dnnl_success) throw Error("sgemm: oneDNN failed with status " + std::to_string(status));
}

void sgemm(const torch::Tensor& a, const torch::Tensor& b, torch::Tensor& c, float alpha, float beta) {
  check_float_matrix(a, "a");
  check_float_matrix(b, "b");
  check_float_matrix(c, "c");
  if (!operand_of(c)) throw Error("sgemm: the output must be a row- or column-major view");
  // Operands in neither layout are copied.
  const auto a_mem = operand_of(a) ? a : a.contiguous();
  const auto b_mem = operand_of(b) ? b : b.contiguous();
  sgemm(matrix_of(a_mem), matrix_of(b_mem), matrix_of(c), alpha, beta);
}

torch::Tensor grouped_linear(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b) {
  if (x.dim() != 3 || w.dim() != 3 || b.dim() != 3 || x.size(0) != w.size(0) || x.size(2) != w.size(1) ||
      b.size(0) != w.size(0) || b.size(1) != 1 || b.size(2) != w.size(2))
    throw Error("grouped_linear: expected x [G,B,in], w [G,in,out], b [G,1,out]");
  return GroupedLinearFunction::apply(x, w, b);
}

}  // namespace erlvlm::rl
