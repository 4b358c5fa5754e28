// The flight software's model terms of Sect. III in C++ (flight/dynamics.py is the reference):
// one call per configuration gives everything that depends on the joint and gimbal angles.
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>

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

// The model without VSCMG joints, its data (one for CRBA and the Jacobians, one for the RNEA
// derivatives of dT_dq) and the configuration with the base at the origin (R_tb = E).
struct FlightModel::Pinocchio {
  pinocchio::Model model;
  pinocchio::Data data, data_dT;
  VectorXd q;

  explicit Pinocchio(pinocchio::Model m)
      : model(std::move(m)), data(model), data_dT(model), q(pinocchio::neutral(model)) {}
};

FlightModel::FlightModel(const Ref<const Eigen::VectorXi>& kinds,
                         const Ref<const Eigen::VectorXi>& parents,
                         const Ref<const RowMatrixXd>& placements,
                         const Ref<const RowMatrixXd>& axes, const Ref<const RowMatrixXd>& inertias,
                         const Ref<const Eigen::VectorXi>& body_joints,
                         const Ref<const RowMatrixXd>& U_s0, const Ref<const RowMatrixXd>& U_t0,
                         const Ref<const RowMatrixXd>& U_g, const Vec3& I_c_vscmg)
    : pin_(std::make_unique<Pinocchio>(build_model(kinds, parents, placements, axes, inertias))),
      body_joints_(body_joints), U_s0_(U_s0), U_t0_(U_t0), U_g_(U_g), I_c_vscmg_(I_c_vscmg) {
  const auto nv = pin_->model.nv;
  n_arm_ = nv - 6;
  if (U_s0_.cols() != U_t0_.cols() || U_g_.cols() != U_s0_.cols())
    throw std::invalid_argument("FlightModel: VSCMG axis arrays of different sizes");
  const auto k = U_g_.cols();
  terms_ = {MatrixXd::Zero(nv, nv), Vec3::Zero(), MatrixXd::Zero(3, n_arm_),
            MatrixXd::Zero(nv - 3, nv - 3), MatrixXd::Zero(3, n_arm_), MatrixXd::Zero(3, k),
            MatrixXd::Zero(3, k), Mat3::Zero()};
}

FlightModel::~FlightModel() = default;

// FlightDynamics.update: the terms at the joint angles q_arm and gimbal angles gamma, in place.
void FlightModel::update(const Ref<const VectorXd>& q_arm, const Ref<const VectorXd>& gamma) {
  if (q_arm.size() != n_arm_ || gamma.size() != U_g_.cols())
    throw std::invalid_argument("FlightModel.update: wrong q_arm or gamma size");
  auto& [model, data, data_dT, q] = *pin_;
  ConfigurationTerms& t = terms_;
  q.segment(7, n_arm_) = q_arm;
  // as pin.crba; q as the Ref libpinocchio_default instantiates crba for
  pinocchio::crba(model, data, Ref<const VectorXd>(q), pinocchio::Convention::LOCAL);
  MatrixXd& M = t.M;
  M = data.M;
  M.triangularView<Eigen::StrictlyLower>() = M.transpose();
  pinocchio::computeJointJacobians(model, data, q);
  const double m = M(0, 0);
  const auto M_t_w = M.block(0, 3, 3, M.cols() - 3);
  const auto M_w_t = M.block(3, 0, M.rows() - 3, 3);
  t.p_bc_b = Vec3(M_w_t(2, 1), M_w_t(0, 2), M_w_t(1, 0)) / m;
  t.J_v_bar = M.block(0, 6, 3, n_arm_) / m;
  t.M_star = M.bottomRightCorner(M.rows() - 3, M.cols() - 3) - M_w_t * M_t_w / m;   // Eq. 33
  const Mat3 I_c = t.M_star.topLeftCorner(3, 3);
  const Eigen::PartialPivLU<Mat3> lu(I_c);                        // Eq. 14, as LAPACK dgesv
  if (lu.matrixLU().diagonal().cwiseAbs().minCoeff() == 0.0) throw std::runtime_error("I_c singular");
  t.J_w_bar = lu.solve(t.M_star.topRightCorner(3, n_arm_));
  // Eq. 65: the axes at gamma (in place: Python's views stay valid); I_c plus the gimbal-wheel
  // structures.
  gimbal_axes(U_s0_, U_t0_, gamma, t.U_s, t.U_t);
  t.I_c_Omega = I_c + (I_c_vscmg_[0] * t.U_s * t.U_s.transpose() +
                       I_c_vscmg_[1] * t.U_t * t.U_t.transpose() +
                       I_c_vscmg_[2] * U_g_ * U_g_.transpose());
}

// FlightDynamics.dT_dq: by the envelope theorem and RNEA derivatives (see the reference).
VectorXd FlightModel::dT_dq(const Vec3& omega_b, const Ref<const VectorXd>& qd) {
  auto& [model, data, data_dT, q] = *pin_;
  VectorXd v(model.nv);
  v.head<3>() = skew(terms_.p_bc_b) * omega_b - terms_.J_v_bar * qd;
  v.segment<3>(3) = omega_b;
  v.tail(n_arm_) = qd;
  pinocchio::computeRNEADerivatives(model, data_dT, q, VectorXd::Zero(model.nv), v);
  return 0.5 * data_dT.dtau_dq.rightCols(n_arm_).transpose() * v;
}

// FlightDynamics.body_kinematics: the frames of the last update's kinematics pass.
void FlightModel::body_kinematics(BodyKinematics& out) const {
  const auto& [model, data, data_dT, q] = *pin_;
  const auto n = body_joints_.size();
  out.R.resize(n);
  out.p.resize(n);
  out.J.resize(n);
  pinocchio::Data::Matrix6x Jj(6, model.nv);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& M = data.oMi[body_joints_[i]];
    out.R[i] = M.rotation();
    out.p[i] = M.translation();
    Jj.setZero();
    pinocchio::getJointJacobian(model, data, body_joints_[i], pinocchio::LOCAL_WORLD_ALIGNED, Jj);
    out.J[i] = Jj.rightCols(n_arm_);
  }
}

// Controller._ee_pose_jacobian's frame: its placement and Jacobian from the last update's pass.
void FlightModel::frame_kinematics(int joint, const Mat3& R_jf, const Vec3& p_jf, Mat3& R_bf,
                                   Vec3& p_bf_b, Jacobian& J) const {
  auto& [model, data, data_dT, q] = *pin_;   // getFrameJacobian takes data non-const, reads it
  if (joint <= 0 || joint >= model.njoints)
    throw std::invalid_argument("FlightModel.frame_kinematics: no joint " + std::to_string(joint));
  const pinocchio::SE3 placement(R_jf, p_jf);
  const pinocchio::SE3 oMf = data.oMi[joint] * placement;
  R_bf = oMf.rotation();
  p_bf_b = oMf.translation();
  J.setZero(6, model.nv);
  pinocchio::getFrameJacobian(model, data, joint, placement, pinocchio::LOCAL_WORLD_ALIGNED, J);
}

namespace {

using View = nb::ndarray<nb::numpy, const double>;

// A read-only numpy view of a column-major Eigen matrix (2-D) or vector (1-D) held by owner.
template <class Matrix>
View view(const Matrix& x, nb::handle owner) {
  const size_t shape[2] = {static_cast<size_t>(x.rows()), static_cast<size_t>(x.cols())};
  const int64_t strides[2] = {1, static_cast<int64_t>(x.rows())};
  return View(x.data(), Matrix::ColsAtCompileTime == 1 ? 1 : 2, shape, owner, strides);
}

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
      // (M, p_bc_b, J_v_bar, M_star, J_w_bar, U_s, U_t, I_c_Omega): read-only views of the
      // terms, current after every update of this model, also one made by another kernel.
      .def("update", [](FlightModel& f, const Ref<const VectorXd>& q_arm,
                        const Ref<const VectorXd>& gamma) {
        f.update(q_arm, gamma);
        const nb::object owner = nb::find(&f);
        const ConfigurationTerms& t = f.terms();
        return nb::make_tuple(view(t.M, owner), view(t.p_bc_b, owner), view(t.J_v_bar, owner),
                              view(t.M_star, owner), view(t.J_w_bar, owner), view(t.U_s, owner),
                              view(t.U_t, owner), view(t.I_c_Omega, owner));
      })
      .def("dT_dq", &FlightModel::dT_dq)
      // Rotations (rows of 3), origins and fixed-base Jacobians of the bodies, stacked:
      // R (3 n, 3), p (n, 3), J (6 n, n_arm).
      .def("body_kinematics", [](const FlightModel& f) {
        BodyKinematics k;
        f.body_kinematics(k);
        const auto n = f.n_bodies();
        RowMatrixXd R(3 * n, 3), p(n, 3), J(6 * n, f.n_arm());
        for (Eigen::Index i = 0; i < n; ++i) {
          R.block<3, 3>(3 * i, 0) = k.R[i];
          p.row(i) = k.p[i].transpose();
          J.block(6 * i, 0, 6, f.n_arm()) = k.J[i];
        }
        return nb::make_tuple(R, p, J);
      });
}

}  // namespace ff
