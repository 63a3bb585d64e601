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

void sgemm(const torch::Tensor& a, const torch::Tensor& b, torch::Tensor& c, float alpha, float beta) {
  check_float_matrix(a, "a");
  check_float_matrix(b, "b");
  check_float_matrix(c, "c");
  const int64_t m = a.size(0), k = a.size(1), n = b.size(1);
  if (b.size(0) != k || c.size(0) != m || c.size(1) != n)
    throw Error("sgemm: shapes [" + std::to_string(m) + "," + std::to_string(k) + "] . [" +
                std::to_string(b.size(0)) + "," + std::to_string(n) + "] -> [" +
                std::to_string(c.size(0)) + "," + std::to_string(c.size(1)) + "] do not match");
  if (m == 0 || n == 0) return;
  if (k == 0) {
    c.mul_(beta);
    return;
  }
  auto out = operand_of(c);
  if (!out) throw Error("sgemm: the output must be a row- or column-major view");
  if (out->transposed) {  // c^T = b^T a^T, and c^T is row-major
    auto ct = c.t();
    sgemm(b.t(), a.t(), ct, alpha, beta);
    return;
  }
  auto lhs = operand_of(a);
  auto rhs = operand_of(b);
  const auto a_mem = lhs ? a : a.contiguous();
  const auto b_mem = rhs ? b : b.contiguous();
  if (!lhs) lhs = Operand{false, k};
  if (!rhs) rhs = Operand{false, n};
  const auto status = dnnl_sgemm(lhs->transposed ? 'T' : 'N', rhs->transposed ? 'T' : 'N', m, n, k, alpha,
                                 a_mem.data_ptr<float>(), lhs->ld, b_mem.data_ptr<float>(), rhs->ld, beta,
                                 c.data_ptr<float>(), out->ld);
  if (status != dnnl_success) throw Error("sgemm: oneDNN failed with status " + std::to_string(status));
}

torch::Tensor grouped_linear(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b) {
  if (x.dim() != 3 || w.dim() != 3 || b.dim() != 3 || x.size(0) != w.size(0) || x.size(2) != w.size(1) ||
      b.size(0) != w.size(0) || b.size(1) != 1 || b.size(2) != w.size(2))
    throw Error("grouped_linear: expected x [G,B,in], w [G,in,out], b [G,1,out]");
  return GroupedLinearFunction::apply(x, w, b);
}

}  // namespace erlvlm::rl
