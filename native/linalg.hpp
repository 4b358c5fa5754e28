// Small linear-algebra and rotation helpers of the compiled kernels, written as their Python
// references in sim_bridge/rotations.py are (same operations in the same order), so that the
// kernels agree with the reference to rounding. Quaternions are (x, y, z, w).
#pragma once

#include <cmath>

#include <Eigen/Core>

namespace ff {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Mat3 = Eigen::Matrix3d;
// A 3x3 matrix as numpy lays it out (C order): what crosses the Python boundary, uncopied by
// numpy (nanobind maps a C-ordered array onto it directly; a Mat3 would need an F-ordered one).
using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

// [a]^: the cross-product matrix, [a]^ b = a x b (rotations.skew).
inline Mat3 skew(const Vec3& a) {
  Mat3 S;
  S << 0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0;
  return S;
}

// rotations.quat_to_matrix: R(q) v_b = v_t.
inline Mat3 quat_to_matrix(const Vec4& q) {
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  Mat3 R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
      2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
      2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y);
  return R;
}

// rotations.matrix_to_quat: unit quaternion with w >= 0 (Shepperd's method).
inline Vec4 matrix_to_quat(const Mat3& R) {
  Vec4 q;
  const double tr = R.trace();
  if (tr > 0.0) {
    const double s = 2.0 * std::sqrt(tr + 1.0);
    q << (R(2, 1) - R(1, 2)) / s, (R(0, 2) - R(2, 0)) / s, (R(1, 0) - R(0, 1)) / s, 0.25 * s;
  } else {
    int i = 0;                                  // argmax of the diagonal, first on ties
    if (R(1, 1) > R(i, i)) i = 1;
    if (R(2, 2) > R(i, i)) i = 2;
    const int j = (i + 1) % 3, k = (i + 2) % 3;
    const double s = 2.0 * std::sqrt(1.0 + R(i, i) - R(j, j) - R(k, k));
    q[i] = 0.25 * s;
    q[j] = (R(j, i) + R(i, j)) / s;
    q[k] = (R(k, i) + R(i, k)) / s;
    q[3] = (R(k, j) - R(j, k)) / s;
  }
  q /= q.norm();
  return q[3] >= 0.0 ? q : Vec4(-q);
}

// rotations.quat_conjugate: the inverse of a unit quaternion.
inline Vec4 quat_conjugate(const Vec4& q) { return Vec4(-q[0], -q[1], -q[2], q[3]); }

// rotations.rotvec_to_quat: exp map, rotation vector phi [rad] -> unit quaternion.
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

// rotations.quat_to_rotvec: log map, angle in [0, pi].
inline Vec3 quat_to_rotvec(Vec4 q) {
  if (!(q[3] >= 0.0)) q = -q;
  const double s = q.head<3>().norm();
  if (s < 1e-12) return 2.0 * q.head<3>();
  return 2.0 * std::atan2(s, q[3]) * q.head<3>() / s;
}

// rotations.quat_multiply: Hamilton product, R(a (x) b) = R(a) R(b).
inline Vec4 quat_multiply(const Vec4& a, const Vec4& b) {
  return Vec4(a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
              a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
              a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
              a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2]);
}

// rotations.attitude_error: q_desired^* (x) q with w >= 0 (Eq. 35b).
inline Vec4 attitude_error(const Vec4& q_desired, const Vec4& q) {
  const Vec4 qe = quat_multiply(quat_conjugate(q_desired), q);
  return qe[3] >= 0.0 ? qe : Vec4(-qe);
}

}  // namespace ff
