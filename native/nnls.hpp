// scipy.optimize.nnls in C++ (see native/nnls.cpp).
#pragma once

#include <Eigen/Core>

namespace ff {

struct NnlsResult {
  Eigen::VectorXd x;   // the solution, x >= 0
  double rnorm;        // |A x - b|
  int info;            // 1: solved, 3: iteration limit reached
};

// argmin |A x - b| subject to x >= 0, by scipy 1.17.1's Lawson-Hanson active-set algorithm
// (scipy's default maxiter is 3 n). Throws std::invalid_argument on non-finite input.
NnlsResult nnls(const Eigen::Ref<const Eigen::MatrixXd>& A,
                const Eigen::Ref<const Eigen::VectorXd>& b, int maxiter);

}  // namespace ff
