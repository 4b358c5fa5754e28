// The per-tick sensor models of sim_bridge/sensors.py (SensorSuite.sample, .wrist) in C++:
// the gyro and the accelerometer (Eq. 74: y = x + b + eta, then b += eta_b), the wrist F/T
// sensor (the same form per axis), the encoders, joint velocities and joint torque sensors
// (uniform), the VSCMG tachometers. The random numbers stay numpy's: the Python side draws
// each stream's standard normals (the torque sensors' uniforms in [0, 1)) a block of ticks at
// a time, the very numbers it draws tick by tick, and the same operations follow in the same
// order (numpy's normal is loc + scale z, its uniform low + (high - low) u), so the two give
// the same values. The star tracker and the camera (Eq. 77, 3 Hz) stay in Python.
#include <array>
#include <stdexcept>
#include <string>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>

#include "linalg.hpp"
#include "results.hpp"
#include "sensors.hpp"

namespace nb = nanobind;
using namespace ff;
using Eigen::Ref;
using Eigen::VectorXd;
using Vector6 = Eigen::Matrix<double, 6, 1>;

namespace {

// sensors.py NATIVE_STREAMS, in that order
enum Stream { GYRO_NOISE, GYRO_BIAS, ACCEL_NOISE, ACCEL_BIAS, ENCODERS, JOINT_VELOCITY,
              JOINT_TORQUE, TACHOMETERS, WRIST_NOISE, WRIST_BIAS, N_STREAMS };

class SensorCore {
 public:
  SensorCore(double gyro_noise_std, double gyro_bias_step, const Vec3& gyro_bias,
             double accel_noise_std, double accel_bias_step, const Vec3& accel_bias,
             double encoder_sigma, double joint_velocity_sigma, double torque_half_width,
             const Eigen::Vector4d& tachometer_sigmas, const Vector6& wrist_noise_std,
             const Vector6& wrist_bias_step, const Vector6& wrist_bias)
      : gyro_noise_std_(gyro_noise_std), gyro_bias_step_(gyro_bias_step), gyro_bias_(gyro_bias),
        accel_noise_std_(accel_noise_std), accel_bias_step_(accel_bias_step),
        accel_bias_(accel_bias), encoder_sigma_(encoder_sigma),
        joint_velocity_sigma_(joint_velocity_sigma), torque_half_width_(torque_half_width),
        tach_(tachometer_sigmas), wrist_noise_std_(wrist_noise_std),
        wrist_bias_step_(wrist_bias_step), wrist_bias_(wrist_bias) {}

  // A stream's next block of random numbers: one row per tick.
  void refill(int stream, const Ref<const RowMatrixXd>& block) {
    if (stream < 0 || stream >= N_STREAMS) throw std::out_of_range("sensor stream index");
    blocks_[stream] = block;
    rows_[stream] = 0;
  }

  // SensorSuite.sample without the 3 Hz sensors and the wrist: omega_m, accel_m, q_m, qd_m,
  // tau_m, the gimbal angles, gimbal rates, wheel angles and wheel speeds, end to end in one
  // vector (one array to hand back: a returned array costs about a microsecond).
  VectorXd sample(const Vec3& omega_b, const Vec3& specific_force_b, const Ref<const VectorXd>& q,
         const Ref<const VectorXd>& qd, const Ref<const VectorXd>& tau,
         const Ref<const VectorXd>& gimbal_angles, const Ref<const VectorXd>& gimbal_rates,
         const Ref<const VectorXd>& wheel_angles, const Ref<const VectorXd>& wheel_speeds) {
    const Eigen::Index n = q.size(), k = gimbal_angles.size();
    const Vec3 omega_m = measure(omega_b, gyro_bias_, gyro_noise_std_, gyro_bias_step_,
                                 GYRO_NOISE, GYRO_BIAS);
    const Vec3 accel_m = measure(specific_force_b, accel_bias_, accel_noise_std_,
                                 accel_bias_step_, ACCEL_NOISE, ACCEL_BIAS);
    const double* z_q = row(ENCODERS, n);
    const double* z_qd = row(JOINT_VELOCITY, n);
    const double* u_tau = row(JOINT_TORQUE, n);
    const double* z_t = row(TACHOMETERS, 4 * k);
    VectorXd y(6 + 3 * n + 4 * k);
    y.head<3>() = omega_m;
    y.segment<3>(3) = accel_m;
    double* q_m = y.data() + 6;
    double* qd_m = q_m + n;
    double* tau_m = qd_m + n;
    const double low = -torque_half_width_, range = torque_half_width_ - low;
    for (Eigen::Index i = 0; i < n; ++i) {
      q_m[i] = q[i] + (0.0 + encoder_sigma_ * z_q[i]);
      qd_m[i] = qd[i] + (0.0 + joint_velocity_sigma_ * z_qd[i]);
      tau_m[i] = tau[i] + (low + range * u_tau[i]);
    }
    double* vscmg = tau_m + n;    // gimbal angles, gimbal rates, wheel angles, wheel speeds
    const Ref<const VectorXd>* truth[4] = {&gimbal_angles, &gimbal_rates, &wheel_angles,
                                           &wheel_speeds};
    for (int j = 0; j < 4; ++j)
      for (Eigen::Index i = 0; i < k; ++i)
        vscmg[j * k + i] = (*truth[j])[i] + (0.0 + tach_[j] * z_t[j * k + i]);
    return y;
  }

  // SensorSuite.wrist: y = x + b + eta per axis (force then torque), then one bias step.
  Vector6 wrist(const Vec3& force_e, const Vec3& torque_e) {
    const double* z = row(WRIST_NOISE, 6);
    const double* z_b = row(WRIST_BIAS, 6);
    Vector6 y;
    y << force_e, torque_e;
    for (int i = 0; i < 6; ++i) {
      y[i] = (y[i] + wrist_bias_[i]) + (0.0 + wrist_noise_std_[i] * z[i]);
      wrist_bias_[i] = wrist_bias_[i] + (0.0 + wrist_bias_step_[i] * z_b[i]);
    }
    return y;
  }

  Vec3 gyro_bias() const { return gyro_bias_; }
  Vec3 accel_bias() const { return accel_bias_; }
  Vector6 wrist_bias() const { return wrist_bias_; }

 private:
  // RandomWalkBias.measure: y = x + b + eta, then b += eta_b.
  Vec3 measure(const Vec3& x, Vec3& bias, double noise_std, double bias_step, int noise,
               int walk) {
    const double* z = row(noise, 3);
    const double* z_b = row(walk, 3);
    Vec3 y;
    for (int i = 0; i < 3; ++i) {
      y[i] = (x[i] + bias[i]) + (0.0 + noise_std * z[i]);
      bias[i] = bias[i] + (0.0 + bias_step * z_b[i]);
    }
    return y;
  }

  // The stream's numbers for this tick (its block's next row, of ``width`` entries).
  const double* row(int stream, Eigen::Index width) {
    const RowMatrixXd& block = blocks_[stream];
    if (rows_[stream] >= block.rows())
      throw std::runtime_error("sensor stream " + std::to_string(stream) + ": block used up");
    if (block.cols() != width)
      throw std::invalid_argument("sensor stream " + std::to_string(stream) + ": " +
                                  std::to_string(block.cols()) + " numbers a tick for " +
                                  std::to_string(width) + " values");
    return block.data() + block.cols() * rows_[stream]++;
  }

  double gyro_noise_std_, gyro_bias_step_;
  Vec3 gyro_bias_;
  double accel_noise_std_, accel_bias_step_;
  Vec3 accel_bias_;
  double encoder_sigma_, joint_velocity_sigma_, torque_half_width_;
  Eigen::Vector4d tach_;   // gimbal angle, gimbal rate, wheel angle, wheel speed
  Vector6 wrist_noise_std_, wrist_bias_step_, wrist_bias_;
  std::array<RowMatrixXd, N_STREAMS> blocks_;
  std::array<Eigen::Index, N_STREAMS> rows_{};
};

}  // namespace

void ff::bind_sensors(nb::module_& m) {
  nb::class_<SensorCore>(m, "SensorCore")
      .def(nb::init<double, double, const Vec3&, double, double, const Vec3&, double, double,
                    double, const Eigen::Vector4d&, const Vector6&, const Vector6&,
                    const Vector6&>(),
           nb::arg("gyro_noise_std"), nb::arg("gyro_bias_step"), nb::arg("gyro_bias"),
           nb::arg("accel_noise_std"), nb::arg("accel_bias_step"), nb::arg("accel_bias"),
           nb::arg("encoder_sigma"), nb::arg("joint_velocity_sigma"),
           nb::arg("torque_half_width"), nb::arg("tachometer_sigmas"),
           nb::arg("wrist_noise_std"), nb::arg("wrist_bias_step"), nb::arg("wrist_bias"))
      .def("refill", &SensorCore::refill)
      .def("sample", numpy_results(&SensorCore::sample))
      .def("wrist", numpy_results(&SensorCore::wrist))
      .def("gyro_bias", &SensorCore::gyro_bias)
      .def("accel_bias", &SensorCore::accel_bias)
      .def("wrist_bias", &SensorCore::wrist_bias);
}
