// The flight software's model terms of Sect. III in C++ (flight/dynamics.py is the reference):
// one call per configuration gives everything that depends on the joint and gimbal angles.
#include <cmath>
#include <stdexcept>
#include <tuple>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/tuple.h>

#include <Eigen/LU>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/multibody/data.hpp>

#include "flight.hpp"
#include "model.hpp"

namespace nb = nanobind;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;

namespace ff {
namespace {

Mat3 skew(const Vec3& a) {
  Mat3 S;
  S << 0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0;
  return S;
}

// flight/dynamics.py FlightDynamics (the model without VSCMG joints, base at the origin).
class FlightModel {
 public:
  FlightModel(const Ref<const Eigen::VectorXi>& kinds, const Ref<const Eigen::VectorXi>& parents,
              const Ref<const RowMatrixXd>& placements, const Ref<const RowMatrixXd>& axes,
              const Ref<const RowMatrixXd>& inertias, const Ref<const Eigen::VectorXi>& body_joints,
              const Ref<const RowMatrixXd>& U_s0, const Ref<const RowMatrixXd>& U_t0,
              const Ref<const RowMatrixXd>& U_g, const Vec3& I_c_vscmg)
      : model_(build_model(kinds, parents, placements, axes, inertias)), data_(model_),
        data_dT_(model_), body_joints_(body_joints), U_s0_(U_s0), U_t0_(U_t0), U_g_(U_g),
        I_c_vscmg_(I_c_vscmg) {
    q_ = pinocchio::neutral(model_);
    n_arm_ = model_.nv - 6;
    if (U_s0_.cols() != U_t0_.cols() || U_g_.cols() != U_s0_.cols())
      throw std::invalid_argument("FlightModel: VSCMG axis arrays of different sizes");
  }

  // FlightDynamics.update at the joint angles q_arm and gimbal angles gamma: (M, p_bc_b,
  // J_v_bar, M_star, J_w_bar, U_s, U_t, I_c_Omega).
  std::tuple<MatrixXd, Vec3, MatrixXd, MatrixXd, MatrixXd, MatrixXd, MatrixXd, Mat3>
  update(const Ref<const VectorXd>& q_arm, const Ref<const VectorXd>& gamma) {
    if (q_arm.size() != n_arm_ || gamma.size() != U_g_.cols())
      throw std::invalid_argument("FlightModel.update: wrong q_arm or gamma size");
    q_.segment(7, n_arm_) = q_arm;
    pinocchio::crba(model_, data_, q_, pinocchio::Convention::LOCAL);   // as pin.crba
    MatrixXd M = data_.M;
    M.triangularView<Eigen::StrictlyLower>() = M.transpose();
    pinocchio::computeJointJacobians(model_, data_, q_);
    const double m = M(0, 0);
    const auto M_t_w = M.block(0, 3, 3, M.cols() - 3);
    const auto M_w_t = M.block(3, 0, M.rows() - 3, 3);
    p_bc_b_ = Vec3(M_w_t(2, 1), M_w_t(0, 2), M_w_t(1, 0)) / m;
    J_v_bar_ = M.block(0, 6, 3, n_arm_) / m;
    MatrixXd M_star = M.bottomRightCorner(M.rows() - 3, M.cols() - 3) - M_w_t * M_t_w / m;
    const Mat3 I_c = M_star.topLeftCorner(3, 3);
    const Eigen::PartialPivLU<Mat3> lu(I_c);                        // Eq. 14, as LAPACK dgesv
    if (lu.matrixLU().diagonal().cwiseAbs().minCoeff() == 0.0) throw std::runtime_error("I_c singular");
    MatrixXd J_w_bar = lu.solve(M_star.topRightCorner(3, n_arm_));
    // Eq. 65: the spin axes rotated about g by gamma; I_c plus the gimbal-wheel structures.
    const Eigen::ArrayXd c = gamma.array().cos(), s = gamma.array().sin();
    MatrixXd U_s = U_s0_.array().rowwise() * c.transpose() + U_t0_.array().rowwise() * s.transpose();
    MatrixXd U_t = -(U_s0_.array().rowwise() * s.transpose()) + U_t0_.array().rowwise() * c.transpose();
    const Mat3 I_c_Omega = I_c + (I_c_vscmg_[0] * U_s * U_s.transpose() +
                                  I_c_vscmg_[1] * U_t * U_t.transpose() +
                                  I_c_vscmg_[2] * U_g_ * U_g_.transpose());
    return {M, p_bc_b_, J_v_bar_, M_star, J_w_bar, U_s, U_t, I_c_Omega};
  }

  // FlightDynamics.dT_dq: dT/dq of T = 1/2 omega_breve^T M* omega_breve (Eq. A.8), at the last
  // update's configuration, by the envelope theorem and RNEA derivatives (see the reference).
  VectorXd dT_dq(const Vec3& omega_b, const Ref<const VectorXd>& qd) {
    VectorXd v(model_.nv);
    v.head<3>() = skew(p_bc_b_) * omega_b - J_v_bar_ * qd;
    v.segment<3>(3) = omega_b;
    v.tail(n_arm_) = qd;
    pinocchio::computeRNEADerivatives(model_, data_dT_, q_, VectorXd::Zero(model_.nv), v);
    return 0.5 * data_dT_.dtau_dq.rightCols(n_arm_).transpose() * v;
  }

  // FlightDynamics.body_kinematics: rotations (rows of 3), origins and fixed-base Jacobians of
  // the bodies, stacked: R (3 n, 3), p (n, 3), J (6 n, n_arm).
  std::tuple<RowMatrixXd, RowMatrixXd, RowMatrixXd> body_kinematics() const {
    const auto n = body_joints_.size();
    RowMatrixXd R(3 * n, 3), p(n, 3), J(6 * n, n_arm_);
    pinocchio::Data::Matrix6x Jj(6, model_.nv);
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto& M = data_.oMi[body_joints_[i]];
      R.block<3, 3>(3 * i, 0) = M.rotation();
      p.row(i) = M.translation().transpose();
      Jj.setZero();
      pinocchio::getJointJacobian(model_, data_, body_joints_[i], pinocchio::LOCAL_WORLD_ALIGNED, Jj);
      J.block(6 * i, 0, 6, n_arm_) = Jj.rightCols(n_arm_);
    }
    return {R, p, J};
  }

 private:
  pinocchio::Model model_;
  pinocchio::Data data_, data_dT_;
  Eigen::VectorXi body_joints_;
  MatrixXd U_s0_, U_t0_, U_g_;   // (3, k) VSCMG axes at gamma = 0
  Vec3 I_c_vscmg_;               // I_cs, I_ct, I_cg
  VectorXd q_;
  Eigen::Index n_arm_;
  Vec3 p_bc_b_;
  MatrixXd J_v_bar_;
};

}  // namespace

void bind_flight_dynamics(nb::module_& m) {
  nb::class_<FlightModel>(m, "FlightModel")
      .def(nb::init<const Ref<const Eigen::VectorXi>&, const Ref<const Eigen::VectorXi>&,
                    const Ref<const RowMatrixXd>&, const Ref<const RowMatrixXd>&,
                    const Ref<const RowMatrixXd>&, const Ref<const Eigen::VectorXi>&,
                    const Ref<const RowMatrixXd>&, const Ref<const RowMatrixXd>&,
                    const Ref<const RowMatrixXd>&, const Vec3&>(),
           nb::arg("kinds"), nb::arg("parents"), nb::arg("placements"), nb::arg("axes"),
           nb::arg("inertias"), nb::arg("body_joints"), nb::arg("U_s0"), nb::arg("U_t0"),
           nb::arg("U_g"), nb::arg("I_c_vscmg"))
      .def("update", &FlightModel::update)
      .def("dT_dq", &FlightModel::dT_dq)
      .def("body_kinematics", &FlightModel::body_kinematics);
}

}  // namespace ff
