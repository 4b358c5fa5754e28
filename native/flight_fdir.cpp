// The encoder / joint-velocity consistency check in C++ (flight/fdir.py EncoderCheck is the
// reference, and its module docstring what it can and cannot tell apart): one call per sample.
#include <algorithm>
#include <deque>
#include <stdexcept>
#include <limits>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>

#include "flight.hpp"
#include "results.hpp"

namespace nb = nanobind;
using Eigen::Ref;
using Eigen::VectorXd;
using BoolVector = Eigen::Array<bool, Eigen::Dynamic, 1>;

namespace ff {
namespace {

constexpr double TIME_EPS = 1e-9;   // [s] fdir.py: the window and hold-time comparisons' slack

class EncoderCheck {
 public:
  EncoderCheck(double encoder_window, double encoder_threshold, double hold_time, int n_joints)
      : window_(encoder_window), threshold_(encoder_threshold), hold_time_(hold_time),
        n_(n_joints),
        last_bad_(VectorXd::Constant(n_joints, -std::numeric_limits<double>::infinity())),
        misfit_(VectorXd::Zero(n_joints)), peak_(VectorXd::Zero(n_joints)) {}

  void reset() { samples_.clear(); }

  // A valid sample at time t [s]; the joints flagged now.
  BoolVector update(double t, const Ref<const VectorXd>& q_m, const Ref<const VectorXd>& qd_m) {
    if (q_m.size() != n_ || qd_m.size() != n_)
      throw std::invalid_argument("EncoderCheck.update: q_m and qd_m need one element per joint");
    VectorXd integral = VectorXd::Zero(n_);   // cumulative trapezoid of qd_m since the reset
    if (!samples_.empty()) {
      const Sample& last = samples_.back();
      integral = last.integral + 0.5 * (last.qd + qd_m) * (t - last.t);
    }
    samples_.push_back({t, q_m, qd_m, integral});
    // The oldest sample at least W before t starts the window.
    while (samples_.size() > 2 && samples_[1].t <= t - window_ + TIME_EPS) samples_.pop_front();
    const Sample& a = samples_.front();
    if (t - a.t >= window_ - TIME_EPS) {
      misfit_ = ((q_m - a.q) - (integral - a.integral)).cwiseAbs();
      for (int i = 0; i < n_; ++i)
        if (misfit_[i] > threshold_) last_bad_[i] = t;
    }
    const BoolVector now = flagged(t);
    for (int i = 0; i < n_; ++i) peak_[i] = now[i] ? std::max(peak_[i], misfit_[i]) : 0.0;
    return now;
  }

  BoolVector flagged(double t) const { return (t - last_bad_.array()) <= hold_time_ + TIME_EPS; }

  const VectorXd& last_bad() const { return last_bad_; }
  const VectorXd& misfit() const { return misfit_; }
  const VectorXd& peak() const { return peak_; }

 private:
  struct Sample {
    double t;
    VectorXd q, qd, integral;
  };

  double window_, threshold_, hold_time_;
  int n_;
  std::deque<Sample> samples_;
  VectorXd last_bad_, misfit_, peak_;
};

}  // namespace

void bind_flight_fdir(nb::module_& m) {
  nb::class_<EncoderCheck>(m, "EncoderCheck")
      .def(nb::init<double, double, double, int>(), nb::arg("encoder_window"),
           nb::arg("encoder_threshold"), nb::arg("hold_time"), nb::arg("n_joints"))
      .def("reset", &EncoderCheck::reset)
      .def("update", numpy_results(&EncoderCheck::update), nb::arg("t"), nb::arg("q_m"),
           nb::arg("qd_m"))
      .def("flagged", &EncoderCheck::flagged, nb::arg("t"))
      // copies of the check's state (fdir.py attributes of the same names)
      .def_prop_ro("last_bad", [](const EncoderCheck& c) -> VectorXd { return c.last_bad(); })
      .def_prop_ro("misfit", [](const EncoderCheck& c) -> VectorXd { return c.misfit(); })
      .def_prop_ro("peak", [](const EncoderCheck& c) -> VectorXd { return c.peak(); });
}

}  // namespace ff
