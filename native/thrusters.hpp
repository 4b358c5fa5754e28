// thrusters.py ThrusterCluster in C++: PWM latch, valve events, first-order rise and fall in
// closed form. The plant's thrusters (plant.cpp) and the observer's model of them
// (flight_observer.cpp, flight/observer.py ThrustModel).
#pragma once

#include <algorithm>
#include <cmath>
#include <tuple>
#include <vector>

#include <Eigen/Core>

#include "linalg.hpp"

namespace ff {

constexpr double EVENT_EPS = 1e-9;   // thrusters.py EVENT_EPS
constexpr double DECAYED = 1e-6;     // [N] thrusters.py: a closed valve's thrust below this is zero

// thrusters.py ThrusterCluster: PWM latch, valve events, first-order rise/fall in closed form.
struct Thrusters {
  double f_max, pwm_period, valve_delay, tau_rise, tau_fall, min_on_time;
  Eigen::Matrix<double, 3, Eigen::Dynamic> force_map, torque_map;
  Eigen::VectorXd t0, f0, target, tau;
  std::vector<bool> open;
  struct Event { double t; int i; bool opens; };
  std::vector<Event> events;   // sorted as Python sorts (time, thruster, opens) tuples

  int n() const { return static_cast<int>(t0.size()); }

  void init(double f_max_, double pwm, double delay, double rise, double fall, double min_on,
            const Eigen::Ref<const RowMatrixXd>& force_map_, const Eigen::Ref<const RowMatrixXd>& torque_map_) {
    f_max = f_max_; pwm_period = pwm; valve_delay = delay; tau_rise = rise; tau_fall = fall;
    min_on_time = min_on;
    force_map = force_map_; torque_map = torque_map_;
    const auto k = force_map.cols();
    t0 = Eigen::VectorXd::Zero(k); f0 = Eigen::VectorXd::Zero(k); target = Eigen::VectorXd::Zero(k);
    tau = Eigen::VectorXd::Constant(k, tau_fall);
    open.assign(k, false);
    events.clear();
  }

  double segment(double t, int i) const {
    return target[i] + (f0[i] - target[i]) * std::exp(-(t - t0[i]) / tau[i]);
  }

  void latch(double t_period, const Eigen::Ref<const Eigen::VectorXd>& on_times) {
    const double opens = t_period + valve_delay;
    for (int i = 0; i < n(); ++i) {
      double on = std::isnan(on_times[i]) ? 0.0
                  : std::isinf(on_times[i]) ? (on_times[i] > 0 ? pwm_period : 0.0)
                                            : on_times[i];
      on = std::clamp(on, 0.0, pwm_period);
      if (on < min_on_time) on = 0.0;   // dead-zone: no pulse
      if (!(on > 0.0)) continue;
      auto close = std::find_if(events.begin(), events.end(), [&](const Event& e) {
        return e.i == i && !e.opens && std::abs(e.t - opens) <= EVENT_EPS;
      });
      if (close != events.end())
        events.erase(close);   // full duty across the period boundary: the valve stays open
      else
        events.push_back({opens, i, true});
      events.push_back({opens + on, i, false});
    }
    std::stable_sort(events.begin(), events.end(), [](const Event& a, const Event& b) {
      return std::tie(a.t, a.i, a.opens) < std::tie(b.t, b.i, b.opens);
    });
  }

  bool idle() const {
    if (!events.empty()) return false;
    for (int i = 0; i < n(); ++i)
      if (open[i] || f0[i] != 0.0) return false;
    return true;
  }

  void advance(double t) {
    std::size_t k = 0;
    for (; k < events.size() && events[k].t <= t; ++k) {
      const Event& e = events[k];
      f0[e.i] = segment(e.t, e.i);
      t0[e.i] = e.t;
      open[e.i] = e.opens;
      target[e.i] = e.opens ? f_max : 0.0;
      tau[e.i] = e.opens ? tau_rise : tau_fall;
    }
    events.erase(events.begin(), events.begin() + k);
  }

  // thrusters.py mean_forces: each thruster's mean force over [t_a, t_b] (t_a at or after
  // the last time asked), integrated in closed form segment by segment.
  Eigen::VectorXd mean_forces(double t_a, double t_b) {
    if (idle()) return Eigen::VectorXd::Zero(n());
    advance(t_a);
    Eigen::VectorXd total = Eigen::VectorXd::Zero(n());
    double t = t_a;
    while (!events.empty() && events.front().t <= t_b) {
      const double te = events.front().t;
      add_integral(t, te, total);
      advance(te);
      t = te;
    }
    add_integral(t, t_b, total);
    forces(t_b);   // the decayed thrusts zeroed, as the sampling does
    return total / (t_b - t_a);
  }

  // thrusters.py _segment_integral of every thruster from a to b, added to total.
  void add_integral(double a, double b, Eigen::VectorXd& total) const {
    for (int i = 0; i < n(); ++i)
      total[i] += target[i] * (b - a) + (f0[i] - target[i]) * tau[i] *
                  (std::exp(-(a - t0[i]) / tau[i]) - std::exp(-(b - t0[i]) / tau[i]));
  }

  Eigen::VectorXd forces(double t) {
    if (idle()) return Eigen::VectorXd::Zero(n());
    advance(t);
    Eigen::VectorXd f(n());
    for (int i = 0; i < n(); ++i) {
      f[i] = segment(t, i);
      if (f[i] < DECAYED && !open[i]) { f0[i] = 0.0; f[i] = 0.0; }
    }
    return f;
  }
};

}  // namespace ff
