// The flight software's compiled kernels (module flight._native): one bind function per file.
#pragma once

#include <nanobind/nanobind.h>

namespace ff {
void bind_flight_dynamics(nanobind::module_& m);
void bind_flight_estimators(nanobind::module_& m);
}  // namespace ff
