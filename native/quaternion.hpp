// Quaternion helpers in the convention of sim_bridge/rotations.py (the reference): (x, y, z, w)
// storage, Hamilton product, body to world; the same expressions in the same order.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "linalg.hpp"

namespace ff {

using Vec4 = Eigen::Vector4d;

// a (x) b: R(a (x) b) = R(a) R(b).
inline Vec4 quat_multiply(const Vec4& a, const Vec4& b) {
  const double ax = a[0], ay = a[1], az = a[2], aw = a[3];
  const double bx = b[0], by = b[1], bz = b[2], bw = b[3];
  return Vec4(aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
              aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz);
}

inline Vec4 quat_conjugate(const Vec4& q) { return Vec4(-q[0], -q[1], -q[2], q[3]); }

// exp map: rotation vector phi [rad] -> unit quaternion.
inline Vec4 rotvec_to_quat(const Vec3& phi) {
  const double angle = phi.norm();
  if (angle < 1e-12) {
    const Vec4 q(0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 1.0);
    return q / q.norm();
  }
  const Vec3 axis = phi / angle;
  Vec4 q;
  q << std::sin(0.5 * angle) * axis, std::cos(0.5 * angle);
  return q;
}

// log map: unit quaternion -> rotation vector [rad] with the angle in [0, pi].
inline Vec3 quat_to_rotvec(const Vec4& q_in) {
  const Vec4 q = q_in[3] >= 0.0 ? q_in : Vec4(-q_in);
  const Vec3 v = q.head<3>();
  const double s = v.norm();
  if (s < 1e-12) return 2.0 * v;
  return 2.0 * std::atan2(s, q[3]) * v / s;
}

}  // namespace ff
