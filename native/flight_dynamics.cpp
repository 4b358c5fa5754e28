// The flight software's model terms of Sect. III in C++ (flight/dynamics.py is the reference):
// one call per configuration gives everything that depends on the joint and gimbal angles.
#include <cmath>
#include <stdexcept>
#include <string>
#include <tuple>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/tuple.h>

#include <Eigen/LU>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/multibody/data.hpp>

#include "flight.hpp"
#include "flight_model.hpp"
#include "model.hpp"

namespace nb = nanobind;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;

namespace ff {

struct FlightModel::Impl {
  pinocchio::Model model;
  pinocchio::Data data, data_dT;   // RNEA derivatives (dT_dq) write their own
  VectorXd q;                      // base at the origin, R_tb = E
  explicit Impl(pinocchio::Model m)
      : model(std::move(m)), data(model), data_dT(model), q(pinocchio::neutral(model)) {}
};

FlightModel::FlightModel(const Ref<const Eigen::VectorXi>& kinds,
                         const Ref<const Eigen::VectorXi>& parents,
                         const Ref<const RowMatrixXd>& placements,
                         const Ref<const RowMatrixXd>& axes, const Ref<const RowMatrixXd>& inertias,
                         const Ref<const Eigen::VectorXi>& body_joints,
                         const Ref<const RowMatrixXd>& U_s0, const Ref<const RowMatrixXd>& U_t0,
                         const Ref<const RowMatrixXd>& U_g, const Vec3& I_c_vscmg)
    : impl_(std::make_unique<Impl>(build_model(kinds, parents, placements, axes, inertias))),
      body_joints_(body_joints), U_s0_(U_s0), U_t0_(U_t0), U_g_(U_g), I_c_vscmg_(I_c_vscmg),
      n_arm_(impl_->model.nv - 6) {
  if (U_s0_.cols() != U_t0_.cols() || U_g_.cols() != U_s0_.cols())
    throw std::invalid_argument("FlightModel: VSCMG axis arrays of different sizes");
}

FlightModel::~FlightModel() = default;

const FlightTerms& FlightModel::update(const Ref<const VectorXd>& q_arm,
                                       const Ref<const VectorXd>& gamma) {
  if (q_arm.size() != n_arm_ || gamma.size() != U_g_.cols())
    throw std::invalid_argument("FlightModel.update: wrong q_arm or gamma size");
  const pinocchio::Model& model = impl_->model;
  pinocchio::Data& data = impl_->data;
  VectorXd& q = impl_->q;
  FlightTerms& t = terms_;
  q.segment(7, n_arm_) = q_arm;
  pinocchio::crba(model, data, q, pinocchio::Convention::LOCAL);   // as pin.crba
  MatrixXd& M = t.M;
  M = data.M;
  M.triangularView<Eigen::StrictlyLower>() = M.transpose();
  pinocchio::computeJointJacobians(model, data, q);
  const double m = M(0, 0);
  const auto M_t_w = M.block(0, 3, 3, M.cols() - 3);
  const auto M_w_t = M.block(3, 0, M.rows() - 3, 3);
  t.p_bc_b = Vec3(M_w_t(2, 1), M_w_t(0, 2), M_w_t(1, 0)) / m;
  t.J_v_bar = M.block(0, 6, 3, n_arm_) / m;
  t.M_star = M.bottomRightCorner(M.rows() - 3, M.cols() - 3) - M_w_t * M_t_w / m;
  const Mat3 I_c = t.M_star.topLeftCorner(3, 3);
  const Eigen::PartialPivLU<Mat3> lu(I_c);                        // Eq. 14, as LAPACK dgesv
  if (lu.matrixLU().diagonal().cwiseAbs().minCoeff() == 0.0) throw std::runtime_error("I_c singular");
  t.J_w_bar = lu.solve(t.M_star.topRightCorner(3, n_arm_));
  // Eq. 65: the spin axes rotated about g by gamma; I_c plus the gimbal-wheel structures.
  const Eigen::ArrayXd c = gamma.array().cos(), s = gamma.array().sin();
  t.U_s = U_s0_.array().rowwise() * c.transpose() + U_t0_.array().rowwise() * s.transpose();
  t.U_t = -(U_s0_.array().rowwise() * s.transpose()) + U_t0_.array().rowwise() * c.transpose();
  t.I_c_Omega = I_c + (I_c_vscmg_[0] * t.U_s * t.U_s.transpose() +
                       I_c_vscmg_[1] * t.U_t * t.U_t.transpose() +
                       I_c_vscmg_[2] * U_g_ * U_g_.transpose());
  return t;
}

// The envelope theorem and RNEA derivatives (see the reference).
VectorXd FlightModel::dT_dq(const Vec3& omega_b, const Ref<const VectorXd>& qd) {
  const pinocchio::Model& model = impl_->model;
  VectorXd v(model.nv);
  v.head<3>() = skew(terms_.p_bc_b) * omega_b - terms_.J_v_bar * qd;
  v.segment<3>(3) = omega_b;
  v.tail(n_arm_) = qd;
  pinocchio::computeRNEADerivatives(model, impl_->data_dT, impl_->q, VectorXd::Zero(model.nv), v);
  return 0.5 * impl_->data_dT.dtau_dq.rightCols(n_arm_).transpose() * v;
}

std::tuple<RowMatrixXd, RowMatrixXd, RowMatrixXd> FlightModel::body_kinematics() const {
  const pinocchio::Model& model = impl_->model;
  const pinocchio::Data& data = impl_->data;
  const auto n = body_joints_.size();
  RowMatrixXd R(3 * n, 3), p(n, 3), J(6 * n, n_arm_);
  pinocchio::Data::Matrix6x Jj(6, model.nv);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& M = data.oMi[body_joints_[i]];
    R.block<3, 3>(3 * i, 0) = M.rotation();
    p.row(i) = M.translation().transpose();
    Jj.setZero();
    pinocchio::getJointJacobian(model, data, body_joints_[i], pinocchio::LOCAL_WORLD_ALIGNED, Jj);
    J.block(6 * i, 0, 6, n_arm_) = Jj.rightCols(n_arm_);
  }
  return {R, p, J};
}

void FlightModel::frame_kinematics(int joint, const Mat3& R_jf, const Vec3& p_jf, Mat3& R_bf,
                                   Vec3& p_bf_b, Jacobian& J) const {
  const pinocchio::Model& model = impl_->model;
  pinocchio::Data& data = impl_->data;
  if (joint <= 0 || joint >= model.njoints)
    throw std::invalid_argument("FlightModel.frame_kinematics: no joint " + std::to_string(joint));
  const pinocchio::SE3 placement(R_jf, p_jf);
  const pinocchio::SE3 oMf = data.oMi[joint] * placement;
  R_bf = oMf.rotation();
  p_bf_b = oMf.translation();
  J.setZero(6, model.nv);
  pinocchio::getFrameJacobian(model, data, joint, placement, pinocchio::LOCAL_WORLD_ALIGNED, J);
}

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
      // (M, p_bc_b, J_v_bar, M_star, J_w_bar, U_s, U_t, I_c_Omega)
      .def("update",
           [](FlightModel& self, const Ref<const VectorXd>& q_arm, const Ref<const VectorXd>& gamma) {
             const FlightTerms& t = self.update(q_arm, gamma);
             return std::make_tuple(t.M, t.p_bc_b, t.J_v_bar, t.M_star, t.J_w_bar, t.U_s, t.U_t,
                                    t.I_c_Omega);
           })
      .def("dT_dq", &FlightModel::dT_dq)
      .def("body_kinematics", &FlightModel::body_kinematics);
}

}  // namespace ff
