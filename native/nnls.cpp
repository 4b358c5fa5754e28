// scipy.optimize.nnls in C++: a line-by-line port of scipy 1.17.1's scipy/optimize/__nnls.c
// (Lawson and Hanson's NNLS, "Solving Least Squares Problems", SIAM 1995, in scipy's C
// translation) with the LAPACK 3.12 routines it calls (dlarfgp, dlarf, dlartgp, dlapy2) and
// reference BLAS (ddot, dnrm2). A wide matrix (more columns than rows, as the thrusters' wrench
// map) has many non-negative least-squares solutions; the active set this algorithm walks picks
// one of them, so only the same algorithm gives the same thrusts. scipy's BLAS (OpenBLAS) sums in
// its own order, so results agree to rounding, not to the bit: where a problem is degenerate
// (on the thrusters' map, a base force with an exactly zero component), the rounding-level
// entries (thrusts of 1e-16 N) may come out with another sign pattern than scipy's.
#include "nnls.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace ff {
namespace {

// BLAS ddot (unit strides): sum of x[i] y[i] in index order.
double ddot(int n, const double* x, const double* y) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += x[i] * y[i];
  return s;
}

// BLAS dnrm2 (unit stride), Blue's algorithm as LAPACK 3.10+ writes it: three accumulators for
// tiny, medium and huge entries, so that no square under- or overflows.
double dnrm2(int n, const double* x) {
  const double tsml = std::ldexp(1.0, -511), tbig = std::ldexp(1.0, 486);
  const double ssml = std::ldexp(1.0, 537), sbig = std::ldexp(1.0, -538);
  const double maxN = std::numeric_limits<double>::max();
  if (n <= 0) return 0.0;
  bool notbig = true;
  double asml = 0.0, amed = 0.0, abig = 0.0;
  for (int i = 0; i < n; ++i) {
    const double ax = std::fabs(x[i]);
    if (ax > tbig) {
      abig += (ax * sbig) * (ax * sbig);
      notbig = false;
    } else if (ax < tsml) {
      if (notbig) asml += (ax * ssml) * (ax * ssml);
    } else {
      amed += ax * ax;
    }
  }
  double scl = 1.0, sumsq = 0.0;
  const bool med = amed > 0.0 || amed > maxN || amed != amed;
  if (abig > 0.0) {
    if (med) abig += (amed * sbig) * sbig;
    scl = 1.0 / sbig;
    sumsq = abig;
  } else if (asml > 0.0) {
    if (med) {
      amed = std::sqrt(amed);
      asml = std::sqrt(asml) / ssml;
      const double ymin = std::min(asml, amed), ymax = asml > amed ? asml : amed;
      sumsq = ymax * ymax * (1.0 + (ymin / ymax) * (ymin / ymax));
    } else {
      scl = 1.0 / ssml;
      sumsq = asml;
    }
  } else {
    sumsq = amed;
  }
  return scl * std::sqrt(sumsq);
}

// LAPACK dlapy2: sqrt(x^2 + y^2) without needless overflow.
double dlapy2(double x, double y) {
  if (std::isnan(x)) return x;
  if (std::isnan(y)) return y;
  const double w = std::max(std::fabs(x), std::fabs(y)), z = std::min(std::fabs(x), std::fabs(y));
  if (z == 0.0 || w > std::numeric_limits<double>::max()) return w;
  return w * std::sqrt(1.0 + (z / w) * (z / w));
}

// LAPACK 3.12 dlarfgp: the reflector H = I - tau v v^T (v[0] = 1, v[1:] written over x[0:n-1])
// with H [alpha; x] = [beta; 0], beta >= 0; alpha becomes beta.
void dlarfgp(int n, double& alpha, double* x, double& tau) {
  if (n <= 0) {
    tau = 0.0;
    return;
  }
  const double eps = std::ldexp(1.0, -52);                          // DLAMCH('P')
  const double smlnum = std::numeric_limits<double>::min() / std::ldexp(1.0, -53);   // S / E
  double xnorm = dnrm2(n - 1, x);
  if (xnorm <= eps * std::fabs(alpha)) {
    if (alpha >= 0.0) {
      tau = 0.0;
    } else {
      tau = 2.0;
      std::fill(x, x + n - 1, 0.0);
      alpha = -alpha;
    }
    return;
  }
  double beta = std::copysign(dlapy2(alpha, xnorm), alpha);
  int knt = 0;
  if (std::fabs(beta) < smlnum) {
    const double bignum = 1.0 / smlnum;
    do {
      ++knt;
      for (int i = 0; i < n - 1; ++i) x[i] *= bignum;
      beta *= bignum;
      alpha *= bignum;
    } while (std::fabs(beta) < smlnum && knt < 20);
    xnorm = dnrm2(n - 1, x);
    beta = std::copysign(dlapy2(alpha, xnorm), alpha);
  }
  const double savealpha = alpha;
  alpha += beta;
  if (beta < 0.0) {
    beta = -beta;
    tau = -alpha / beta;
  } else {
    alpha = xnorm * (xnorm / alpha);
    tau = alpha / beta;
    alpha = -alpha;
  }
  if (std::fabs(tau) <= smlnum) {
    if (savealpha >= 0.0) {
      tau = 0.0;
    } else {
      tau = 2.0;
      std::fill(x, x + n - 1, 0.0);
      beta = -savealpha;
    }
  } else {
    const double scale = 1.0 / alpha;
    for (int i = 0; i < n - 1; ++i) x[i] *= scale;
  }
  for (int j = 0; j < knt; ++j) beta *= smlnum;
  alpha = beta;
}

// LAPACK dlarf('L') on one column c (m entries): c = (I - tau v v^T) c, with dgemv and dger as
// reference BLAS computes them (trailing zeros of v and an all-zero c skipped).
void dlarf_column(int m, const double* v, double tau, double* c) {
  if (tau == 0.0) return;
  int lastv = m;
  while (lastv > 0 && v[lastv - 1] == 0.0) --lastv;
  if (std::none_of(c, c + lastv, [](double e) { return e != 0.0; })) return;   // ILADLC = 0
  const double work = ddot(lastv, c, v);                                         // dgemv('T')
  if (work == 0.0) return;                                                       // dger
  const double temp = -tau * work;
  for (int i = 0; i < lastv; ++i) c[i] += v[i] * temp;
}

// LAPACK dlartgp: the plane rotation [cs sn; -sn cs] [f; g] = [r; 0] with r >= 0.
void dlartgp(double f, double g, double& cs, double& sn, double& r) {
  const double safmn2 = std::ldexp(1.0, -484), safmx2 = 1.0 / safmn2;   // 2^INT(log2(S/E)/2)
  if (g == 0.0) {
    cs = std::copysign(1.0, f);
    sn = 0.0;
    r = std::fabs(f);
    return;
  }
  if (f == 0.0) {
    cs = 0.0;
    sn = std::copysign(1.0, g);
    r = std::fabs(g);
    return;
  }
  double f1 = f, g1 = g, scale = std::max(std::fabs(f1), std::fabs(g1));
  int count = 0;
  double unscale = 1.0;
  if (scale >= safmx2) {
    do {
      ++count;
      f1 *= safmn2;
      g1 *= safmn2;
      scale = std::max(std::fabs(f1), std::fabs(g1));
    } while (scale >= safmx2 && count < 20);
    unscale = safmx2;
  } else if (scale <= safmn2) {
    do {
      ++count;
      f1 *= safmx2;
      g1 *= safmx2;
      scale = std::max(std::fabs(f1), std::fabs(g1));
    } while (scale <= safmn2);
    unscale = safmn2;
  }
  r = std::sqrt(f1 * f1 + g1 * g1);
  cs = f1 / r;
  sn = g1 / r;
  for (int i = 0; i < count; ++i) r *= unscale;
  if (r < 0.0) {
    cs = -cs;
    sn = -sn;
    r = -r;
  }
}

// zz[0:indz] = the triangular solve of the columns of set P (in `indices` order) against zz.
void solve_triangular(int m, const double* a, const int* indices, int indz, double* zz) {
  int jj = 0;
  for (int k = 0; k < indz; ++k) {
    const int ip = indz - 1 - k;
    if (k != 0)
      for (int i = 0; i <= ip; ++i) zz[i] = zz[i] - a[i + jj * m] * zz[ip + 1];
    jj = indices[ip];
    zz[ip] = zz[ip] / a[ip + jj * m];
  }
}

// One solve's working state, as scipy's nnls keeps it: A and b rotated in place (column-major,
// a[i + j m] = A(i, j)), the solution x, the dual w, the scratch zz, and the column order
// `indices` with set P (the columns in the solution, indz of them) first, then set Z.
struct ActiveSet {
  int m, n;
  double *a, *b, *x;
  std::vector<double> w, zz;
  std::vector<int> indices;
  int indz = 0;

  ActiveSet(int m_, int n_, double* a_, double* b_, double* x_)
      : m(m_), n(n_), a(a_), b(b_), x(x_), w(n_, 0.0), zz(m_, 0.0), indices(n_) {
    for (int i = 0; i < n; ++i) indices[i] = i;
  }

  // Lawson and Hanson's outer loop (a column into set P) and inner loop (the infeasible ones
  // out); returns scipy's info, 1 (solved) or 3 (maxiter iterations reached).
  int solve(int maxiter) {
    int iteration = 0;
    while (indz < std::min(m, n)) {
      dual();
      int iz, j;
      double tau, pivot;
      if (!choose(iz, j, tau, pivot)) return 1;                     // KKT: x is optimal
      enter(iz, j, tau, pivot);
      while (true) {
        if (++iteration >= maxiter) return 3;
        if (!step()) break;                                         // all feasible
      }
      for (int k = 0; k < indz; ++k) x[indices[k]] = zz[k];
    }
    return 1;
  }

  // |b - A x| of the rotated b: the entries below set P's triangle.
  double rnorm() const { return indz < m ? dnrm2(m - indz, &b[indz]) : 0.0; }

  // The dual vector w = A^T (b - A x) on set Z, in the rotated coordinates.
  void dual() {
    for (int i = indz; i < n; ++i) {
      const int j = indices[i];
      w[j] = ddot(m - indz, &a[indz + j * m], &b[indz]);
    }
  }

  // The next column j (at position iz): the largest dual, linearly independent of set P, whose
  // new coefficient is positive; zz is b with the reflector (tau, pivot) of column j applied.
  // False when no dual is positive.
  bool choose(int& iz, int& j, double& tau, double& pivot) {
    while (true) {
      double wmax = 0.0;
      for (int k = indz; k < n; ++k) {
        if (w[indices[k]] > wmax) {
          wmax = w[indices[k]];
          iz = k;
        }
      }
      if (wmax <= 0.0) return false;
      j = indices[iz];
      pivot = a[indz + j * m];
      dlarfgp(m - indz, pivot, &a[indz + 1 + j * m], tau);
      const double unorm = indz > 0 ? dnrm2(indz, &a[j * m]) : 0.0;
      const double spacing = unorm > 0.0 ? std::nextafter(unorm, 2 * unorm) - unorm : 0.0;
      if (std::fabs(pivot) > 100.0 * spacing) {
        std::copy(b, b + m, zz.begin());
        const double pivot2 = a[indz + j * m];
        a[indz + j * m] = 1.0;
        dlarf_column(m - indz, &a[indz + j * m], tau, &zz[indz]);
        if (zz[indz] / pivot > 0.0) return true;
        a[indz + j * m] = pivot2;
      }
      w[j] = 0.0;                                                   // rejected
    }
  }

  // Move column j from set Z to set P; rotate the remaining columns; zero column j below the
  // pivot; zz = the solution on set P.
  void enter(int iz, int j, double tau, double pivot) {
    std::copy(zz.begin(), zz.end(), b);
    indices[iz] = indices[indz];
    indices[indz] = j;
    ++indz;
    for (int k = indz; k < n; ++k)
      dlarf_column(m - indz + 1, &a[indz - 1 + j * m], tau, &a[indz - 1 + indices[k] * m]);
    a[indz - 1 + j * m] = pivot;
    for (int i = indz; i < m; ++i) a[j * m + i] = 0.0;
    w[j] = 0.0;
    solve_triangular(m, a, indices.data(), indz, zz.data());
  }

  // One inner iteration: step from x towards zz until the first coefficient of set P reaches
  // zero, move the coefficients at zero to set Z, solve again on set P. False (nothing done)
  // when zz is feasible.
  bool step() {
    double alpha = 2.0;
    int jj = 0;
    for (int ip = 0; ip < indz; ++ip) {
      const int k = indices[ip];
      if (zz[ip] <= 0.0) {
        const double T = -x[k] / (zz[ip] - x[k]);
        if (alpha > T) {
          alpha = T;
          jj = ip;
        }
      }
    }
    if (alpha == 2.0) return false;
    for (int ip = 0; ip < indz; ++ip) {
      const int k = indices[ip];
      x[k] = x[k] + alpha * (zz[ip] - x[k]);
    }
    leave(jj);
    std::copy(b, b + m, zz.begin());
    solve_triangular(m, a, indices.data(), indz, zz.data());
    return true;
  }

  // Move the coefficient at position jj of set P to set Z, then any other of set P that is not
  // positive (rounding). (scipy would read indices[-1] had set P emptied; the theory keeps one
  // in, so stop there.)
  void leave(int jj) {
    int i = indices[jj];
    while (true) {
      x[i] = 0.0;
      if (jj != indz - 1) rotate_out(jj);
      --indz;
      indices[indz] = i;
      bool feasible = indz == 0;
      for (jj = 0; jj < indz; ++jj) {
        i = indices[jj];
        if (x[i] <= 0.0) break;
        if (jj == indz - 1) feasible = true;
      }
      if (feasible) return;
    }
  }

  // The columns of set P after position jj move up one, their triangle restored by plane
  // rotations (applied to b too).
  void rotate_out(int jj) {
    for (int jr = jj + 1; jr < indz; ++jr) {
      const int ii = indices[jr];
      indices[jr - 1] = ii;
      double cc, ss;
      dlartgp(a[jr - 1 + ii * m], a[jr + ii * m], cc, ss, a[jr - 1 + ii * m]);
      a[jr + ii * m] = 0.0;
      for (int k = 0; k < n; ++k) {
        if (k == ii) continue;
        const double tmp = a[jr - 1 + k * m];
        a[jr - 1 + k * m] = cc * tmp + ss * a[jr + k * m];
        a[jr + k * m] = -ss * tmp + cc * a[jr + k * m];
      }
      const double tmp = b[jr - 1];
      b[jr - 1] = cc * tmp + ss * b[jr];
      b[jr] = -ss * tmp + cc * b[jr];
    }
  }
};

}  // namespace

NnlsResult nnls(const Eigen::Ref<const Eigen::MatrixXd>& A,
                const Eigen::Ref<const Eigen::VectorXd>& b, int maxiter) {
  const int m = static_cast<int>(A.rows()), n = static_cast<int>(A.cols());
  if (m <= 0 || n <= 0 || b.size() != m)
    throw std::invalid_argument("nnls: A must be a non-empty (m, n) matrix and b an m-vector");
  if (!A.allFinite() || !b.allFinite())
    throw std::invalid_argument("nnls: A and b must not contain infs or NaNs");
  Eigen::MatrixXd a = A;                   // column-major: a[i + j m] = A(i, j)
  Eigen::VectorXd b_rotated = b;
  NnlsResult out{Eigen::VectorXd::Zero(n), 0.0, 1};
  ActiveSet set(m, n, a.data(), b_rotated.data(), out.x.data());
  out.info = set.solve(maxiter);
  out.rnorm = set.rnorm();
  return out;
}

}  // namespace ff
