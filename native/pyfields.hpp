// The fields of a Python object (a config dataclass or a reference object of flight/*.py) read
// by name, so that a compiled kernel takes its parameters from the very object the reference
// uses. For constructors: each read is a Python attribute lookup.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>

namespace ff {

inline double number(nanobind::handle obj, const char* name) {
  return nanobind::cast<double>(obj.attr(name));
}

inline Eigen::VectorXd vector(nanobind::handle obj, const char* name) {
  return nanobind::cast<Eigen::VectorXd>(obj.attr(name));
}

inline Eigen::MatrixXd matrix(nanobind::handle obj, const char* name) {
  return nanobind::cast<Eigen::MatrixXd>(obj.attr(name));
}

}  // namespace ff
