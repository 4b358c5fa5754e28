// Module flight._native: the flight software's per-tick kernels (flight/*.py are the reference).
#include "flight.hpp"

NB_MODULE(_native, m) {
  m.doc() = "The flight software's per-tick kernels, compiled (flight/*.py are the reference).";
  ff::bind_flight_dynamics(m);
  ff::bind_flight_estimators(m);
}
