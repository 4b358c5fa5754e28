// Module flight._native: the flight software's per-tick kernels (flight/*.py are the reference).
#include "flight.hpp"

NB_MODULE(_native, m) {
  m.doc() = "The flight software's per-tick kernels, compiled (flight/*.py are the reference).";
  // The nodes freeze their objects out of the garbage collector (nodes.runtime.spin_all), so
  // instances are still alive when the interpreter unloads the module: not a leak to report.
  nanobind::set_leak_warnings(false);
  ff::bind_flight_dynamics(m);
  ff::bind_flight_observer(m);
  ff::bind_flight_isolation(m);
  ff::bind_flight_fdir(m);
  ff::bind_flight_controller(m);
  ff::bind_flight_allocation(m);
  ff::bind_flight_estimators(m);
}
