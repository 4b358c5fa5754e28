// The compiled sensor models (sensors.cpp), bound into sim_bridge._native beside the plant.
#pragma once

#include <nanobind/nanobind.h>

namespace ff {

void bind_sensors(nanobind::module_& m);

}  // namespace ff
