// The flight software's model (flight/dynamics.py FlightDynamics) as the other flight kernels
// see it: the Sect. III terms at the last configuration and frame kinematics. Pinocchio stays
// behind the Impl of native/flight_dynamics.cpp, so the kernels that use the model compile
// without its headers.
#pragma once

#include <memory>
#include <tuple>

#include <Eigen/Core>

#include "linalg.hpp"

namespace ff {

// FlightDynamics.update's terms (B axes), at the joint and gimbal angles of the last update.
struct FlightTerms {
  Eigen::MatrixXd M;          // (6 + n, 6 + n) Eq. 2
  Vec3 p_bc_b;                // CoM of the robot
  Eigen::MatrixXd J_v_bar;    // (3, n) Eq. 10
  Eigen::MatrixXd M_star;     // (3 + n, 3 + n) Eq. 33
  Eigen::MatrixXd J_w_bar;    // (3, n) Eq. 14
  Eigen::MatrixXd U_s, U_t;   // (3, k) VSCMG spin and transverse axes
  Mat3 I_c_Omega;             // Eq. 65/73
};

// flight/dynamics.py FlightDynamics (the model without VSCMG joints, base at the origin).
class FlightModel {
 public:
  using Jacobian = Eigen::Matrix<double, 6, Eigen::Dynamic>;

  FlightModel(const Eigen::Ref<const Eigen::VectorXi>& kinds,
              const Eigen::Ref<const Eigen::VectorXi>& parents,
              const Eigen::Ref<const RowMatrixXd>& placements,
              const Eigen::Ref<const RowMatrixXd>& axes,
              const Eigen::Ref<const RowMatrixXd>& inertias,
              const Eigen::Ref<const Eigen::VectorXi>& body_joints,
              const Eigen::Ref<const RowMatrixXd>& U_s0, const Eigen::Ref<const RowMatrixXd>& U_t0,
              const Eigen::Ref<const RowMatrixXd>& U_g, const Vec3& I_c_vscmg);
  ~FlightModel();
  FlightModel(const FlightModel&) = delete;
  FlightModel& operator=(const FlightModel&) = delete;

  // FlightDynamics.update: every term at joint angles q_arm and gimbal angles gamma [rad].
  const FlightTerms& update(const Eigen::Ref<const Eigen::VectorXd>& q_arm,
                            const Eigen::Ref<const Eigen::VectorXd>& gamma);
  const FlightTerms& terms() const { return terms_; }
  Eigen::Index n_arm() const { return n_arm_; }
  Eigen::Index n_gimbals() const { return U_g_.cols(); }

  // FlightDynamics.dT_dq at the last update's configuration (Eq. A.8).
  Eigen::VectorXd dT_dq(const Vec3& omega_b, const Eigen::Ref<const Eigen::VectorXd>& qd);

  // FlightDynamics.body_kinematics, stacked: R (3 n, 3), p (n, 3), J (6 n, n_arm).
  std::tuple<RowMatrixXd, RowMatrixXd, RowMatrixXd> body_kinematics() const;

  // A frame on joint `joint` at placement (R_jf, p_jf), at the last update: its rotation R_bf and
  // origin p_bf_b in B, and Pinocchio's LOCAL_WORLD_ALIGNED Jacobian (6, 6 + n) in B (linear;
  // angular), as pin.computeFrameJacobian with the base at the origin gives them.
  void frame_kinematics(int joint, const Mat3& R_jf, const Vec3& p_jf, Mat3& R_bf, Vec3& p_bf_b,
                        Jacobian& J) const;

 private:
  struct Impl;                  // Pinocchio's model and data (native/flight_dynamics.cpp)
  std::unique_ptr<Impl> impl_;
  Eigen::VectorXi body_joints_;
  Eigen::MatrixXd U_s0_, U_t0_, U_g_;   // (3, k) VSCMG axes at gamma = 0
  Vec3 I_c_vscmg_;                      // I_cs, I_ct, I_cg
  Eigen::Index n_arm_;
  FlightTerms terms_;
};

}  // namespace ff
