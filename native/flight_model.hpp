// The flight software's model (flight/dynamics.py FlightDynamics) as the compiled kernels share
// it: one object per FlightDynamics, updated by whichever kernel is given the sample's angles,
// with the Sect. III terms of the last update and the kinematics of its frames. Pinocchio stays
// inside flight_dynamics.cpp; the kernels that use the model include this only.
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Core>

#include "linalg.hpp"

namespace ff {

// FlightDynamics' configuration terms after update (B axes). Allocated once: update writes
// them in place, so Python's views of them (flight_dynamics.cpp) always show the last update.
struct ConfigurationTerms {
  Eigen::MatrixXd M;        // (6 + n, 6 + n) Eq. 2
  Vec3 p_bc_b;              // [m] CoM of the robot
  Eigen::MatrixXd J_v_bar;  // (3, n) Eq. 10
  Eigen::MatrixXd M_star;   // (3 + n, 3 + n) Eq. 33: [[I_c, I_c J_w_bar], [.., M_m_tilde]]
  Eigen::MatrixXd J_w_bar;  // (3, n) Eq. 14
  Eigen::MatrixXd U_s, U_t; // (3, k) VSCMG spin and transverse axes at the gimbal angles
  Mat3 I_c_Omega;           // Eq. 65/73
};

// A frame's velocity Jacobian [linear; angular] (6 rows), in B: per qd of the arm for a body's
// fixed-base Jacobian, per Pinocchio velocity [v_b, omega_b, qd] for frame_kinematics.
using Jacobian = Eigen::Matrix<double, 6, Eigen::Dynamic>;

// FlightDynamics.body_kinematics: per body, R_bi, p_bi_b and the fixed-base Jacobian (6, n).
struct BodyKinematics {
  std::vector<Mat3> R;
  std::vector<Vec3> p;
  std::vector<Jacobian> J;
};

// Eq. 65's axes: the spin and transverse axes (3, k) at gamma = 0 rotated about g by gamma
// (FlightDynamics.update, VscmgSteering.axes).
inline void gimbal_axes(const Eigen::MatrixXd& U_s0, const Eigen::MatrixXd& U_t0,
                        const Eigen::Ref<const Eigen::VectorXd>& gamma, Eigen::MatrixXd& U_s,
                        Eigen::MatrixXd& U_t) {
  const Eigen::ArrayXd c = gamma.array().cos(), s = gamma.array().sin();
  U_s = U_s0.array().rowwise() * c.transpose() + U_t0.array().rowwise() * s.transpose();
  U_t = -(U_s0.array().rowwise() * s.transpose()) + U_t0.array().rowwise() * c.transpose();
}

class FlightModel {
 public:
  FlightModel(const Eigen::Ref<const Eigen::VectorXi>& kinds,
              const Eigen::Ref<const Eigen::VectorXi>& parents,
              const Eigen::Ref<const RowMatrixXd>& placements,
              const Eigen::Ref<const RowMatrixXd>& axes,
              const Eigen::Ref<const RowMatrixXd>& inertias,
              const Eigen::Ref<const Eigen::VectorXi>& body_joints,
              const Eigen::Ref<const RowMatrixXd>& U_s0, const Eigen::Ref<const RowMatrixXd>& U_t0,
              const Eigen::Ref<const RowMatrixXd>& U_g, const Vec3& I_c_vscmg);
  ~FlightModel();
  FlightModel(const FlightModel&) = delete;   // the kernels and Python's views hold this one
  FlightModel& operator=(const FlightModel&) = delete;

  // Everything that depends on the joint angles q_arm and the gimbal angles gamma [rad].
  void update(const Eigen::Ref<const Eigen::VectorXd>& q_arm,
              const Eigen::Ref<const Eigen::VectorXd>& gamma);
  // dT/dq of T = 1/2 omega_breve^T M* omega_breve (Eq. A.8) at the last update's configuration.
  Eigen::VectorXd dT_dq(const Vec3& omega_b, const Eigen::Ref<const Eigen::VectorXd>& qd);
  void body_kinematics(BodyKinematics& out) const;
  // A frame on joint `joint` at placement (R_jf, p_jf), at the last update: its rotation R_bf and
  // origin p_bf_b in B, and Pinocchio's LOCAL_WORLD_ALIGNED Jacobian J (6, 6 + n) in B, as
  // pin.computeFrameJacobian with the base at the origin gives them.
  void frame_kinematics(int joint, const Mat3& R_jf, const Vec3& p_jf, Mat3& R_bf, Vec3& p_bf_b,
                        Jacobian& J) const;

  const ConfigurationTerms& terms() const { return terms_; }
  const Eigen::MatrixXd& U_g() const { return U_g_; }
  const Vec3& I_c_vscmg() const { return I_c_vscmg_; }   // I_cs, I_ct, I_cg
  Eigen::Index n_arm() const { return n_arm_; }
  Eigen::Index n_gimbals() const { return U_g_.cols(); }
  Eigen::Index n_bodies() const { return body_joints_.size(); }

 private:
  struct Pinocchio;                 // model, data and configuration (flight_dynamics.cpp)
  std::unique_ptr<Pinocchio> pin_;
  Eigen::VectorXi body_joints_;
  Eigen::MatrixXd U_s0_, U_t0_, U_g_;   // (3, k) VSCMG axes at gamma = 0
  Vec3 I_c_vscmg_;
  Eigen::Index n_arm_;
  ConfigurationTerms terms_;
};

}  // namespace ff
