// The flight software's compiled kernels (module flight._native): one bind function per file.
#pragma once

#include <nanobind/nanobind.h>

namespace ff {
void bind_flight_dynamics(nanobind::module_& m);
void bind_flight_observer(nanobind::module_& m);
void bind_flight_isolation(nanobind::module_& m);
void bind_flight_fdir(nanobind::module_& m);
void bind_flight_controller(nanobind::module_& m);
void bind_flight_allocation(nanobind::module_& m);
void bind_flight_estimators(nanobind::module_& m);
}  // namespace ff
