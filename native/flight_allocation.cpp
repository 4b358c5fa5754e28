// The allocator's per-tick numerics in C++ (flight/allocation.py is the reference): Eq. 11,
// the thrusters' NNLS split (native/nnls.cpp, scipy's algorithm), saturation and PWM with the
// dead-zone carry, and the VSCMG steering law Eq. 67-71. One call per tick.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <tuple>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/tuple.h>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "flight.hpp"
#include "flight_model.hpp"
#include "linalg.hpp"
#include "nnls.hpp"
#include "pyfields.hpp"
#include "results.hpp"

namespace nb = nanobind;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;

namespace ff {
namespace {

// numpy.allclose(a, b): |a - b| <= 1e-8 + 1e-5 |b| everywhere (NaN is never close).
bool allclose(const Vec3& a, const Vec3& b) {
  for (int i = 0; i < 3; ++i)
    if (!(std::fabs(a[i] - b[i]) <= 1e-8 + 1e-5 * std::fabs(b[i]))) return false;
  return true;
}

VectorXd clip(const VectorXd& x, double limit) {
  return x.unaryExpr([limit](double v) { return std::clamp(v, -limit, limit); });
}

// flight/allocation.py Allocator (with its ThrusterAllocator and VscmgSteering).
class AllocatorCore {
 public:
  // `thrusters` and `steering` are the Python ThrusterAllocator and VscmgSteering: the wrench map,
  // the VSCMG axes and every parameter are read from them by name.
  AllocatorCore(FlightModel& model, nb::handle thrusters, nb::handle steering)
      : model_(model), A_(matrix(thrusters, "A")) {
    const nb::object th = thrusters.attr("cfg"), sr = steering.attr("cfg");
    const nb::object vs = steering.attr("vs");
    f_max_ = number(th, "f_max");
    pwm_period_ = number(th, "pwm_period");
    min_on_time_ = number(th, "min_on_time");
    U_s0_ = matrix(steering, "U_s0");
    U_t0_ = matrix(steering, "U_t0");
    U_g_ = matrix(steering, "U_g");
    I_ws_ = number(steering, "I_ws");
    I_cs_ = number(steering, "I_cs");
    I_ct_ = number(steering, "I_ct");
    I_cg_ = number(steering, "I_cg");
    w_t_ = matrix(steering, "Wt").diagonal();
    sr_lambda0_ = number(sr, "sr_lambda0");
    sr_mu_ = number(sr, "sr_mu");
    max_gimbal_rate_ = number(vs, "max_gimbal_rate");
    max_wheel_acceleration_ = number(vs, "max_wheel_acceleration");
    const auto k = U_g_.cols();
    if (A_.rows() != 6 || U_s0_.rows() != 3 || U_s0_.cols() != k || U_t0_.cols() != k ||
        w_t_.size() != 2 * k)
      throw std::invalid_argument("AllocatorCore: wrench map or VSCMG arrays of the wrong shape");
  }

  // Allocator.allocate at the model's last update: (on_times, gimbal_rates, wheel_accelerations,
  // joint_torques, f_b, m_b). On a period start the on-times are modulated (the thrusters' carry
  // updated in place) and written to `held`; otherwise `held`, the period's, is repeated.
  std::tuple<VectorXd, VectorXd, VectorXd, VectorXd, Vec3, Vec3>
  allocate(const RowMat3& R_tb, const Vec3& f_t, const Ref<const VectorXd>& m_star,
           const Vec3& omega_b, const Ref<const VectorXd>& gamma, const Ref<const VectorXd>& omega_w,
           bool period_start, Ref<VectorXd> carry, Ref<VectorXd> held) const {
    const ConfigurationTerms& t = model_.terms();
    const auto n = t.J_v_bar.cols(), k = U_g_.cols();
    if (m_star.size() != 3 + n || gamma.size() != k || omega_w.size() != k ||
        carry.size() != A_.cols() || held.size() != A_.cols())
      throw std::invalid_argument("AllocatorCore.allocate: input of the wrong size");
    // Eq. 11 (dynamics.physical_forces).
    const Vec3 f_b = R_tb.transpose() * f_t;
    Vec3 m_b = m_star.head<3>() + skew(t.p_bc_b) * f_b;
    VectorXd tau = m_star.tail(n) + t.J_v_bar.transpose() * f_b;
    const VectorXd forces = thrust(f_b);
    const Vec3 f_b_alloc = A_.topRows<3>() * forces;
    // The thrust actually asked for may be saturated: keep Eq. 11's compensation honest.
    if (!allclose(f_b_alloc, f_b)) {
      m_b = m_star.head<3>() + t.p_bc_b.cross(f_b_alloc);
      tau = m_star.tail(n) + t.J_v_bar.transpose() * f_b_alloc;
    }
    auto [gimbal_rates, wheel_accelerations] = steer(m_b, omega_b, gamma, omega_w);
    if (period_start) modulate(forces, carry, held);
    return {held, gimbal_rates, wheel_accelerations, tau, f_b_alloc, m_b};
  }

 private:
  // ThrusterAllocator.forces: non-negative thrusts giving f_b with zero torque, in [0, f_max].
  VectorXd thrust(const Vec3& f_b) const {
    Eigen::Matrix<double, 6, 1> wrench;
    wrench << f_b, Vec3::Zero();
    NnlsResult r = nnls(A_, wrench, 3 * static_cast<int>(A_.cols()));
    if (r.info == 3) throw std::runtime_error("Maximum number of iterations reached.");
    const double peak = std::max(0.0, r.x.maxCoeff<Eigen::PropagateNaN>());
    if (peak > f_max_) r.x *= f_max_ / peak;
    return r.x;
  }

  // ThrusterAllocator.modulate: PWM on-times with the dead-zone carry (first-order feedback).
  void modulate(const VectorXd& forces, Ref<VectorXd> carry, Ref<VectorXd> on) const {
    for (Eigen::Index i = 0; i < forces.size(); ++i) {
      const double wanted = forces[i] / f_max_ * pwm_period_;
      if (wanted <= 0.0) carry[i] = 0.0;
      const double total = wanted + carry[i];
      const bool fire = total >= min_on_time_;
      on[i] = fire ? std::min(total, pwm_period_) : 0.0;
      carry[i] = fire ? 0.0 : total;
    }
  }

  // VscmgSteering.commands: Eq. 67 with G = [C D] of Eq. 68-71, the weighted singularity-robust
  // inverse, saturated: (gimbal rates, wheel accelerations).
  std::tuple<VectorXd, VectorXd> steer(const Vec3& m_b, const Vec3& omega_b,
                                       const Ref<const VectorXd>& gamma,
                                       const Ref<const VectorXd>& omega_w) const {
    const auto k = U_g_.cols();
    MatrixXd U_s, U_t;
    gimbal_axes(U_s0_, U_t0_, gamma, U_s, U_t);
    const double dI = I_cs_ - I_ct_;
    const Eigen::ArrayXd s_w = dI * (U_s.transpose() * omega_b).array();
    const Eigen::ArrayXd t_w = dI * (U_t.transpose() * omega_b).array();
    const MatrixXd W = (U_t.array().rowwise() * s_w.transpose() +
                        U_s.array().rowwise() * t_w.transpose()).matrix();                 // Eq. 71
    MatrixXd G(3, 2 * k);
    G.leftCols(k) = W + (U_t.array().rowwise() * (I_ws_ * omega_w.array()).transpose()).matrix() +
                    (skew(omega_b) * U_g_) * I_cg_;                                       // Eq. 69
    G.rightCols(k) = U_s * I_ws_;                                                         // Eq. 70
    const MatrixXd GW = G * w_t_.asDiagonal();
    const Mat3 GWG = GW * G.transpose();
    const double det = Eigen::PartialPivLU<Mat3>(GWG).determinant();   // as numpy's, by LU
    const double lam = sr_lambda0_ * std::exp(-sr_mu_ * det);
    const Vec3 rhs = m_b + (skew(omega_b) * U_s) * (I_ws_ * omega_w);
    const Vec3 y = Eigen::PartialPivLU<Mat3>(GWG + lam * Mat3::Identity()).solve(rhs);
    const VectorXd x = -GW.transpose() * y;
    return {clip(x.head(k), max_gimbal_rate_), clip(x.tail(k), max_wheel_acceleration_)};
  }

  FlightModel& model_;
  MatrixXd A_;                          // (6, n) wrench per newton of each thruster
  double f_max_, pwm_period_, min_on_time_;
  MatrixXd U_s0_, U_t0_, U_g_;          // (3, k) VSCMG axes at zero gimbal angles
  double I_ws_, I_cs_, I_ct_, I_cg_;
  VectorXd w_t_;                        // diagonal of Wt
  double sr_lambda0_, sr_mu_, max_gimbal_rate_, max_wheel_acceleration_;
};

}  // namespace

void bind_flight_allocation(nb::module_& m) {
  nb::class_<AllocatorCore>(m, "AllocatorCore")
      .def(nb::init<FlightModel&, nb::handle, nb::handle>(), nb::arg("model"),
           nb::arg("thrusters"), nb::arg("steering"), nb::keep_alive<1, 2>())
      .def("allocate", numpy_results(&AllocatorCore::allocate), nb::arg("R_tb"), nb::arg("f_t"),
           nb::arg("m_star"),
           nb::arg("omega_b"), nb::arg("gamma"), nb::arg("omega_w"), nb::arg("period_start"),
           nb::arg("carry").noconvert(), nb::arg("held").noconvert());
  // scipy.optimize.nnls(A, b, maxiter): (x, rnorm); the kernel of ThrusterAllocator.forces.
  m.def("nnls", [](const Ref<const MatrixXd>& A, const Ref<const VectorXd>& b, int maxiter) {
        const NnlsResult r = nnls(A, b, maxiter);
        if (r.info == 3) throw std::runtime_error("Maximum number of iterations reached.");
        return std::make_tuple(r.x, r.rnorm);
      }, nb::arg("A"), nb::arg("b"), nb::arg("maxiter"));
}

}  // namespace ff
