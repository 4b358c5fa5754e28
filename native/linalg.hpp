// Small linear-algebra helpers shared by the kernels (Eigen only, no Pinocchio).
#pragma once

#include <Eigen/Core>

namespace ff {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

// [a]^: the cross-product matrix, [a]^ b = a x b (sim_bridge/rotations.py skew).
inline Mat3 skew(const Vec3& a) {
  Mat3 S;
  S << 0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0;
  return S;
}

}  // namespace ff
