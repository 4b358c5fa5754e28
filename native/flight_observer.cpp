// The momentum observer of Eq. 20-22, 72-73 in C++ (flight/observer.py is the reference, and
// its module docstring the discretisation): one call per sample updates the shared flight
// model, the momenta, the residuals and the detection.
#include <cmath>
#include <optional>
#include <stdexcept>
#include <tuple>
#include <utility>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/tuple.h>

#include "flight.hpp"
#include "flight_model.hpp"
#include "results.hpp"
#include "thrusters.hpp"

namespace nb = nanobind;
using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;
using BoolVector = Eigen::Array<bool, Eigen::Dynamic, 1>;
using Vector6 = Eigen::Matrix<double, 6, 1>;

namespace ff {
namespace {

// observer.py _Sample: what the next step needs of this one.
struct Sample {
  double t = 0.0;
  VectorXd p, beta_x;   // (6 + n) [h_t_t, h_c_Omega_r, h_j]; [0, -[omega_b]^ h_c_Omega_r, dT/dq]
  Mat3 R_tb;
  Vec3 p_bc_b;
  MatrixXd J_v_bar;

  // Integrand of Eq. 20a/72/20c at this state under the inputs: beta_x + Gamma^-T (f_b, m_b,
  // tau), Eq. 11 inverted: f_t = R_tb f_b, m_c = m_b - [p_bc]^ f_b,
  // tau_star = tau - J_v_bar^T f_b.
  VectorXd beta(const Vec3& f_b, const Vec3& m_b, const Ref<const VectorXd>& tau) const {
    const Index n = tau.size();
    VectorXd b(6 + n);
    b.head<3>() = beta_x.head<3>() + R_tb * f_b;
    b.segment<3>(3) = beta_x.segment<3>(3) + (m_b - skew(p_bc_b) * f_b);
    b.tail(n) = beta_x.tail(n) + (tau - J_v_bar.transpose() * f_b);
    return b;
  }
};

class MomentumObserver {
 public:
  // K (6 + n) [1/s] gains of the stacked residual; threshold (3 + n) Eq. 22 epsilon of
  // [m_ext_c_hat, tau_ext_star_hat]; I_ws [kg m^2] wheel spin inertia (Eq. 64); the ee frame
  // (its joint and placement) where the wrist F/T sensor measures.
  MomentumObserver(FlightModel& dyn, const Ref<const VectorXd>& K, double K_f_isolation,
                   const Ref<const VectorXd>& threshold, double I_ws, int ee_joint,
                   const Mat3& R_je, const Vec3& p_je)
      : dyn_(dyn), K_(K), K_f_isolation_(K_f_isolation), threshold_(threshold), I_ws_(I_ws),
        ee_joint_(ee_joint), R_je_(R_je), p_je_(p_je), r_(VectorXd::Zero(K.size())) {
    if (K_.size() != 6 + dyn.n_arm() || threshold_.size() != 3 + dyn.n_arm())
      throw std::invalid_argument(
          "MomentumObserver: K must have 6 + n_arm, threshold 3 + n_arm elements");
  }

  void reset() {
    has_last_ = false;
    r_.setZero();
    f_iso_.setZero();
    e_f_.setZero();
  }

  // MomentumObserver.update, then detect: the residual r, which of its m_ext_c and
  // tau_ext_star components reach their thresholds (Eq. 22), and f_ext_t_iso_hat. v_corrected:
  // v_b was corrected by the velocity KF since the last sample (its force part of e is held).
  std::tuple<VectorXd, BoolVector, Vec3> update(
      double t, const Ref<const VectorXd>& q_arm, const Ref<const VectorXd>& qd_arm,
      const Vec3& omega_b, const Mat3& R_tb, const Vec3& v_b, const Ref<const VectorXd>& tau,
      const Vec3& f_b, const Vec3& m_b, const Ref<const VectorXd>& gamma,
      const Ref<const VectorXd>& gamma_dot, const Ref<const VectorXd>& omega_w,
      const std::optional<Vector6>& wrist, bool v_corrected) {
    const Index n = dyn_.n_arm(), k = dyn_.n_gimbals();
    if (qd_arm.size() != n || tau.size() != n || gamma_dot.size() != k || omega_w.size() != k)
      throw std::invalid_argument("MomentumObserver.update: qd_arm and tau need n_arm, "
                                  "gamma_dot and omega_w one element per VSCMG");
    dyn_.update(q_arm, gamma);
    Sample prev = std::exchange(last_, sample(t, qd_arm, omega_b, R_tb, v_b, gamma_dot, omega_w,
                                              wrist));
    const Sample& now = last_;
    const bool first = !has_last_;
    has_last_ = true;
    if (!first) {
      const double dt = t - prev.t;
      if (!(dt > 0.0))
        throw nb::value_error(nb::str("observer samples must advance in time: t={} after {}")
                                  .format(t, prev.t).c_str());
      // e_k = (p_k - p_{k-1}) / dt - beta_k (trapezoid in the state, inputs held);
      // r_k = a r_{k-1} + (1 - a) e_k, a = exp(-K dt)
      VectorXd e = (now.p - prev.p) / dt -
                   0.5 * (prev.beta(f_b, m_b, tau) + now.beta(f_b, m_b, tau));
      if (v_corrected) e.head<3>() = e_f_;   // an estimate's correction is not a force
      e_f_ = e.head<3>();
      const Eigen::ArrayXd a = (-K_ * dt).array().exp();
      r_ = (a * r_.array() + (1.0 - a) * e.array()).matrix();
      const double a_iso = std::exp(-K_f_isolation_ * dt);
      f_iso_ = a_iso * f_iso_ + (1.0 - a_iso) * e.head<3>();
    }
    // Eq. 22: |r_k| >= epsilon_k on m_ext_c_hat and tau_ext_star_hat
    const BoolVector detected = r_.tail(3 + n).array().abs() >= threshold_.array();
    return {r_, detected, f_iso_};
  }

  // [h_t_t, h_c_Omega_r, h_j] of the last sample.
  VectorXd p() const {
    if (!has_last_) throw std::logic_error("MomentumObserver: no sample since the last reset");
    return last_.p;
  }

 private:
  // The momenta and the state part of the integrand at the model's configuration (with the
  // wrist's wrench, the planned contact, as a known external force).
  Sample sample(double t, const Ref<const VectorXd>& qd, const Vec3& omega_b, const Mat3& R_tb,
                const Vec3& v_b, const Ref<const VectorXd>& gamma_dot,
                const Ref<const VectorXd>& omega_w, const std::optional<Vector6>& wrist) {
    const ConfigurationTerms& d = dyn_.terms();
    const Index n = dyn_.n_arm();
    const auto I_c_J_w_bar = d.M_star.topRightCorner(3, n);
    const auto M_m_tilde = d.M_star.bottomRightCorner(n, n);
    // Eq. 64: h_Omega = U_g I_cg gamma_dot + U_s I_ws omega_w; Eq. 73: h_c_Omega_r
    const Vec3 h_Omega = dyn_.U_g() * (dyn_.I_c_vscmg()[2] * gamma_dot) + d.U_s * (I_ws_ * omega_w);
    const Vec3 h_r = d.I_c_Omega * omega_b + I_c_J_w_bar * qd + h_Omega;
    Sample s{t, VectorXd(6 + n), VectorXd(6 + n), R_tb, d.p_bc_b, d.J_v_bar};
    // Eq. 20a: h_t_t = m v_c, v_c = R_tb (v_b - [p_bc]^ omega_b + J_v_bar qd) (Eq. 9)
    s.p.head<3>() = d.M(0, 0) * (R_tb * (v_b - skew(d.p_bc_b) * omega_b + d.J_v_bar * qd));
    s.p.segment<3>(3) = h_r;
    s.p.tail(n) = I_c_J_w_bar.transpose() * omega_b + M_m_tilde * qd;   // Eq. 20c: h_j
    s.beta_x.head<3>().setZero();
    s.beta_x.segment<3>(3) = -skew(omega_b) * h_r;
    s.beta_x.tail(n) = dyn_.dT_dq(omega_b, qd);
    if (wrist) {
      // FlightDynamics.ee_forces: (f_b, m_b, tau) = J_e^T [R_be f; R_be m], then Gamma^-T
      // (Eq. 11-12 inverted) into the integrand
      Mat3 R_be;
      Vec3 p_be_b;
      Jacobian J_e;
      dyn_.frame_kinematics(ee_joint_, R_je_, p_je_, R_be, p_be_b, J_e);
      Vector6 w_b;
      w_b << R_be * wrist->head<3>(), R_be * wrist->tail<3>();
      const VectorXd g = J_e.transpose() * w_b;
      const Vec3 f = g.head<3>();
      s.beta_x.head<3>() += R_tb * f;
      s.beta_x.segment<3>(3) += g.segment<3>(3) - skew(d.p_bc_b) * f;
      s.beta_x.tail(n) += g.tail(n) - d.J_v_bar.transpose() * f;
    }
    return s;
  }

  FlightModel& dyn_;
  VectorXd K_;
  double K_f_isolation_;   // [1/s] Eq. 20a's gain for the isolation's f_ext_t_iso_hat
  VectorXd threshold_;
  double I_ws_;
  int ee_joint_;
  Mat3 R_je_;
  Vec3 p_je_;
  VectorXd r_;
  Vec3 f_iso_ = Vec3::Zero();   // [N] f_ext_t_iso_hat, world
  Vec3 e_f_ = Vec3::Zero();     // [N] the force part of the last sample's e
  bool has_last_ = false;
  Sample last_;   // the last sample, the next one's previous
};

}  // namespace

void bind_flight_observer(nb::module_& m) {
  nb::class_<MomentumObserver>(m, "MomentumObserver")
      .def(nb::init<FlightModel&, const Ref<const VectorXd>&, double, const Ref<const VectorXd>&,
                    double, int, const Mat3&, const Vec3&>(),
           nb::arg("dyn"), nb::arg("K"), nb::arg("K_f_isolation"), nb::arg("threshold"),
           nb::arg("I_ws"),
           nb::arg("ee_joint"), nb::arg("R_je"), nb::arg("p_je"),
           nb::keep_alive<1, 2>())   // the model outlives the observer
      .def("reset", &MomentumObserver::reset)
      .def("update", numpy_results(&MomentumObserver::update), nb::arg("t"), nb::arg("q_arm"),
           nb::arg("qd_arm"),
           nb::arg("omega_b"), nb::arg("R_tb"), nb::arg("v_b"), nb::arg("tau"), nb::arg("f_b"),
           nb::arg("m_b"), nb::arg("gamma"), nb::arg("gamma_dot"), nb::arg("omega_w"),
           nb::arg("wrist").none(), nb::arg("v_corrected"))
      .def_prop_ro("p", &MomentumObserver::p);
  // observer.py ThrustModel's cluster (thrusters.py ThrusterCluster: latch, mean_wrench)
  nb::class_<Thrusters>(m, "ThrusterCluster")
      .def("__init__",
           [](Thrusters* t, double f_max, double pwm_period, double valve_delay, double tau_rise,
              double tau_fall, double min_on_time, const Ref<const RowMatrixXd>& force_map,
              const Ref<const RowMatrixXd>& torque_map) {
             new (t) Thrusters();
             t->init(f_max, pwm_period, valve_delay, tau_rise, tau_fall, min_on_time,
                     force_map, torque_map);
           },
           nb::arg("f_max"), nb::arg("pwm_period"), nb::arg("valve_delay"), nb::arg("tau_rise"),
           nb::arg("tau_fall"), nb::arg("min_on_time"), nb::arg("force_map"),
           nb::arg("torque_map"))
      .def("latch", &Thrusters::latch, nb::arg("t_period"), nb::arg("on_times"))
      .def("mean_wrench", [](Thrusters& t, double t_a, double t_b) {
             const VectorXd f = t.mean_forces(t_a, t_b);
             return results(std::make_tuple(Vec3(t.force_map * f), Vec3(t.torque_map * f)));
           }, nb::arg("t_a"), nb::arg("t_b"));
}

}  // namespace ff
