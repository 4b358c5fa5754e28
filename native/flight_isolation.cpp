// Contact isolation and wrench reconstruction of Eq. 24-30 in C++ (flight/isolation.py is the
// reference, and its module docstring the method): Isolator (one tick's isolation over the
// bodies) and ContactTracker (the episode's point, Eq. 25 at it), one call per tick.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <tuple>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/tuple.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "flight.hpp"
#include "flight_model.hpp"

namespace nb = nanobind;
using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::Ref;
using Eigen::VectorXd;

namespace ff {
namespace {

constexpr double NaN = std::numeric_limits<double>::quiet_NaN();
constexpr double INF = std::numeric_limits<double>::infinity();
constexpr double BOX_PARALLEL = 1e-15;   // isolation.py box_entry: |u_k| below this is parallel
constexpr double PINV_RCOND = 1e-15;     // numpy.linalg.pinv's default cutoff (Eq. 27)
// numpy.linalg.lstsq's default cutoff for a 10 x 6 system (Eq. 25): eps max(rows, cols)
constexpr double LSTSQ_RCOND = 10 * std::numeric_limits<double>::epsilon();

// The minimum-norm least-squares solution of A x = b with the singular values at or below
// rcond times the largest taken as zero: pinv(A) b (rcond 1e-15) and lstsq(A, b) (eps
// max(m, n)) of numpy. It is unique (the Moore-Penrose pseudo-inverse), whichever SVD
// algorithm gives the singular values. Eq. 24's map has full column rank except at singular
// poses (the arm stretched out: every body's map loses rank there), where the cutoff drops
// the vanishing singular values as numpy's does.
VectorXd min_norm_solve(const MatrixXd& A, const VectorXd& b, double rcond) {
  Eigen::JacobiSVD<MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  svd.setThreshold(rcond);
  return svd.solve(b);
}

// Eq. 24's J_tilde*_p^T (3 + n, 6) for the point p_b (B) on body k, whose frame origin and
// fixed-base Jacobian are in kin; the point's own are J_vp = J_vk - [p - p_bk]^ J_wk, J_wp = J_wk.
MatrixXd wrench_map(const Vec3& p_b, const BodyKinematics& kin, Index k,
                    const ConfigurationTerms& d) {
  const auto& J_k = kin.J[k];
  const Index n = J_k.cols();
  const MatrixXd J_w = J_k.bottomRows<3>();
  const MatrixXd J_vp = J_k.topRows<3>() - skew(p_b - kin.p[k]) * J_w;
  MatrixXd A(3 + n, 6);
  A.topLeftCorner<3, 3>() = skew(p_b - d.p_bc_b);
  A.topRightCorner<3, 3>().setIdentity();
  A.bottomLeftCorner(n, 3) = (J_vp - d.J_v_bar).transpose();
  A.bottomRightCorner(n, 3) = J_w.transpose();
  return A;
}

// Smallest t with |o + t u - center| = radius (u unit), NaN if the line misses.
double sphere_entry(const Vec3& o, const Vec3& u, const Vec3& center, double radius) {
  const Vec3 w = o - center;
  const double b = w.dot(u);
  const double disc = b * b - (w.dot(w) - radius * radius);
  return disc >= 0.0 ? -b - std::sqrt(disc) : NaN;
}

// Nearest point of the segment p0-p1 to x.
Vec3 segment_point(const Vec3& x, const Vec3& p0, const Vec3& p1) {
  const Vec3 axis = p1 - p0;
  const double length2 = axis.dot(axis);
  const double s = (x - p0).dot(axis) / (length2 > 0.0 ? length2 : 1.0);
  return p0 + std::min(std::max(s, 0.0), 1.0) * axis;
}

// A body's contact shape in its frame: a capsule p0-p1 (a sphere when p0 = p1) or a box.
struct Shape {
  bool box;
  Vec3 p0, p1;        // capsule axis ends (box: unused)
  double radius;
  Vec3 center, half;  // box centre and half extents (capsule: unused)

  // isolation.py capsule_entry / box_entry of the line o + t u into the shape inflated by margin.
  double entry_t(const Vec3& o, const Vec3& u, double margin) const {
    return box ? box_entry(o, u, (half.array() + margin).matrix())
               : capsule_entry(o, u, radius + margin);
  }

  // The union of the cylinder side and the end spheres: the earliest entry of theirs; a line
  // parallel to the axis has no side entry.
  double capsule_entry(const Vec3& o, const Vec3& u, double r) const {
    const Vec3 axis = p1 - p0;
    const double length = axis.norm();
    const Vec3 a = axis / (length > 0.0 ? length : 1.0);
    const Vec3 w = o - p0;
    const Vec3 u_perp = u - u.dot(a) * a;
    const Vec3 w_perp = w - w.dot(a) * a;
    const double A = u_perp.dot(u_perp), B = w_perp.dot(u_perp);
    const double disc = B * B - A * (w_perp.dot(w_perp) - r * r);
    double t_side = NaN;
    if (A > parallel_eps && disc >= 0.0 && length > 0.0) {
      const double t = (-B - std::sqrt(disc)) / A;
      const double s = (w + t * u).dot(a);
      if (s >= 0.0 && s <= length) t_side = t;
    }
    return std::fmin(t_side, std::fmin(sphere_entry(o, u, p0, r), sphere_entry(o, u, p1, r)));
  }

  // Slab method for the axis-aligned box with half extents h.
  double box_entry(const Vec3& o, const Vec3& u, const Vec3& h) const {
    double t_in = -INF, t_out = INF;
    for (int k = 0; k < 3; ++k) {
      const double lo = center[k] - h[k] - o[k], hi = center[k] + h[k] - o[k];
      double t_near, t_far;
      if (std::abs(u[k]) < BOX_PARALLEL) {
        const bool inside_slab = lo <= 0.0 && hi >= 0.0;
        t_near = inside_slab ? -INF : INF;
        t_far = inside_slab ? INF : -INF;
      } else {
        const double t1 = lo / u[k], t2 = hi / u[k];
        t_near = std::min(t1, t2);
        t_far = std::max(t1, t2);
      }
      t_in = std::max(t_in, t_near);
      t_out = std::min(t_out, t_far);
    }
    return t_in <= t_out ? t_in : NaN;
  }

  // Isolator._entry_points: where the line enters the shape, NaN if nowhere; a line that
  // misses but enters the shape inflated by margin gives the surface point nearest that entry.
  Vec3 entry_point(const Vec3& o, const Vec3& u, double margin) const {
    const double t = entry_t(o, u, 0.0);
    if (!std::isnan(t) || !(margin > 0.0)) return o + t * u;
    const double t_margin = entry_t(o, u, margin);
    if (std::isnan(t_margin)) return Vec3::Constant(NaN);
    const Vec3 x = o + t_margin * u;
    if (box) return x.cwiseMax(center - half).cwiseMin(center + half);
    const Vec3 core = segment_point(x, p0, p1), d = x - core;
    return core + radius * d / d.norm();
  }

  // How deep x lies inside the shape [m], < 0 outside.
  double depth(const Vec3& x) const {
    if (box) return (half - (x - center).cwiseAbs()).minCoeff();
    return radius - (x - segment_point(x, p0, p1)).norm();
  }

  // Outward unit normal at the surface point x.
  Vec3 normal(const Vec3& x) const {
    if (!box) {
      const Vec3 d = x - segment_point(x, p0, p1);
      return d / d.norm();
    }
    const Vec3 rel = (x - center).cwiseQuotient(half);
    Index face;
    rel.cwiseAbs().maxCoeff(&face);
    Vec3 n = Vec3::Zero();
    n[face] = (rel[face] > 0.0) - (rel[face] < 0.0);   // numpy.sign
    return n;
  }

  double parallel_eps;   // isolation.py PARALLEL_EPS
};


// An isolation (isolation.py Isolation): body index (-1: none), point in the body's frame,
// force in world, Eq. 30 misfit per body (NaN where no candidate).
using Result = std::tuple<int, Vec3, Vec3, VectorXd>;

class Isolator {
 public:
  Isolator(const Ref<const Eigen::VectorXi>& round_bodies, const Ref<const RowMatrixXd>& p0,
           const Ref<const RowMatrixXd>& p1, const Ref<const VectorXd>& radius,
           const Ref<const Eigen::VectorXi>& box_bodies, const Ref<const RowMatrixXd>& center,
           const Ref<const RowMatrixXd>& half, double min_force, double surface_margin,
           double max_relative_delta, double tie_tolerance, bool outer_surface,
           const Ref<const VectorXd>& weights,
           double parallel_eps, double line_force_floor, double occlusion_depth)
      : shapes_(round_bodies.size() + box_bodies.size()), weights_(weights), min_force_(min_force),
        surface_margin_(surface_margin), max_relative_delta_(max_relative_delta),
        tie_tolerance_(tie_tolerance), outer_surface_(outer_surface),
        line_force_floor_(line_force_floor),
        occlusion_depth_(occlusion_depth) {
    const auto body = [&](int k) -> Shape& {
      if (k < 0 || k >= static_cast<int>(shapes_.size()))
        throw std::invalid_argument("Isolator: body index out of range");
      return shapes_[k];
    };
    for (Index i = 0; i < round_bodies.size(); ++i)
      body(round_bodies[i]) = {false, p0.row(i).transpose(), p1.row(i).transpose(), radius[i],
                               Vec3::Zero(), Vec3::Zero(), parallel_eps};
    for (Index i = 0; i < box_bodies.size(); ++i)
      body(box_bodies[i]) = {true, Vec3::Zero(), Vec3::Zero(), 0.0, center.row(i).transpose(),
                             half.row(i).transpose(), parallel_eps};
  }

  Index n_bodies() const { return static_cast<Index>(shapes_.size()); }

  // isolation.py fitted_residual: [m_ext_c_hat; tau_ext_star_hat], or with weights
  // [R_tb^T f_ext_t_hat; m; tau] weighted (force_residual).
  VectorXd fitted(const Mat3& R_tb, const Vec3& m_ext_c_hat,
                  const Ref<const VectorXd>& tau_ext_star_hat, const Vec3& f_ext_t_hat) const {
    const Index n = tau_ext_star_hat.size();
    if (weights_.size() == 0) {
      VectorXd r(3 + n);
      r << m_ext_c_hat, tau_ext_star_hat;
      return r;
    }
    if (weights_.size() != 6 + n)
      throw std::invalid_argument("Isolator: weights not 6 + the joint count");
    VectorXd r(6 + n);
    r << R_tb.transpose() * f_ext_t_hat, m_ext_c_hat, tau_ext_star_hat;
    return r.cwiseProduct(weights_);
  }

  // isolation.py fit_map: Eq. 24's map, or with weights the rows [I 0] of f_ext_t on top and
  // every row weighted.
  MatrixXd fit_map(const Vec3& p_b, const BodyKinematics& kin, Index k,
                   const ConfigurationTerms& d) const {
    MatrixXd A = wrench_map(p_b, kin, k, d);
    if (weights_.size() == 0) return A;
    MatrixXd A13 = MatrixXd::Zero(3 + A.rows(), 6);
    A13.topLeftCorner<3, 3>().setIdentity();
    A13.bottomRows(A.rows()) = A;
    return weights_.asDiagonal() * A13;
  }

  // Isolator.isolate at the model's last configuration, with its body kinematics.
  Result isolate(const FlightModel& dyn, const BodyKinematics& kin, const Mat3& R_tb,
                 const VectorXd& r) const;

 private:
  // isolation.py _occluded: the point point_b (B) lies deeper than occlusion_depth in a body
  // other than body k.
  bool occluded(const BodyKinematics& kin, Index k, const Vec3& point_b) const {
    double deepest = -INF;
    for (Index j = 0; j < n_bodies(); ++j)
      if (j != k)
        deepest = std::max(deepest, shapes_[j].depth(kin.R[j].transpose() * (point_b - kin.p[j])));
    return deepest > occlusion_depth_;
  }

  std::vector<Shape> shapes_;
  VectorXd weights_;   // 1/sigma per fitted row (IsolationConfig.weights); empty: the paper's fit
  double min_force_, surface_margin_, max_relative_delta_, tie_tolerance_;
  bool outer_surface_;   // a buried candidate loses to any on the outer surface (else: among ties)
  double line_force_floor_, occlusion_depth_;
};

Result Isolator::isolate(const FlightModel& dyn, const BodyKinematics& kin, const Mat3& R_tb,
                         const VectorXd& r) const {
  const Index n = n_bodies();
  if (static_cast<Index>(kin.R.size()) != n ||
      r.size() != (weights_.size() ? 6 : 3) + dyn.n_arm())
    throw std::invalid_argument("Isolator.isolate: residual or body count not the model's");
  const ConfigurationTerms& d = dyn.terms();
  const double r_norm = r.norm();
  std::vector<Vec3> f(n), u_i(n), point_i(n), point_b(n);
  VectorXd delta(n);
  std::vector<bool> ok(n);
  for (Index k = 0; k < n; ++k) {
    const Mat3& R = kin.R[k];
    const Vec3& o = kin.p[k];
    // Eq. 27: the wrench at the frame origin; Eq. 29: its line of action from there
    const VectorXd F = min_norm_solve(fit_map(o, kin, k, d), r, PINV_RCOND);
    f[k] = F.head<3>();
    double f_norm = f[k].norm();
    const bool has_line = f_norm > line_force_floor_;
    if (!has_line) f_norm = 1.0;
    const Vec3 u = has_line ? Vec3(f[k] / f_norm) : Vec3::UnitX();   // any unit if none
    const Vec3 s0 = f[k].cross(F.tail<3>()) / (f_norm * f_norm);     // f x m / |f|^2
    u_i[k] = R.transpose() * u;
    point_i[k] = has_line ? shapes_[k].entry_point(R.transpose() * s0, u_i[k], surface_margin_)
                          : Vec3::Constant(NaN);
    const bool hit = std::isfinite(point_i[k][0]);
    point_b[k] = o + R * point_i[k].unaryExpr([](double x) { return std::isnan(x) ? 0.0 : x; });
    // Eq. 30: misfit of the pure force f at the candidate point
    delta[k] = hit ? (fit_map(point_b[k], kin, k, d).leftCols<3>() * f[k] - r).norm() : NaN;
    ok[k] = hit && delta[k] <= max_relative_delta_ * r_norm;
  }
  // Candidates buried in another body: with outer_surface they lose to any on the outer surface.
  std::vector<bool> buried(n);
  bool any_ok = false, any_outer = false;
  for (Index k = 0; k < n; ++k) {
    buried[k] = ok[k] && occluded(kin, k, point_b[k]);
    any_ok = any_ok || ok[k];
    any_outer = any_outer || (ok[k] && !buried[k]);
  }
  if (!any_ok) return {-1, Vec3::Zero(), Vec3::Zero(), delta};
  if (outer_surface_ && any_outer)
    for (Index k = 0; k < n; ++k) ok[k] = ok[k] && !buried[k];
  Index best = -1;
  for (Index k = 0; k < n; ++k)
    if (ok[k] && (best < 0 || delta[k] < delta[best])) best = k;
  // Ties within tie_tolerance |r|: the outer-surface candidates, then the most normal incidence.
  std::vector<bool> ties(n);
  int n_ties = 0, n_outer = 0;
  for (Index k = 0; k < n; ++k) {
    ties[k] = ok[k] && delta[k] <= delta[best] + tie_tolerance_ * r_norm;
    n_ties += ties[k];
  }
  if (n_ties > 1) {
    std::vector<bool> outer(n);
    for (Index k = 0; k < n; ++k) {
      outer[k] = ties[k] && !buried[k];
      n_outer += outer[k];
    }
    if (n_outer > 0) ties = outer;
    double most = -INF;
    best = -1;
    for (Index k = 0; k < n; ++k) {
      if (!ties[k]) continue;
      const double incidence = -shapes_[k].normal(point_i[k]).dot(u_i[k]);
      if (best < 0 || incidence > most) best = k, most = incidence;
    }
  }
  if (f[best].norm() < min_force_) return {-1, Vec3::Zero(), Vec3::Zero(), delta};
  return {static_cast<int>(best), point_i[best], R_tb * f[best], delta};
}

// isolation.py ContactTracker: the running mean of the isolated points of an episode, in the
// tracked body's frame; a new body replaces it after winning switch_ticks ticks in a row.
class ContactTracker {
 public:
  ContactTracker(const Isolator& isolator, int switch_ticks)
      : isolator_(isolator), switch_ticks_(switch_ticks) {}

  void reset() {
    body_ = -1;
    sum_.setZero();
    count_ = 0;
    challenger_ = -1;
    wins_ = 0;
  }

  // ContactTracker.update with the detection set.
  Result update(const FlightModel& dyn, const Mat3& R_tb, const Vec3& m_ext_c_hat,
                const Ref<const VectorXd>& tau_ext_star_hat, const Vec3& f_ext_t_hat) {
    BodyKinematics kin;
    dyn.body_kinematics(kin);
    const VectorXd r = isolator_.fitted(R_tb, m_ext_c_hat, tau_ext_star_hat, f_ext_t_hat);
    Result iso = isolator_.isolate(dyn, kin, R_tb, r);
    const auto& [body, point_i, f_ext_t, delta] = iso;
    if (body < 0) {
      challenger_ = -1, wins_ = 0;
    } else if (body == body_ || body_ < 0) {
      body_ = body;
      sum_ += point_i, ++count_;
      challenger_ = -1, wins_ = 0;
    } else {
      wins_ = body == challenger_ ? wins_ + 1 : 1;
      challenger_ = body;
      if (wins_ >= switch_ticks_) {
        body_ = body, sum_ = point_i, count_ = 1;
        challenger_ = -1, wins_ = 0;
      }
    }
    if (body_ < 0) return iso;
    // Eq. 25 at the mean point: the wrench at a known contact point, least squares
    const Vec3 point = sum_ / static_cast<double>(count_);
    const Vec3 p_b = kin.p[body_] + kin.R[body_] * point;
    const VectorXd F = min_norm_solve(isolator_.fit_map(p_b, kin, body_, dyn.terms()), r,
                                      LSTSQ_RCOND);
    return {body_, point, R_tb * F.head<3>(), delta};
  }

 private:
  const Isolator& isolator_;
  int switch_ticks_;
  int body_ = -1, challenger_ = -1, wins_ = 0, count_ = 0;
  Vec3 sum_ = Vec3::Zero();
};

// Isolator.isolate from Python: the residuals as isolation.py takes them (f_ext_t_hat unused
// without weights).
Result isolate(const Isolator& iso, const FlightModel& dyn, const Mat3& R_tb,
               const Vec3& m_ext_c_hat, const Ref<const VectorXd>& tau_ext_star_hat,
               const Vec3& f_ext_t_hat) {
  BodyKinematics kin;
  dyn.body_kinematics(kin);
  return iso.isolate(dyn, kin, R_tb, iso.fitted(R_tb, m_ext_c_hat, tau_ext_star_hat, f_ext_t_hat));
}

}  // namespace

void bind_flight_isolation(nb::module_& m) {
  nb::class_<Isolator>(m, "Isolator")
      .def(nb::init<const Ref<const Eigen::VectorXi>&, const Ref<const RowMatrixXd>&,
                    const Ref<const RowMatrixXd>&, const Ref<const VectorXd>&,
                    const Ref<const Eigen::VectorXi>&, const Ref<const RowMatrixXd>&,
                    const Ref<const RowMatrixXd>&, double, double, double, double, bool,
                    const Ref<const VectorXd>&, double, double, double>(),
           nb::arg("round_bodies"), nb::arg("p0"), nb::arg("p1"), nb::arg("radius"),
           nb::arg("box_bodies"), nb::arg("center"), nb::arg("half"), nb::arg("min_force"),
           nb::arg("surface_margin"), nb::arg("max_relative_delta"), nb::arg("tie_tolerance"),
           nb::arg("outer_surface"), nb::arg("weights"), nb::arg("parallel_eps"),
           nb::arg("line_force_floor"), nb::arg("occlusion_depth"))
      .def("isolate", &isolate, nb::arg("dyn"), nb::arg("R_tb"), nb::arg("m_ext_c_hat"),
           nb::arg("tau_ext_star_hat"), nb::arg("f_ext_t_hat"));
  nb::class_<ContactTracker>(m, "ContactTracker")
      .def(nb::init<const Isolator&, int>(), nb::arg("isolator"), nb::arg("switch_ticks"),
           nb::keep_alive<1, 2>())   // the isolator outlives the tracker
      .def("reset", &ContactTracker::reset)
      .def("update", &ContactTracker::update, nb::arg("dyn"), nb::arg("R_tb"),
           nb::arg("m_ext_c_hat"), nb::arg("tau_ext_star_hat"), nb::arg("f_ext_t_hat"));
}

}  // namespace ff
