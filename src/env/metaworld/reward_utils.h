#pragma once
// MetaWorld's reward building blocks (reward_utils.py): the tolerance function with the
// long-tail sigmoid, the Hamacher product, and the caging reward that sweep-into and soccer use.
#include <cmath>

#include "sawyer_task.h"

namespace erlvlm::env::metaworld {

inline double norm3(const Vec3& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
inline Vec3 sub3(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline Vec3 add3(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline Vec3 vec3(const double* p) { return {p[0], p[1], p[2]}; }

// 1 inside [lo, hi]; outside, the long-tail sigmoid of the distance in margins, which is 0.1
// one margin out. MetaWorld throws for a negative margin; it can only arise from unusual
// random starts, so we clamp it to 0 (a step function) instead of stopping a run.
double tolerance(double x, double lo, double hi, double margin);

// Hamacher product of two values in [0, 1] (a fuzzy "and").
double hamacher(double a, double b);

struct CagingParams {
  double object_radius;
  double grip_margin;  // G in TASKS.md 2.2
  double xz_margin;    // X
};

// (cage + grip) / 2 in [0, 1]: how well the open fingers surround the object at `obj`.
double caging_reward(const SawyerSim& sim, const Vec3& obj, const CagingParams& p);

// scipy's Rotation.from_matrix(M).as_quat() (x, y, z, w), for a row-major 3x3 matrix.
void matrix_to_xyzw(const double* mat, double* quat);

// move(from, to, p) of MetaWorld's policies: p * (to - from), unclipped.
inline void move_towards(const double* from, const Vec3& to, double gain, double* delta) {
  for (int i = 0; i < 3; ++i) delta[i] = gain * (to[i] - from[i]);
}

}  // namespace erlvlm::env::metaworld
