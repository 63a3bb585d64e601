#include "reward_utils.h"

#include <algorithm>

namespace erlvlm::env::metaworld {

double tolerance(double x, double lo, double hi, double margin) {
  const bool inside = lo <= x && x <= hi;
  if (inside) return 1.0;
  margin = std::max(margin, 0.0);
  if (margin == 0) return 0.0;
  const double d = (x < lo ? lo - x : x - hi) / margin;
  // long_tail with value_at_margin 0.1: 1 / (1 + (d * sqrt(1/0.1 - 1))^2) = 1 / (1 + 9 d^2).
  const double scaled = d * std::sqrt(1.0 / 0.1 - 1.0);
  return 1.0 / (scaled * scaled + 1.0);
}

double hamacher(double a, double b) {
  const double denominator = a + b - a * b;
  return denominator > 0 ? a * b / denominator : 0.0;
}

double caging_reward(const SawyerSim& sim, const Vec3& obj, const CagingParams& p) {
  const double pad_margin = 0.05;
  const double left_y = sim.d->xpos[3 * sim.left_pad_body + 1];
  const double right_y = sim.d->xpos[3 * sim.right_pad_body + 1];
  const double left_gap = left_y - obj[1];   // the left pad is on the +y side
  const double right_gap = obj[1] - right_y;
  const double right_margin = std::abs(std::abs(obj[1] - sim.init_right_pad[1]) - pad_margin);
  const double left_margin = std::abs(std::abs(obj[1] - sim.init_left_pad[1]) - pad_margin);

  const double r = p.object_radius;
  const double y_cage = hamacher(tolerance(right_gap, r, pad_margin, right_margin),
                                 tolerance(left_gap, r, pad_margin, left_margin));
  const double y_grip = hamacher(tolerance(right_gap, r, p.grip_margin, right_margin),
                                 tolerance(left_gap, r, p.grip_margin, left_margin));

  const Vec3 tcp = sim.tcp();
  const double xz = std::hypot(tcp[0] - obj[0], tcp[2] - obj[2]);
  const double xz_init = std::hypot(sim.obj_init[0] - sim.init_tcp[0], sim.obj_init[2] - sim.init_tcp[2]);
  const double xz_cage = tolerance(xz, 0.0, p.xz_margin, xz_init - p.xz_margin);

  const double cage = hamacher(y_cage, xz_cage);
  const double grip = cage > 0.95 ? y_grip : 0.0;
  return (cage + grip) / 2.0;
}

void matrix_to_xyzw(const double* M, double* q) {
  const double trace = M[0] + M[4] + M[8];
  const double diag[3] = {M[0], M[4], M[8]};
  int largest = 0;
  for (int i = 1; i < 3; ++i)
    if (diag[i] > diag[largest]) largest = i;
  auto at = [M](int r, int c) { return M[3 * r + c]; };
  if (trace > diag[largest]) {  // argmax over (M00, M11, M22, trace): first wins ties
    q[0] = at(2, 1) - at(1, 2);
    q[1] = at(0, 2) - at(2, 0);
    q[2] = at(1, 0) - at(0, 1);
    q[3] = 1 + trace;
  } else {
    const int i = largest, j = (i + 1) % 3, k = (j + 1) % 3;
    q[i] = 1 - trace + 2 * at(i, i);
    q[j] = at(j, i) + at(i, j);
    q[k] = at(k, i) + at(i, k);
    q[3] = at(k, j) - at(j, k);
  }
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (int i = 0; i < 4; ++i) q[i] /= n;
}

}  // namespace erlvlm::env::metaworld
