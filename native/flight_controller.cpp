// The controller's per-tick numerics in C++ (flight/controller.py, flight/nominal.py and
// flight/reaction.py are the reference): the same equations in the same order. The mode logic
// stays in Python; a tick is state() (kinematics, settling test) then control() (the mode's law).
#include <cmath>
#include <stdexcept>
#include <string>
#include <tuple>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#include <Eigen/QR>
#include <Eigen/SVD>

#include "flight.hpp"
#include "flight_model.hpp"
#include "linalg.hpp"
#include "pyfields.hpp"
#include "results.hpp"

namespace nb = nanobind;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;

namespace ff {
namespace {

// numpy's N = E - pinv(J) J for a wide J (m <= n), pinv with its default cutoff: singular values
// at most 1e-15 times the largest count as zero. The Moore-Penrose inverse is unique, so any
// accurate factorisation gives numpy's (LAPACK dgesdd) N to rounding once the rank is the same.
// Column-pivoted QR of J^T = Q R P^T: |r_ij| <= |r_ii| then bounds sigma_max / sigma_min by
// m 2^(m-1) |r_11| / |r_mm|; when that proves sigma_min > 1e-13 sigma_max (full row rank under
// numpy's cutoff, with a margin of 100), pinv(J) J projects on the row space, the first m columns
// of Q, and N on the last n - m. Otherwise (at or near a singularity) the SVD decides the rank.
MatrixXd null_space_projector(const MatrixXd& J) {
  const auto m = J.rows(), n = J.cols();
  const Eigen::ColPivHouseholderQR<MatrixXd> qr(J.transpose());
  const double r_11 = std::fabs(qr.matrixQR()(0, 0)), r_mm = std::fabs(qr.matrixQR()(m - 1, m - 1));
  if (r_mm > 1e-13 * std::ldexp(static_cast<double>(m), static_cast<int>(m) - 1) * r_11) {
    const MatrixXd Q = qr.householderQ();
    return Q.rightCols(n - m) * Q.rightCols(n - m).transpose();
  }
  const Eigen::JacobiSVD<MatrixXd> svd(J, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const VectorXd& s = svd.singularValues();
  const VectorXd s_inv = (s.array() > 1e-15 * s.maxCoeff()).select(s.cwiseInverse(), 0.0);
  return MatrixXd::Identity(n, n) -
         svd.matrixV() * s_inv.asDiagonal() * svd.matrixU().transpose() * J;
}

// reaction.escape_setpoints' along(): the unit vector of v, zero for a zero v.
VectorXd along(const VectorXd& v) {
  const double n = v.norm();
  return n > 1e-12 ? VectorXd(v / n) : VectorXd::Zero(v.size());
}

// flight/controller.py Controller: kinematics, settling test, the control laws of the modes.
class ControllerCore {
 public:
  // `cfg` is the Python ControllerConfig (gains read by field name); the end effector is the
  // frame on joint `ee_joint` at (R_je, p_je); `axis` the manoeuvre's unit axis (world).
  ControllerCore(FlightModel& model, int ee_joint, const RowMat3& R_je, const Vec3& p_je,
                 nb::handle cfg, const Vec3& axis)
      : model_(model), ee_joint_(ee_joint), R_je_(R_je), p_je_(p_je), axis_(axis) {
    const nb::object nominal = cfg.attr("nominal"), reaction = cfg.attr("reaction"),
                     modes = cfg.attr("modes");
    nominal_ = {number(nominal, "k_c"), number(nominal, "d_c"), number(nominal, "k_eps"),
                number(nominal, "d_omega"), number(nominal, "k_p"), number(nominal, "d_p"),
                number(nominal, "k_o"), number(nominal, "d_o"), number(nominal, "d_null")};
    reaction_ = {number(reaction, "k_c"), number(reaction, "d_c"), number(reaction, "k_eps"),
                 number(reaction, "d_omega"), vector(reaction, "k_q"), vector(reaction, "d_q")};
    safe_d_omega_ = number(cfg, "safe_d_omega");
    safe_d_q_ = vector(cfg, "safe_d_q");
    settle_position_ = number(modes, "settle_position");
    settle_joints_ = number(modes, "settle_joints");
    settle_speed_ = number(modes, "settle_speed");
    const auto n = model_.n_arm();
    if (reaction_.k_q.size() != n || reaction_.d_q.size() != n || safe_d_q_.size() != n)
      throw std::invalid_argument("ControllerCore: joint gains of the wrong size");
  }

  // The first tick's set points, the state at these inputs: (p_tc_t, p_te, R_te).
  std::tuple<Vec3, Vec3, RowMat3> initial_setpoints(const Vec4& q_tb, const Vec3& p_bt_b,
                                                    const Ref<const VectorXd>& q) {
    kinematics(q_tb, p_bt_b, q);
    Vec3 p_te;
    Mat3 R_te;
    Jacobian J_e;
    ee_pose_jacobian(p_te, R_te, J_e);
    return {p_tc_t_, p_te, R_te};
  }

  // Controller._state and the settling test against the set points (p_tc_d, q_d): returns
  // (p_tc_t, settled) and keeps the tick's kinematics and CoM error for control().
  std::tuple<Vec3, bool> state(const Vec4& q_tb, const Vec3& p_bt_b, const Vec3& v_b,
                               const Vec3& omega_b, const Ref<const VectorXd>& q,
                               const Ref<const VectorXd>& qd, const Vec3& p_tc_d,
                               const Ref<const VectorXd>& q_d) {
    if (qd.size() != q.size() || q_d.size() != q.size())
      throw std::invalid_argument("ControllerCore.state: qd or q_d of the wrong size");
    kinematics(q_tb, p_bt_b, q);
    const ConfigurationTerms& t = model_.terms();
    q_tb_ = q_tb;
    omega_b_ = omega_b;
    qd_ = qd;
    v_c_t_ = R_tb_ * (v_b - skew(t.p_bc_b) * omega_b + t.J_v_bar * qd);   // Eq. 9
    x_c_err_ = p_tc_t_ - p_tc_d;
    const bool settled = x_c_err_.norm() < settle_position_ &&
                         (q - q_d).cwiseAbs().maxCoeff<Eigen::PropagateNaN>() < settle_joints_ &&
                         v_c_t_.norm() < settle_speed_;
    return {p_tc_t_, settled};
  }

  // (f_t, m*) of `mode` at the last state(), with the set points after this tick's mode change
  // (the CoM error is the one of state(), as the reference computes it before the change).
  // NOMINAL: the end effector at p_te_0 + s axis, R_te_0, moving at s_dot axis.
  std::tuple<Vec3, VectorXd> control(const std::string& mode, const Ref<const VectorXd>& q_d,
                                     const Vec4& q_tb_d, const Vec3& p_te_0,
                                     const RowMat3& R_te_0, double s, double s_dot) {
    const Vec4 q_err = attitude_error(q_tb_d, q_tb_);
    if (mode == "NOMINAL") return nominal(q_err, p_te_0, R_te_0, s, s_dot);
    if (mode == "SAFE") {
      VectorXd m_star(3 + qd_.size());
      m_star << -safe_d_omega_ * omega_b_, -safe_d_q_.cwiseProduct(qd_);
      return {Vec3::Zero(), m_star};
    }
    if (mode == "REACTION" || mode == "HOLD") {
      if (q_d.size() != q_.size())
        throw std::invalid_argument("ControllerCore.control: q_d of the wrong size");
      return reaction(q_err, q_ - q_d);
    }
    throw std::invalid_argument("ControllerCore.control: unknown mode " + mode);
  }

  // Eq. 59-61 at the last state(): the CoM and joints at detection (p_tc_td, q_td) moved along
  // the estimated contact force and its joint torques: (p_tc_d, q_d).
  std::tuple<Vec3, VectorXd> escape_setpoints(const Vec3& p_tc_td, const Ref<const VectorXd>& q_td,
                                              const Vec3& f_ext_t_hat,
                                              const Ref<const VectorXd>& tau_ext_star_hat,
                                              double delta_p, double delta_q) const {
    const ConfigurationTerms& t = model_.terms();
    if (q_td.size() != t.J_v_bar.cols() || tau_ext_star_hat.size() != t.J_v_bar.cols())
      throw std::invalid_argument("ControllerCore.escape_setpoints: joints of the wrong size");
    const VectorXd tau_ext = tau_ext_star_hat + (t.J_v_bar.transpose() * R_tb_.transpose()) *
                                                    f_ext_t_hat;                    // Eq. 61
    const Vec3 p_tc_d = p_tc_td + delta_p * Vec3(along(f_ext_t_hat));               // Eq. 59
    const VectorXd q_d = q_td + delta_q * along(tau_ext);                           // Eq. 60
    return {p_tc_d, q_d};
  }

 private:
  struct Nominal { double k_c, d_c, k_eps, d_omega, k_p, d_p, k_o, d_o, d_null; };
  struct Reaction { double k_c, d_c, k_eps, d_omega; VectorXd k_q, d_q; };

  // The model at the joint angles (gimbals at zero) and the base and CoM positions in world.
  void kinematics(const Vec4& q_tb, const Vec3& p_bt_b, const Ref<const VectorXd>& q) {
    model_.update(q, VectorXd::Zero(model_.n_gimbals()));
    q_ = q;
    R_tb_ = quat_to_matrix(q_tb);
    p_tb_t_ = -R_tb_ * p_bt_b;                       // target at the world origin
    p_tc_t_ = p_tb_t_ + R_tb_ * model_.terms().p_bc_b;
  }

  // Controller._ee_pose_jacobian: end-effector pose in world, Jacobian (6, 6 + n) in world axes.
  void ee_pose_jacobian(Vec3& p_te, Mat3& R_te, Jacobian& J_e) const {
    Mat3 R_be;
    Vec3 p_be_b;
    Jacobian J_b;
    model_.frame_kinematics(ee_joint_, R_je_, p_je_, R_be, p_be_b, J_b);
    J_e.resize(6, J_b.cols());
    J_e.topRows<3>() = R_tb_ * J_b.topRows<3>();
    J_e.bottomRows<3>() = R_tb_ * J_b.bottomRows<3>();
    p_te = p_tb_t_ + R_tb_ * p_be_b;
    R_te = R_tb_ * R_be;
  }

  // nominal.circumcentroidal_jacobian and nominal.nominal_control (Eq. 62-63).
  std::tuple<Vec3, VectorXd> nominal(const Vec4& att_err, const Vec3& p_te_0, const Mat3& R_te_0,
                                     double s, double s_dot) const {
    const Nominal& g = nominal_;
    const ConfigurationTerms& t = model_.terms();
    Vec3 p_te;
    Mat3 R_te;
    Jacobian J_e;
    ee_pose_jacobian(p_te, R_te, J_e);
    const auto n = qd_.size();
    const auto J_vb = J_e.leftCols<3>(), J_wb = J_e.middleCols<3>(3);
    const MatrixXd G_wb = J_wb + J_vb * skew(t.p_bc_b);                 // Eq. 62
    const MatrixXd J_plus = J_e.rightCols(n) - J_vb * t.J_v_bar;
    const Vec3 p_e_err_t = p_te - (p_te_0 + s * axis_);
    const Vec3 o_e_err_t = quat_to_rotvec(matrix_to_quat(R_te * R_te_0.transpose()));
    const Vec3 v_e_d_t = s_dot * axis_;

    const Vec3 f_t = -g.k_c * x_c_err_ - g.d_c * v_c_t_;
    MatrixXd J_y = MatrixXd::Zero(9, 3 + n);
    J_y.topLeftCorner<3, 3>().setIdentity();
    J_y.block(3, 0, 6, 3) = G_wb;
    J_y.block(3, 3, 6, n) = J_plus;
    VectorXd omega_breve(3 + n);
    omega_breve << omega_b_, qd_;
    const VectorXd y = J_y * omega_breve;
    const Vec3 eps = att_err.head<3>();
    const double eta = att_err[3];
    // Attitude row: -J_phi^T K 2 eps - D omega_b exactly as Eq. 35b.
    Eigen::Matrix<double, 9, 1> w;
    w << -(eta * Mat3::Identity() + skew(eps)).transpose() * (g.k_eps * 2.0 * eps) -
             g.d_omega * y.head<3>(),
        -g.k_p * p_e_err_t - g.d_p * (y.segment<3>(3) - v_e_d_t),
        -g.k_o * o_e_err_t - g.d_o * y.tail<3>();
    VectorXd m_star = J_y.transpose() * w;
    // Damp the motion J_y cannot see (the arm's redundancy), projected by the null space.
    const MatrixXd N = null_space_projector(J_y);
    m_star -= (g.d_null * (N.transpose() * N)) * omega_breve;
    return {f_t, m_star};
  }

  // reaction.reaction_control (Eq. 35-37).
  std::tuple<Vec3, VectorXd> reaction(const Vec4& q_err, const VectorXd& q_joint_err) const {
    const Reaction& g = reaction_;
    const Vec3 f_t = -g.k_c * x_c_err_ - g.d_c * v_c_t_;                         // Eq. 35a
    const Vec3 eps = q_err.head<3>();
    const Mat3 J_eps = q_err[3] * Mat3::Identity() + skew(eps);                     // Eq. 37
    VectorXd m_star(3 + q_joint_err.size());
    m_star << -J_eps.transpose() * (g.k_eps * 2.0 * eps) - g.d_omega * omega_b_,   // Eq. 35b
        -g.k_q.cwiseProduct(q_joint_err) - g.d_q.cwiseProduct(qd_);
    return {f_t, m_star};
  }

  FlightModel& model_;
  int ee_joint_;
  Mat3 R_je_;
  Vec3 p_je_, axis_;
  Nominal nominal_;
  Reaction reaction_;
  double safe_d_omega_, settle_position_, settle_joints_, settle_speed_;
  VectorXd safe_d_q_;
  // The tick of the last state(): inputs, kinematics, CoM error against the set point then.
  Vec4 q_tb_;
  Vec3 omega_b_, p_tb_t_, p_tc_t_, v_c_t_, x_c_err_;
  Mat3 R_tb_;
  VectorXd q_, qd_;
};

}  // namespace

void bind_flight_controller(nb::module_& m) {
  nb::class_<ControllerCore>(m, "ControllerCore")
      .def(nb::init<FlightModel&, int, const RowMat3&, const Vec3&, nb::handle, const Vec3&>(),
           nb::arg("model"), nb::arg("ee_joint"), nb::arg("R_je"), nb::arg("p_je"), nb::arg("cfg"),
           nb::arg("axis"), nb::keep_alive<1, 2>())
      .def("initial_setpoints", &ControllerCore::initial_setpoints)
      .def("state", numpy_results(&ControllerCore::state))
      .def("control", numpy_results(&ControllerCore::control))
      .def("escape_setpoints", &ControllerCore::escape_setpoints);
}

}  // namespace ff
