// A Pinocchio model rebuilt joint by joint from the arrays of a Python pin.Model
// (sim_bridge/native.py: model_arrays), so that the C++ kernels use exactly the model
// the Python reference uses, whatever built it.
#pragma once

#include <stdexcept>
#include <string>

#include <pinocchio/multibody/model.hpp>

#include "linalg.hpp"

namespace ff {

//: Joint kinds of model_arrays (the only ones our models use).
enum JointKind : int { FREE_FLYER = 0, REVOLUTE_UNALIGNED = 1 };

// Row j-1 describes joint j (1..n): kind, parent joint id, placement in the parent
// (rotation row-major then translation: 12 values), axis (3), body inertia (mass,
// lever (3), rotational inertia about the CoM row-major (9): 13 values).
inline pinocchio::Model build_model(const Eigen::Ref<const Eigen::VectorXi>& kinds,
                                    const Eigen::Ref<const Eigen::VectorXi>& parents,
                                    const Eigen::Ref<const RowMatrixXd>& placements,
                                    const Eigen::Ref<const RowMatrixXd>& axes,
                                    const Eigen::Ref<const RowMatrixXd>& inertias) {
  const Eigen::Index n = kinds.size();
  if (parents.size() != n || placements.rows() != n || placements.cols() != 12 ||
      axes.rows() != n || axes.cols() != 3 || inertias.rows() != n || inertias.cols() != 13)
    throw std::invalid_argument("model arrays: inconsistent sizes");
  pinocchio::Model model;
  model.gravity.setZero();   // orbit: no gravity (Sect. II.A)
  for (Eigen::Index k = 0; k < n; ++k) {
    Mat3 R;
    R << placements(k, 0), placements(k, 1), placements(k, 2), placements(k, 3),
        placements(k, 4), placements(k, 5), placements(k, 6), placements(k, 7),
        placements(k, 8);
    const pinocchio::SE3 placement(R, Vec3(placements(k, 9), placements(k, 10),
                                           placements(k, 11)));
    const std::string name = "joint_" + std::to_string(k + 1);
    pinocchio::JointIndex id;
    if (kinds(k) == FREE_FLYER)
      id = model.addJoint(parents(k), pinocchio::JointModelFreeFlyer(), placement, name);
    else if (kinds(k) == REVOLUTE_UNALIGNED)
      id = model.addJoint(parents(k), pinocchio::JointModelRevoluteUnaligned(axes.row(k).transpose()),
                          placement, name);
    else
      throw std::invalid_argument("model arrays: unknown joint kind " + std::to_string(kinds(k)));
    Mat3 I;
    I << inertias(k, 4), inertias(k, 5), inertias(k, 6), inertias(k, 7), inertias(k, 8),
        inertias(k, 9), inertias(k, 10), inertias(k, 11), inertias(k, 12);
    model.appendBodyToJoint(id, pinocchio::Inertia(inertias(k, 0),
                                                   Vec3(inertias(k, 1), inertias(k, 2), inertias(k, 3)), I),
                            pinocchio::SE3::Identity());
  }
  return model;
}

}  // namespace ff
