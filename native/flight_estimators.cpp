// The estimators' per-tick steps in C++ (Sect. VI.B; flight/attitude_ekf.py and
// flight/velocity_kf.py are the reference): the same equations in the same order, one call per
// predict and one per update. The arrays of the state are the Python filter's own numpy arrays,
// written in place, so that Python reads them as plain attributes. Eigen only (no Pinocchio
// headers: this unit compiles in seconds).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <initializer_list>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>

#include "flight.hpp"
#include "linalg.hpp"

namespace nb = nanobind;

namespace ff {
namespace {

// Error states: 6 or 9 (attitude), 6 to 12 (velocity); fixed capacity, no heap.
constexpr int kMaxStates = 12;
using StateVec = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxStates, 1>;
using StateMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor,
                               kMaxStates, kMaxStates>;
using StateBy3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor, kMaxStates, 3>;
using ThreeByState = Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor, 3, kMaxStates>;
using Lu3 = Eigen::PartialPivLU<Mat3>;   // as LAPACK's dgesv behind numpy's solve and inv
using StateMap = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
using Array = nb::ndarray<double, nb::c_contig, nb::device::cpu>;

// The data of a numpy array of the state: float64, C-contiguous, of the given shape. Never
// converted: a converted copy would not be the array Python reads.
double* state_data(nb::handle array, std::initializer_list<Eigen::Index> shape, const char* name) {
  Array a;
  bool ok = nb::try_cast(array, a, false) && a.ndim() == shape.size();
  size_t axis = 0;
  for (Eigen::Index n : shape) ok = ok && a.shape(axis++) == static_cast<size_t>(n);
  if (!ok)
    throw std::invalid_argument(std::string(name) +
                                ": not a C-contiguous float64 array of the state's shape");
  return a.data();
}

struct RotationIntegrals {
  Mat3 R, G1, G2;
};

// flight/attitude_ekf.py rotation_integrals: R = exp(-[ω]^ dt), Γ1 = ∫_0^dt exp(-[ω]^ s) ds,
// Γ2 = ∫_0^dt s exp(-[ω]^ s) ds; Taylor series to θ⁶ below θ = |ω| dt = series_below.
RotationIntegrals rotation_integrals(const Vec3& omega, double dt, double series_below) {
  const double wx = omega[0], wy = omega[1], wz = omega[2];
  const double w2 = wx * wx + wy * wy + wz * wz;
  const Mat3 Om = skew(omega);
  const Mat3 I = Mat3::Identity();
  const Mat3 Om2 = omega * omega.transpose() - w2 * I;   // [ω]^² = ω ω' - |ω|² I
  const double w = std::sqrt(w2), th = w * dt, th2 = th * th;
  double s1, c1, c2, d1, d2;
  if (th < series_below) {
    const double t4 = th2 * th2, t6 = th2 * th2 * th2;
    s1 = dt * (1.0 - th2 / 6.0 + t4 / 120.0 - t6 / 5040.0);
    c1 = std::pow(dt, 2) * (0.5 - th2 / 24.0 + t4 / 720.0 - t6 / 40320.0);
    c2 = std::pow(dt, 3) * (1.0 / 6.0 - th2 / 120.0 + t4 / 5040.0 - t6 / 362880.0);
    d1 = std::pow(dt, 3) * (1.0 / 3.0 - th2 / 30.0 + t4 / 840.0 - t6 / 45360.0);
    d2 = std::pow(dt, 4) * (0.125 - th2 / 144.0 + t4 / 5760.0 - t6 / 403200.0);
  } else {
    const double s = std::sin(th), c = std::cos(th);
    const double one_minus_c = 2.0 * std::pow(std::sin(0.5 * th), 2);   // 1 - cos θ
    s1 = s / w;
    c1 = one_minus_c / std::pow(w, 2);
    c2 = (th - s) / std::pow(w, 3);
    d1 = (s - th * c) / std::pow(w, 3);
    d2 = (0.5 * th2 + one_minus_c - th * s) / std::pow(w, 4);
  }
  return {I - s1 * Om + c1 * Om2, dt * I - c1 * Om + c2 * Om2,
          (0.5 * dt * dt) * I - d1 * Om + d2 * Om2};
}

// Eq. 77 over the sensor epochs since the last processed sample: K^n with
// n = max(1, round(since f_a)), rounding half to even as Python's round.
double markov_factor_since(double K, double since_sample, double rate) {
  return std::pow(K, std::max(1.0, std::nearbyint(since_sample * rate)));
}

// ε ← k ε, P_ε· and P_·ε scaled by k, P_εε += (1 - k²) σ² I (ε at rows e..e+2).
void markov_step(StateMat& P, Eigen::Index e, double k, double sigma) {
  P.middleRows(e, 3) *= k;
  P.middleCols(e, 3) *= k;
  P.block<3, 3>(e, e).diagonal().array() += (1.0 - k * k) * std::pow(sigma, 2);
}

// Rejection counters by reason, in the order of the reference's ``rejected`` dict.
class Rejections {
 public:
  Rejections(std::initializer_list<const char*> reasons) {
    for (const char* r : reasons) counts_.emplace_back(r, 0);
  }
  void count(const char* reason) {
    for (auto& [name, n] : counts_)
      if (std::strcmp(name, reason) == 0) {
        ++n;
        return;
      }
    throw std::logic_error(std::string("no rejection counter ") + reason);
  }
  nb::dict dict() const {
    nb::dict d;
    for (const auto& [name, n] : counts_) d[name] = n;
    return d;
  }

 private:
  std::vector<std::pair<const char*, long>> counts_;
};

enum class Verdict { use, reject, reinitialise };

// The filters' common bookkeeping of a gated update (the reference's counters).
struct Gating {
  Gating(double gate_, int max_rejections_) : gate(gate_), max_rejections(max_rejections_) {}

  double gate;             // chi-square gate on the 3-dof innovation
  int max_rejections;      // then the next out-of-gate sample re-initialises
  bool ready = false;
  long reinitialised = 0;
  long consecutive_rejections = 0;
  std::optional<double> last_nis;
  double since_sample = 0.0;   // [s] since the last processed sensor epoch

  // A sample of normalised innovation squared nis: used inside the gate; outside, rejected
  // unless max_rejections samples were rejected in a row before it (then: re-initialise).
  Verdict judge(double nis) {
    last_nis = nis;
    if (nis <= gate) return Verdict::use;
    if (consecutive_rejections >= max_rejections) {
      ++reinitialised;
      return Verdict::reinitialise;
    }
    ++consecutive_rejections;
    return Verdict::reject;
  }

  // A sample used (or the filter initialised from it): the sensor's epochs count from here.
  bool used() {
    since_sample = 0.0;
    consecutive_rejections = 0;
    return true;
  }
};

// ============================================================ attitude MEKF
struct AttitudeConstants {
  double q_omega, q_bias;      // [rad²/s], [rad²/s³] gyro noise and bias random-walk PSD
  double sigma_phi, st_rate, K_st, sigma_b0;   // Eq. 77 σ_Φ, f_a, K; bias prior σ
  bool augmented;              // ε (Eq. 77) in the state
  double r, floor;             // R = r I; white measurement-noise floor [rad]
  double max_rate, series_below, quat_norm_tolerance;
};

// flight/attitude_ekf.py AttitudeEKF: q̂_tb, b̂_ω, ε̂ and P of [δθ, δb_ω, (ε)].
class AttitudeEKF {
 public:
  // q_tb, b, eps, P, omega_m_prev: the Python filter's arrays (4,), (3,), (3,), (n, n), (3,).
  AttitudeEKF(const AttitudeConstants& c, double gate, int max_rejections, nb::handle q_tb_,
              nb::handle b_, nb::handle eps_, nb::handle P_, nb::handle omega_m_prev_)
      : q_tb(state_data(q_tb_, {4}, "q_tb")), b(state_data(b_, {3}, "b")),
        eps(state_data(eps_, {3}, "eps")),
        P(state_data(P_, {n_of(c), n_of(c)}, "P"), n_of(c), n_of(c)),
        omega_m_prev_value(state_data(omega_m_prev_, {3}, "omega_m_prev")),
        omega_m_prev_array(nb::borrow(omega_m_prev_)), arrays(nb::make_tuple(q_tb_, b_, eps_, P_)),
        c_(c), n_(n_of(c)), g_(gate, max_rejections) {
    H_ = ThreeByState::Zero(3, n_);
    H_.leftCols<3>().setIdentity();
    if (c_.augmented) H_.rightCols<3>().setIdentity();
  }

  // AttitudeEKF.predict: propagate q̂ and P over dt with the gyro sample (Eq. 74).
  void predict(const Vec3& omega_m, double dt) {
    if (!omega_m.allFinite()) return rejected.count("predict_nonfinite");
    if (omega_m.cwiseAbs().maxCoeff() > c_.max_rate) return rejected.count("predict_out_of_range");
    if (!(std::isfinite(dt) && dt >= 0.0)) return rejected.count("predict_bad_dt");
    const Vec3 prev = has_omega_m_prev ? Vec3(omega_m_prev_value) : omega_m;
    omega_m_prev_value = omega_m;
    has_omega_m_prev = true;
    if (!g_.ready || dt == 0.0) return;
    g_.since_sample += dt;
    // ω̄ = ½ (ω̂_{k-1} + ω̂_k),  ω̂ = ω_m - b̂;  q̂ ← q̂ ⊗ exp(ω̄ dt)
    const Vec3 omega_bar = 0.5 * (prev + omega_m) - b;
    const Vec4 q = quat_multiply(q_tb, rotvec_to_quat(omega_bar * dt));
    const RotationIntegrals ri = rotation_integrals(omega_bar, dt, c_.series_below);
    // Φ = [[R, -Γ1, 0], [0, I, 0], [0, 0, I]];  P = Φ P Φ' + Q
    StateMat Phi = StateMat::Identity(n_, n_);
    Phi.block<3, 3>(0, 0) = ri.R;
    Phi.block<3, 3>(0, 3) = -ri.G1;
    const StateMat P_new = Phi * P * Phi.transpose() + q_matrix(dt);
    if (!(q.allFinite() && P_new.allFinite())) return rejected.count("predict_nonfinite");
    q_tb = q / q.norm();
    P = 0.5 * (P_new + P_new.transpose());
  }

  // AttitudeEKF.update: star-tracker sample q_meas (x, y, z, w); true if used.
  bool update(const double* data, size_t size) {
    if (size != 4) return reject("bad_shape");
    const Eigen::Map<const Vec4> raw(data);
    if (!raw.allFinite()) return reject("nonfinite");
    const double norm = raw.norm();
    if (std::abs(norm - 1.0) > c_.quat_norm_tolerance) return reject("not_unit");
    const Vec4 q_meas = raw / norm;
    if (!g_.ready) return initialise(q_meas, false);
    Vec3 x_eps = eps;
    StateMat Pm = P;
    if (c_.augmented) {
      const double k = markov_factor_since(c_.K_st, g_.since_sample, c_.st_rate);
      markov_step(Pm, 6, k, c_.sigma_phi);
      x_eps = k * eps;
    }
    // z = log(q̂^* ⊗ q_m) = δθ + ε;  y = z - H x̂ (x̂ = [0, 0, ε̂]);  S = H P H' + R
    const Vec3 z = quat_to_rotvec(quat_multiply(quat_conjugate(q_tb), q_meas));
    const Vec3 y = c_.augmented ? Vec3(z - x_eps) : z;
    const Mat3 R = c_.r * Mat3::Identity();
    const StateBy3 PHt = Pm * H_.transpose();
    const Mat3 S = H_ * PHt + R;
    const Lu3 lu(S);
    switch (g_.judge(y.dot(lu.solve(y)))) {
      case Verdict::reinitialise: return initialise(q_meas, true);
      case Verdict::reject: return reject("gate");
      case Verdict::use: break;
    }
    // K = P H' S^-1;  δx = K y;  P = (I - KH) P (I - KH)' + K R K'   (Joseph form)
    const StateBy3 K = lu.solve(PHt.transpose()).transpose();
    const StateVec dx = K * y;
    const StateMat I_KH = StateMat::Identity(n_, n_) - K * H_;
    const StateMat P_j = I_KH * Pm * I_KH.transpose() + K * R * K.transpose();
    if (!(dx.allFinite() && P_j.allFinite())) return reject("nonfinite");
    // fold the error into the nominal state: q̂ ← q̂ ⊗ exp(δθ), b̂ ← b̂ + δb, ε̂ ← ε̂ + δε
    const Vec3 dth = dx.head<3>();
    const Vec4 q = quat_multiply(q_tb, rotvec_to_quat(dth));
    q_tb = q / q.norm();
    b = b + dx.segment<3>(3);
    if (c_.augmented) eps = x_eps + dx.segment<3>(6);
    // reset: P ← G P G',  G = blockdiag(I - ½ [δθ]^, I, I)
    StateMat G = StateMat::Identity(n_, n_);
    G.block<3, 3>(0, 0) -= 0.5 * skew(dth);
    const StateMat P_g = G * P_j * G.transpose();
    P = 0.5 * (P_g + P_g.transpose());
    return g_.used();
  }

  Gating& gating() { return g_; }

  // State, in the Python filter's arrays (the reference's attributes of the same names).
  Eigen::Map<Vec4> q_tb;
  Eigen::Map<Vec3> b, eps;
  StateMap P;
  Eigen::Map<Vec3> omega_m_prev_value;   // last valid gyro sample, once there is one
  bool has_omega_m_prev = false;
  nb::object omega_m_prev_array, arrays;   // the arrays, kept alive
  Rejections rejected{"nonfinite", "bad_shape", "not_unit", "gate", "predict_nonfinite",
                      "predict_out_of_range", "predict_bad_dt"};

 private:
  static Eigen::Index n_of(const AttitudeConstants& c) { return c.augmented ? 9 : 6; }

  bool reject(const char* reason) {
    rejected.count(reason);
    return false;
  }

  // AttitudeEKF._q_matrix: σ_ω² dt on θ, the bias random walk and its integral into θ.
  StateMat q_matrix(double dt) const {
    const double qb = c_.q_bias;
    StateMat Q = StateMat::Zero(n_, n_);
    Q.block<3, 3>(0, 0).diagonal().setConstant(c_.q_omega * dt + qb * std::pow(dt, 3) / 3.0);
    Q.block<3, 3>(0, 3).diagonal().setConstant(-0.5 * qb * std::pow(dt, 2));
    Q.block<3, 3>(3, 0).diagonal().setConstant(-0.5 * qb * std::pow(dt, 2));
    Q.block<3, 3>(3, 3).diagonal().setConstant(qb * dt);
    return Q;
  }

  // AttitudeEKF._initialise: q̂ = sample, b̂ = 0 (or kept), ε̂ = 0; P from σ_Φ and the prior.
  bool initialise(const Vec4& q_meas, bool keep_bias) {
    q_tb = q_meas;
    if (!keep_bias) b.setZero();
    eps.setZero();
    P.setZero();
    const double var_phi = std::pow(c_.sigma_phi, 2);
    if (c_.augmented) {
      P.block<3, 3>(0, 0).diagonal().setConstant(var_phi + c_.r);
      P.block<3, 3>(6, 6).diagonal().setConstant(var_phi);
      P.block<3, 3>(0, 6).diagonal().setConstant(-var_phi);
      P.block<3, 3>(6, 0).diagonal().setConstant(-var_phi);
    } else {
      P.block<3, 3>(0, 0).diagonal().setConstant(var_phi + std::pow(c_.floor, 2));
    }
    P.block<3, 3>(3, 3).diagonal().setConstant(std::pow(c_.sigma_b0, 2));
    g_.ready = true;
    return g_.used();
  }

  AttitudeConstants c_;
  Eigen::Index n_;
  Gating g_;
  ThreeByState H_;
};

// ============================================================ velocity KF
struct VelocityConstants {
  double q_a, q_ba, q_omega;   // accelerometer noise and bias random-walk PSD, gyro noise PSD
  double sigma_cam, cam_rate, K_cam;   // Eq. 77 σ, f_a, K
  Vec3 b_a0;                   // accelerometer-bias prior b̂_a
  double sigma_ba0;            // and its σ
  bool with_bias, augmented;   // b_a and ε (Eq. 77) in the state
  double r, floor, initial_velocity_sigma;   // R = r I; white floor [m]; σ of v_b = 0 [m/s]
  double max_rate, max_force, series_below;
};

// flight/velocity_kf.py VelocityKF: x = [p_bt_b, v_b, (b_a), (ε)] and P, the arithmetic of
// filterpy's KalmanFilter.predict and update (Joseph form) that the reference calls.
class VelocityKF {
 public:
  // x_, P_: the Python filter's arrays (n, 1) and (n, n), its filterpy-like x and P.
  VelocityKF(const VelocityConstants& c, double gate, int max_rejections, nb::handle x_,
             nb::handle P_)
      : x(state_data(x_, {n_of(c), 1}, "x"), n_of(c)),
        P(state_data(P_, {n_of(c), n_of(c)}, "P"), n_of(c), n_of(c)),
        x_array(nb::borrow(x_)), P_array(nb::borrow(P_)),
        c_(c), n_(n_of(c)), i_b_(6), i_e_(c.with_bias ? 9 : 6), g_(gate, max_rejections) {
    H_ = ThreeByState::Zero(3, n_);
    H_.leftCols<3>().setIdentity();
    if (c_.augmented) H_.middleCols<3>(i_e_).setIdentity();
  }

  // VelocityKF.predict: over dt with the rate omega_b [rad/s] and specific force accel_b [m/s²].
  void predict(const Vec3& omega_b, const Vec3& accel_b, double dt) {
    if (!(omega_b.allFinite() && accel_b.allFinite())) return rejected.count("predict_nonfinite");
    if (omega_b.cwiseAbs().maxCoeff() > c_.max_rate ||
        accel_b.cwiseAbs().maxCoeff() > c_.max_force)
      return rejected.count("predict_out_of_range");
    if (!(std::isfinite(dt) && dt >= 0.0)) return rejected.count("predict_bad_dt");
    const auto prev = prev_ ? *prev_ : std::make_pair(omega_b, accel_b);
    prev_ = std::make_pair(omega_b, accel_b);
    if (!g_.ready || dt == 0.0) return;
    g_.since_sample += dt;
    // ω̄ = ½ (ω_{k-1} + ω_k),  ā = ½ (a_{k-1} + a_k)
    const Vec3 omega_bar = 0.5 * (prev.first + omega_b);
    const Vec3 accel_bar = 0.5 * (prev.second + accel_b);
    StateMat F, Q;
    StateBy3 B;
    transition(omega_bar, dt, F, B, Q);
    // x = F x + B u;  P = F P F' + Q
    const StateVec x_new = F * x + B * accel_bar;
    const StateMat P_new = F * P * F.transpose() + Q;
    if (!(x_new.allFinite() && P_new.allFinite())) return rejected.count("predict_nonfinite");
    x = x_new;
    P = P_new;
  }

  // VelocityKF.update: camera sample p_bt_meas [m] (Eq. 76); true if used.
  bool update(const double* data, size_t size) {
    if (size != 3) return reject("bad_shape");
    const Vec3 z = Eigen::Map<const Vec3>(data);   // a copy: the sample may be a view of x
    if (!z.allFinite()) return reject("nonfinite");
    if (!g_.ready) return initialise(z, false);
    StateVec xm = x;
    StateMat Pm = P;
    if (c_.augmented) {
      const double k = markov_factor_since(c_.K_cam, g_.since_sample, c_.cam_rate);
      xm.segment<3>(i_e_) *= k;
      markov_step(Pm, i_e_, k, c_.sigma_cam);
    }
    // y = z - H x;  S = H P H' + R
    const Mat3 R = c_.r * Mat3::Identity();
    const Vec3 y = z - H_ * xm;
    const Mat3 S = H_ * Pm * H_.transpose() + R;
    switch (g_.judge(y.dot(Lu3(S).solve(y)))) {
      case Verdict::reinitialise: return initialise(z, true);
      case Verdict::reject: return reject("gate");
      case Verdict::use: break;
    }
    // filterpy's update: K = P H' S^-1 (inverse by LU), x = x + K y,
    // P = (I - KH) P (I - KH)' + K R K'   (Joseph form)
    const StateBy3 PHT = Pm * H_.transpose();
    const Mat3 SI = Lu3(H_ * PHT + R).inverse();
    const StateBy3 K = PHT * SI;
    const StateVec x_new = xm + K * (z - H_ * xm);
    const StateMat I_KH = StateMat::Identity(n_, n_) - K * H_;
    const StateMat P_new = I_KH * Pm * I_KH.transpose() + K * R * K.transpose();
    if (!(x_new.allFinite() && P_new.allFinite())) return reject("nonfinite");
    x = x_new;
    P = 0.5 * (P_new + P_new.transpose());
    return g_.used();
  }

  Gating& gating() { return g_; }

  // State, in the Python filter's arrays (filterpy's x and P in the reference).
  Eigen::Map<Eigen::VectorXd> x;
  StateMap P;
  nb::object x_array, P_array;
  Rejections rejected{"nonfinite", "bad_shape", "gate", "predict_nonfinite",
                      "predict_out_of_range", "predict_bad_dt"};

 private:
  static Eigen::Index n_of(const VelocityConstants& c) {
    return 6 + (c.with_bias ? 3 : 0) + (c.augmented ? 3 : 0);
  }

  bool reject(const char* reason) {
    rejected.count(reason);
    return false;
  }

  // VelocityKF.transition: F, B, Q of one step with ω held over dt; Q's gyro terms use x's p, v.
  void transition(const Vec3& omega, double dt, StateMat& F, StateBy3& B, StateMat& Q) const {
    const RotationIntegrals ri = rotation_integrals(omega, dt, c_.series_below);
    // F = [[R, -dt R, Γ2], [0, R, -Γ1], [0, 0, I]],  B = [-Γ2; Γ1; 0]
    F = StateMat::Identity(n_, n_);
    F.block<3, 3>(0, 0) = ri.R;
    F.block<3, 3>(0, 3) = -dt * ri.R;
    F.block<3, 3>(3, 3) = ri.R;
    if (c_.with_bias) {
      F.block<3, 3>(0, 6) = ri.G2;
      F.block<3, 3>(3, 6) = -ri.G1;
    }
    B = StateBy3::Zero(n_, 3);
    B.topRows<3>() = -ri.G2;
    B.middleRows<3>(3) = ri.G1;
    Q = q_white(dt);
    // gyro noise through -[ω]^ p and -[ω]^ v:  q_ω dt [[p]^; [v]^] [[p]^; [v]^]'
    Eigen::Matrix<double, 6, 3> S;
    S << skew(x.head<3>()), skew(x.segment<3>(3));
    Q.topLeftCorner<6, 6>() += (c_.q_omega * dt) * (S * S.transpose());
  }

  // VelocityKF._q_white: the accelerometer noise and bias random walk over dt.
  StateMat q_white(double dt) const {
    const double qa = c_.q_a, qb = c_.q_ba;
    StateMat Q = StateMat::Zero(n_, n_);
    auto diag = [&Q](Eigen::Index i, Eigen::Index j) { return Q.block<3, 3>(i, j).diagonal(); };
    diag(0, 0).setConstant(qa * std::pow(dt, 3) / 3.0);
    diag(0, 3).setConstant(-qa * std::pow(dt, 2) / 2.0);
    diag(3, 0).setConstant(-qa * std::pow(dt, 2) / 2.0);
    diag(3, 3).setConstant(qa * dt);
    if (c_.with_bias) {
      diag(0, 0).array() += qb * std::pow(dt, 5) / 20.0;
      diag(0, 3).array() += -qb * std::pow(dt, 4) / 8.0;
      diag(3, 0).array() += -qb * std::pow(dt, 4) / 8.0;
      diag(3, 3).array() += qb * std::pow(dt, 3) / 3.0;
      diag(0, 6).setConstant(qb * std::pow(dt, 3) / 6.0);
      diag(6, 0).setConstant(qb * std::pow(dt, 3) / 6.0);
      diag(3, 6).setConstant(-qb * std::pow(dt, 2) / 2.0);
      diag(6, 3).setConstant(-qb * std::pow(dt, 2) / 2.0);
      diag(6, 6).setConstant(qb * dt);
    }
    return Q;
  }

  // VelocityKF._initialise: p̂_bt = z, v̂_b = 0, b̂_a = prior, ε̂ = 0 (keep: v̂_b and b̂_a kept).
  bool initialise(const Vec3& z, bool keep) {
    if (!keep) {
      x.setZero();
      if (c_.with_bias) x.segment<3>(i_b_) = c_.b_a0;
    }
    x.head<3>() = z;
    if (c_.augmented) x.segment<3>(i_e_).setZero();
    P.setZero();
    const double var = std::pow(c_.sigma_cam, 2), floor2 = std::pow(c_.floor, 2);
    P.block<3, 3>(0, 0).diagonal().setConstant(var + floor2);
    if (c_.augmented) {
      P.block<3, 3>(i_e_, i_e_).diagonal().setConstant(var);
      P.block<3, 3>(0, i_e_).diagonal().setConstant(-var);
      P.block<3, 3>(i_e_, 0).diagonal().setConstant(-var);
    }
    P.block<3, 3>(3, 3).diagonal().setConstant(std::pow(c_.initial_velocity_sigma, 2));
    if (c_.with_bias) P.block<3, 3>(i_b_, i_b_).diagonal().setConstant(std::pow(c_.sigma_ba0, 2));
    g_.ready = true;
    return g_.used();
  }

  VelocityConstants c_;
  Eigen::Index n_, i_b_, i_e_;
  Gating g_;
  ThreeByState H_;
  std::optional<std::pair<Vec3, Vec3>> prev_;   // last valid (ω_b, a_m)
};

// ============================================================ bindings
using Sample = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;   // any shape

// The bookkeeping both filters expose under the reference's attribute names.
template <class Filter>
void bind_gating(nb::class_<Filter>& cls) {
  cls.def_prop_ro("ready", [](Filter& f) { return f.gating().ready; })
      .def_prop_ro("reinitialised", [](Filter& f) { return f.gating().reinitialised; })
      .def_prop_ro("consecutive_rejections",
                   [](Filter& f) { return f.gating().consecutive_rejections; })
      .def_prop_ro("last_nis", [](Filter& f) { return f.gating().last_nis; })
      .def_prop_rw("since_sample", [](Filter& f) { return f.gating().since_sample; },
                   [](Filter& f, double s) { f.gating().since_sample = s; })
      .def_prop_ro("rejected", [](Filter& f) { return f.rejected.dict(); });
}

void bind_attitude(nb::module_& m) {
  nb::class_<AttitudeEKF> cls(m, "AttitudeEKF",
                              "flight/attitude_ekf.py AttitudeEKF's steps, compiled.");
  cls.def("__init__",
          [](AttitudeEKF* f, nb::handle q_tb, nb::handle b, nb::handle eps, nb::handle P,
             nb::handle omega_m_prev, double q_omega, double q_bias, double sigma_phi,
             double st_rate, double K_st, double sigma_b0, bool augmented, double r, double floor,
             double gate, int max_consecutive_rejections, double max_angular_rate,
             double series_below, double quat_norm_tolerance) {
            new (f) AttitudeEKF({q_omega, q_bias, sigma_phi, st_rate, K_st, sigma_b0, augmented,
                                 r, floor, max_angular_rate, series_below, quat_norm_tolerance},
                                gate, max_consecutive_rejections, q_tb, b, eps, P, omega_m_prev);
          },
          nb::kw_only(), nb::arg("q_tb"), nb::arg("b"), nb::arg("eps"), nb::arg("P"),
          nb::arg("omega_m_prev"), nb::arg("q_omega"), nb::arg("q_bias"), nb::arg("sigma_phi"),
          nb::arg("st_rate"), nb::arg("K_st"), nb::arg("sigma_b0"), nb::arg("augmented"),
          nb::arg("r"), nb::arg("floor"), nb::arg("gate"), nb::arg("max_consecutive_rejections"),
          nb::arg("max_angular_rate"), nb::arg("series_below"), nb::arg("quat_norm_tolerance"))
      .def("predict", &AttitudeEKF::predict, nb::arg("omega_m"), nb::arg("dt"))
      .def("update", [](AttitudeEKF& f, Sample q) { return f.update(q.data(), q.size()); },
           nb::arg("q_meas"))
      .def_prop_ro("omega_m_prev", [](AttitudeEKF& f) -> nb::object {
        return f.has_omega_m_prev ? f.omega_m_prev_array : nb::none();
      });
  bind_gating(cls);
}

void bind_velocity(nb::module_& m) {
  nb::class_<VelocityKF> cls(m, "VelocityKF",
                             "flight/velocity_kf.py VelocityKF's steps, compiled.");
  cls.def("__init__",
          [](VelocityKF* f, nb::handle x, nb::handle P, double q_a, double q_ba, double q_omega,
             double sigma_cam, double cam_rate, double K_cam, Sample b_a0, double sigma_ba0,
             bool with_bias,
             bool augmented, double r, double floor, double initial_velocity_sigma, double gate,
             int max_consecutive_rejections, double max_angular_rate, double max_specific_force,
             double series_below) {
            if (b_a0.size() != 3) throw std::invalid_argument("VelocityKF: b_a0 must have 3 values");
            const Vec3 b0(b_a0.data()[0], b_a0.data()[1], b_a0.data()[2]);
            new (f) VelocityKF({q_a, q_ba, q_omega, sigma_cam, cam_rate, K_cam, b0, sigma_ba0,
                                with_bias, augmented, r, floor, initial_velocity_sigma,
                                max_angular_rate, max_specific_force, series_below},
                               gate, max_consecutive_rejections, x, P);
          },
          nb::kw_only(), nb::arg("x"), nb::arg("P"), nb::arg("q_a"), nb::arg("q_ba"),
          nb::arg("q_omega"), nb::arg("sigma_cam"), nb::arg("cam_rate"), nb::arg("K_cam"),
          nb::arg("b_a0"), nb::arg("sigma_ba0"), nb::arg("with_bias"), nb::arg("augmented"), nb::arg("r"),
          nb::arg("floor"), nb::arg("initial_velocity_sigma"), nb::arg("gate"),
          nb::arg("max_consecutive_rejections"), nb::arg("max_angular_rate"),
          nb::arg("max_specific_force"), nb::arg("series_below"))
      .def("predict", &VelocityKF::predict, nb::arg("omega_b"), nb::arg("accel_b"), nb::arg("dt"))
      .def("update", [](VelocityKF& f, Sample z) { return f.update(z.data(), z.size()); },
           nb::arg("p_bt_meas"))
      .def_prop_ro("x", [](VelocityKF& f) { return f.x_array; })
      .def_prop_ro("P", [](VelocityKF& f) { return f.P_array; });
  bind_gating(cls);
}

}  // namespace

void bind_flight_estimators(nb::module_& m) {
  bind_attitude(m);
  bind_velocity(m);
}

}  // namespace ff
