"""Wrench reconstruction and contact isolation from m_ext_c_hat and tau_ext_star_hat (Eq. 24-30).

The paper's scheme uses the rotational and joint residuals only (Sect. IV:
f_ext_t_hat carries the noise of v_b). Near the base that leaves one or two
directions of the wrench seen with a gain near 0.007 (the small J_v_bar,
docs: ISOLATION.md), so ``force_residual`` (ours, beyond the paper) adds
f_ext_t_hat of Eq. 20a as three more rows (the observer's f_ext_t_iso_hat, at
the other residuals' gain), each row weighted by one over its
residual's noise (``residual_sigma``): a weighted least squares over all 13
residuals in every fit below (Eq. 25, 27, 30). Everything is in base axes B at the configuration last given
to :meth:`FlightDynamics.update`; contact shapes are in their bodies' frames
(``RobotConfig.shapes``: capsules along the links' z, link 7 a sphere, the
base a box).

Eq. 24 for a wrench F = [f; m_p] (force, moment about the point p, in B)::

    [m_ext_c; tau_ext_star] = A(p) F,
    A(p) = [[ [p_cp]^,               E      ],
            [ (J_vp - J_v_bar)^T,    J_wp^T ]]           (10 x 6, J_tilde*_p^T)

with p_cp = p - p_bc and J_vp, J_wp the fixed-base Jacobians of a frame at p.

Isolation (Fig. 2): for every body i (the base and each link), fit the 6-D
wrench at frame i's origin (Eq. 27), take its line of action (Eq. 29) into
frame i and intersect it with the body's shape; the candidate point is where
the line enters the shape going along the force (a pushing force enters the
body there). Candidates are ranked by the misfit delta of a pure force at that
point (Eq. 30). Our additions, parameters in ``config/observer.yaml``:

* a contact whose estimated force is below ``min_force`` is not isolated (its
  line of action is noise). It applies to the best candidate, not to each body:
  a wrong body's fit can inflate the force (the base fits joint residuals
  through the small J_v_bar) while the right one keeps it small;
* a line that misses a shape but passes within ``surface_margin`` of it (a
  noisy line grazing the body) gives the surface point nearest to where it
  enters the inflated shape;
* a candidate whose misfit exceeds ``max_relative_delta`` |r| is rejected (a pure
  force on that body does not explain the residuals r);
* a contact point lies on the robot's outer surface: with ``outer_surface``, a
  candidate buried deeper than ``OCCLUSION_DEPTH`` in another body loses to
  every candidate on that surface, whatever their misfits. Where consecutive
  links overlap at a joint (link 3's end cap inside link 2's, the coaxial
  links 2 and 3), a line through the joint enters both; the child's fit has
  one more joint row to absorb noise in, so its misfit is often the lower one
  although its entry point is inside the parent;
* candidates within ``tie_tolerance`` |r| of the best misfit tie: a line of
  action through a joint's axis (or parallel to it) puts no torque on that
  joint, so the parent link explains the residuals as well (every normal force
  on links 1, 3, 5 and 7, whose joint axis is their own axis). Among tied
  candidates, buried points are dropped (the rule above, for ties only without
  ``outer_surface``), then the most normal incidence wins: contacts are
  frictionless (Sect. VI.A), the force is along the normal.

With compiled numerics (``numerics_choice``, as FlightDynamics) the isolation
and the tracker's tick are one call each of native/flight_isolation.cpp, on
the compiled model of the FlightDynamics they are given.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flight.dynamics import FlightDynamics
from sim_bridge import numerics
from sim_bridge.config import Fields
from sim_bridge.schema import BODY_NAMES, N_JOINTS, RobotConfig

#: |u_perp|^2 below which a line counts as parallel to a capsule's axis (it then
#: enters through an end cap): sin^2 of 1e-6 rad.
PARALLEL_EPS = 1e-12
#: [N] a fitted force below this has no line of action (numerically zero).
LINE_FORCE_FLOOR = 1e-9
#: [m] a tied candidate deeper than this inside another body is not on the outer surface
#: (tolerance for the end spheres that consecutive links share at their joint).
OCCLUSION_DEPTH = 1e-3


@dataclass(frozen=True)
class IsolationConfig:
    min_force: float            # [N] smallest force isolated
    surface_margin: float       # [m]
    max_relative_delta: float   # [-] of |r|, the (weighted) residuals fitted
    tie_tolerance: float        # [-] of the same norm
    switch_ticks: int           # a new body must win this many ticks in a row to replace the tracked one
    outer_surface: bool         # a buried candidate loses to any on the outer surface (else: among ties)
    force_residual: bool        # fit f_ext_t_hat (Eq. 20a) too, rows weighted by residual_sigma
    residual_sigma: tuple[float, float, float]   # [N, N m, N m] noise of f_ext_t, m_ext_c, tau*

    @staticmethod
    def from_fields(f: Fields) -> "IsolationConfig":
        sigma = f.sub("residual_sigma")
        cfg = IsolationConfig(min_force=f.number("min_force", gt=0),
                              surface_margin=f.number("surface_margin", ge=0),
                              max_relative_delta=f.number("max_relative_delta", gt=0),
                              tie_tolerance=f.number("tie_tolerance", ge=0),
                              switch_ticks=f.integer("switch_ticks", ge=1),
                              outer_surface=f.flag("outer_surface"),
                              force_residual=f.flag("force_residual"),
                              residual_sigma=tuple(sigma.number(k, gt=0) for k in
                                                   ("f_ext_t", "m_ext_c", "tau_ext_star")))
        sigma.done()
        f.done()
        return cfg

    def weights(self, n_joints: int) -> np.ndarray | None:
        """1/sigma of each fitted residual row, [f_ext_t (3); m_ext_c (3); tau* (n)]; None for
        the paper's unweighted fit of [m_ext_c; tau*]."""
        if not self.force_residual:
            return None
        s_f, s_m, s_tau = self.residual_sigma
        return np.concatenate([np.full(3, 1.0 / s_f), np.full(3, 1.0 / s_m),
                               np.full(n_joints, 1.0 / s_tau)])


@dataclass(frozen=True)
class Isolation:
    """Result of :meth:`Isolator.isolate`; ``body == "none"`` when nothing is isolated."""

    body: str               # base, link_i or none
    point_i: np.ndarray     # [m] contact point in the body's frame (zeros for none)
    f_ext_t: np.ndarray     # [N] estimated contact force in world (Eq. 25/27; zeros for none)
    delta: dict[str, float]  # Eq. 30 misfit [N m] per body; nan where it gave no candidate


# ------------------------------------------------------------------- Eq. 24
def _skew_rows(v: np.ndarray) -> np.ndarray:
    """[v_n]^ for each row of v (n, 3) -> (n, 3, 3)."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def wrench_map(p_b: np.ndarray, p_bi_b: np.ndarray, J_i: np.ndarray, p_bc_b: np.ndarray,
               J_v_bar: np.ndarray) -> np.ndarray:
    """Eq. 24's J_tilde*_p^T (n, 10, 6) for points p_b (n, 3) on bodies with frames at p_bi_b.

    ``J_i`` (n, 6, 7): fixed-base Jacobians of the bodies' frames (B axes); the
    point's own are J_vp = J_vi - [p - p_bi]^ J_wi, J_wp = J_wi.
    """
    J_v, J_w = J_i[:, 0:3], J_i[:, 3:6]
    J_vp = J_v - _skew_rows(p_b - p_bi_b) @ J_w
    A = np.zeros((len(p_b), 10, 6))
    A[:, 0:3, 0:3] = _skew_rows(p_b - p_bc_b)
    A[:, 0:3, 3:6] = np.eye(3)
    A[:, 3:, 0:3] = (J_vp - J_v_bar).transpose(0, 2, 1)
    A[:, 3:, 3:6] = J_w.transpose(0, 2, 1)
    return A


def fit_map(p_b: np.ndarray, p_bi_b: np.ndarray, J_i: np.ndarray, dyn: FlightDynamics,
            weights: np.ndarray | None) -> np.ndarray:
    """The map the fits use: Eq. 24's (n, 10, 6), or with ``weights`` the rows [I 0] of
    f_ext_t (the force itself, in B) on top and every row times its weight (n, 13, 6)."""
    A = wrench_map(p_b, p_bi_b, J_i, dyn.p_bc_b, dyn.J_v_bar)
    if weights is None:
        return A
    A13 = np.zeros((len(p_b), 3 + A.shape[1], 6))
    A13[:, 0:3, 0:3] = np.eye(3)
    A13[:, 3:] = A
    return A13 * weights[None, :, None]


def fitted_residual(R_tb: np.ndarray, m_ext_c_hat: np.ndarray, tau_ext_star_hat: np.ndarray,
                    f_ext_t_hat: np.ndarray | None, weights: np.ndarray | None) -> np.ndarray:
    """r = [m_ext_c_hat; tau_ext_star_hat], or with ``weights`` [R_tb^T f_ext_t_hat; m; tau]
    weighted (f_ext_t_hat is in world, Eq. 20a)."""
    if weights is None:
        return np.concatenate([m_ext_c_hat, tau_ext_star_hat])
    if f_ext_t_hat is None:
        raise ValueError("isolation with force_residual needs f_ext_t_hat")
    return np.concatenate([R_tb.T @ f_ext_t_hat, m_ext_c_hat, tau_ext_star_hat]) * weights


def reconstruct_wrench(dyn: FlightDynamics, body: str, point_i: np.ndarray,
                       m_ext_c_hat: np.ndarray, tau_ext_star_hat: np.ndarray,
                       R_tb: np.ndarray | None = None, f_ext_t_hat: np.ndarray | None = None,
                       weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 25: the wrench at a known contact point (body frame), least squares (weighted, with
    f_ext_t_hat and R_tb, when ``weights`` are given: :meth:`IsolationConfig.weights`).

    Returns (f_ext_b, m_ext_b): force and moment about the point, in B.
    """
    R, p, J = dyn.body_kinematics()
    k = BODY_NAMES.index(body)
    p_b = p[k] + R[k] @ point_i
    A = fit_map(p_b[None], p[k:k + 1], J[k:k + 1], dyn, weights)[0]
    r = fitted_residual(R_tb, m_ext_c_hat, tau_ext_star_hat, f_ext_t_hat, weights)
    F = np.linalg.lstsq(A, r, rcond=None)[0]
    return F[0:3], F[3:6]


# --------------------------------------------------------------- geometry
def _sphere_entry(o, u, center, radius):
    """Smallest t with |o + t u - center| = radius (u unit), nan if the line misses."""
    w = o - center
    b = np.einsum("ij,ij->i", w, u)
    disc = b * b - (np.einsum("ij,ij->i", w, w) - radius ** 2)
    with np.errstate(invalid="ignore"):
        return np.where(disc >= 0.0, -b - np.sqrt(disc), np.nan)


def capsule_entry(o: np.ndarray, u: np.ndarray, p0: np.ndarray, p1: np.ndarray,
                  radius: np.ndarray) -> np.ndarray:
    """Entry parameter t of the lines o + t u (unit u, rows) into capsules p0-p1; nan if none.

    The capsule is the union of its cylinder side and its two end spheres, so
    its entry is the earliest of theirs; a line parallel to the axis has no
    side entry and enters through a cap. p0 = p1 is a sphere.
    """
    axis = p1 - p0
    length = np.linalg.norm(axis, axis=1)
    a = axis / np.where(length > 0.0, length, 1.0)[:, None]
    w = o - p0
    u_perp = u - np.einsum("ij,ij->i", u, a)[:, None] * a
    w_perp = w - np.einsum("ij,ij->i", w, a)[:, None] * a
    A = np.einsum("ij,ij->i", u_perp, u_perp)
    B = np.einsum("ij,ij->i", w_perp, u_perp)
    disc = B * B - A * (np.einsum("ij,ij->i", w_perp, w_perp) - radius ** 2)
    side_ok = (A > PARALLEL_EPS) & (disc >= 0.0) & (length > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-B - np.sqrt(disc)) / A
        s = np.einsum("ij,ij->i", w + t_side[:, None] * u, a)
    t_side = np.where(side_ok & (s >= 0.0) & (s <= length), t_side, np.nan)
    return np.fmin(t_side, np.fmin(_sphere_entry(o, u, p0, radius),
                                   _sphere_entry(o, u, p1, radius)))


def box_entry(o: np.ndarray, u: np.ndarray, center: np.ndarray,
              half_extents: np.ndarray) -> np.ndarray:
    """Entry parameter t of the lines o + t u into axis-aligned boxes (slab method); nan if none."""
    lo, hi = center - half_extents - o, center + half_extents - o
    parallel = np.abs(u) < 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = lo / u, hi / u
    inside_slab = (lo <= 0.0) & (hi >= 0.0)
    t_near = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_far = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_in, t_out = t_near.max(axis=1), t_far.min(axis=1)
    return np.where(t_in <= t_out, t_in, np.nan)


def _segment_point(x, p0, p1):
    """Nearest point of the segments p0-p1 to the points x (rows)."""
    axis = p1 - p0
    length2 = np.einsum("ij,ij->i", axis, axis)
    s = np.clip(np.einsum("ij,ij->i", x - p0, axis) / np.where(length2 > 0.0, length2, 1.0),
                0.0, 1.0)
    return p0 + s[:, None] * axis


def _onto_capsule(x, p0, p1, radius):
    """Nearest point of the capsule surfaces to points x outside them."""
    core = _segment_point(x, p0, p1)
    d = x - core
    return core + radius[:, None] * d / np.linalg.norm(d, axis=1)[:, None]


# -------------------------------------------------------------- isolation
def _compiled_model(dyn: FlightDynamics):
    """dyn's compiled model, which the compiled isolation works on."""
    if dyn.compiled is None:
        raise ValueError("the compiled isolation needs a FlightDynamics with compiled numerics "
                         "(build both with the same numerics_choice)")
    return dyn.compiled


def _isolation(body: int, point_i: np.ndarray, f_ext_t: np.ndarray, delta: np.ndarray
               ) -> Isolation:
    """An Isolation from the compiled kernels' answer (body index, -1 for none)."""
    return Isolation(BODY_NAMES[body] if body >= 0 else "none", point_i, f_ext_t,
                     dict(zip(BODY_NAMES, delta.tolist())))


class Isolator:
    """Isolation of Eq. 26-30 over the base and the 7 links, vectorised over the bodies."""

    def __init__(self, robot: RobotConfig, cfg: IsolationConfig,
                 numerics_choice: str | None = None):
        self.cfg = cfg
        self.weights = cfg.weights(N_JOINTS)      # None: the paper's unweighted fit
        shapes = [robot.shapes[b] for b in BODY_NAMES]
        # capsules and spheres (a sphere is a capsule with p0 = p1 = centre), then boxes
        round_ = [(k, s) for k, s in enumerate(shapes) if s.type != "box"]
        boxes = [(k, s) for k, s in enumerate(shapes) if s.type == "box"]
        self._round = np.array([k for k, _ in round_], int)
        self._p0 = np.array([s.p0 if s.type == "capsule" else s.center for _, s in round_])
        self._p1 = np.array([s.p1 if s.type == "capsule" else s.center for _, s in round_])
        self._radius = np.array([s.radius for _, s in round_])
        self._box = np.array([k for k, _ in boxes], int)
        self._center = np.array([s.center for _, s in boxes]).reshape(-1, 3)
        self._half = np.array([s.half_extents for _, s in boxes]).reshape(-1, 3)
        self._core = None       # the compiled isolation (native/flight_isolation.cpp), if selected
        if numerics.use_native(numerics_choice):
            self._core = numerics.native_module("flight._native").Isolator(
                round_bodies=self._round.astype(np.int32), p0=self._p0, p1=self._p1,
                radius=self._radius, box_bodies=self._box.astype(np.int32), center=self._center,
                half=self._half, min_force=cfg.min_force, surface_margin=cfg.surface_margin,
                max_relative_delta=cfg.max_relative_delta, tie_tolerance=cfg.tie_tolerance,
                outer_surface=cfg.outer_surface,
                weights=np.zeros(0) if self.weights is None else self.weights,
                parallel_eps=PARALLEL_EPS, line_force_floor=LINE_FORCE_FLOOR,
                occlusion_depth=OCCLUSION_DEPTH)

    def force_input(self, f_ext_t_hat: np.ndarray | None) -> np.ndarray:
        """f_ext_t_hat for the compiled fit: zeros where it is unused (the paper's fit)."""
        if self.weights is None:
            return np.zeros(3)
        if f_ext_t_hat is None:
            raise ValueError("isolation with force_residual needs f_ext_t_hat")
        return f_ext_t_hat

    def _entry_t(self, o_i: np.ndarray, u_i: np.ndarray, margin: float) -> np.ndarray:
        """Entry parameter of each body's line into its shape inflated by margin, nan if none."""
        r, b = self._round, self._box
        t = np.full(len(o_i), np.nan)
        t[r] = capsule_entry(o_i[r], u_i[r], self._p0, self._p1, self._radius + margin)
        t[b] = box_entry(o_i[b], u_i[b], self._center, self._half + margin)
        return t

    def _entry_points(self, o_i: np.ndarray, u_i: np.ndarray) -> np.ndarray:
        """Where each body's line enters its shape (body frames), nan rows if none.

        A line that misses the shape but enters it inflated by ``surface_margin``
        gets the surface point nearest to that entry.
        """
        r, b = self._round, self._box
        t = self._entry_t(o_i, u_i, 0.0)
        x = o_i + t[:, None] * u_i
        graze = np.isnan(t)
        if graze.any() and self.cfg.surface_margin > 0.0:
            x_m = o_i + self._entry_t(o_i, u_i, self.cfg.surface_margin)[:, None] * u_i
            x_m[r] = _onto_capsule(x_m[r], self._p0, self._p1, self._radius)
            x_m[b] = np.clip(x_m[b], self._center - self._half, self._center + self._half)
            x[graze] = x_m[graze]
        return x

    def _depth(self, x_i: np.ndarray) -> np.ndarray:
        """How deep each point x_i[k] (frame of body k) lies inside body k's shape [m], < 0 outside."""
        r, b = self._round, self._box
        depth = np.empty(len(x_i))
        depth[r] = self._radius - np.linalg.norm(x_i[r] - _segment_point(x_i[r], self._p0, self._p1),
                                                 axis=1)
        depth[b] = np.min(self._half - np.abs(x_i[b] - self._center), axis=1)
        return depth

    def _normals(self, x_i: np.ndarray) -> np.ndarray:
        """Outward unit normals at the surface points x_i[k] of body k (its frame)."""
        r, b = self._round, self._box
        n = np.empty_like(x_i)
        d = x_i[r] - _segment_point(x_i[r], self._p0, self._p1)
        n[r] = d / np.linalg.norm(d, axis=1)[:, None]
        rel = (x_i[b] - self._center) / self._half
        face = np.argmax(np.abs(rel), axis=1)
        n[b] = 0.0
        n[b, face] = np.sign(rel[np.arange(len(b)), face])
        return n

    def _occluded(self, R: np.ndarray, o: np.ndarray, point_b: np.ndarray) -> np.ndarray:
        """For each body k's candidate point_b[k] (B): inside another body deeper than OCCLUSION_DEPTH."""
        x = np.einsum("jli,kjl->kji", R, point_b[:, None, :] - o[None, :, :])   # (k, j, 3) in frame j
        depth = np.array([self._depth(xk) for xk in x])
        np.fill_diagonal(depth, -np.inf)
        return depth.max(axis=1) > OCCLUSION_DEPTH

    def isolate(self, dyn: FlightDynamics, R_tb: np.ndarray, m_ext_c_hat: np.ndarray,
                tau_ext_star_hat: np.ndarray, f_ext_t_hat: np.ndarray | None = None
                ) -> Isolation:
        """The contact body, point (body frame) and force (world) explaining the residuals
        (``f_ext_t_hat``, world, Eq. 20a: fitted too with ``force_residual``, else unused).

        The force is the body's Eq. 27 fit, which is also Eq. 25's force at any
        point of that body (moving the reference point does not change the fit).
        """
        if self._core is not None:
            return _isolation(*self._core.isolate(_compiled_model(dyn), R_tb, m_ext_c_hat,
                                                  tau_ext_star_hat, self.force_input(f_ext_t_hat)))
        cfg, w = self.cfg, self.weights
        r = fitted_residual(R_tb, m_ext_c_hat, tau_ext_star_hat, f_ext_t_hat, w)
        r_norm = float(np.linalg.norm(r))
        R, o, J = dyn.body_kinematics()
        # Eq. 27: wrench at each frame origin; Eq. 29: its line of action from there
        F = np.einsum("nij,j->ni", np.linalg.pinv(fit_map(o, o, J, dyn, w)), r)
        f, m_o = F[:, 0:3], F[:, 3:6]
        f_norm = np.linalg.norm(f, axis=1)
        has_line = f_norm > LINE_FORCE_FLOOR
        f_norm = np.where(has_line, f_norm, 1.0)
        u = np.where(has_line[:, None], f / f_norm[:, None], [1.0, 0.0, 0.0])  # any unit if none
        s0 = np.cross(f, m_o) / (f_norm ** 2)[:, None]   # (-[f]^)^# m = f x m / |f|^2
        point_i = self._entry_points(np.einsum("nji,nj->ni", R, s0),
                                     np.einsum("nji,nj->ni", R, u))
        point_i[~has_line] = np.nan
        hit = np.isfinite(point_i[:, 0])
        point_b = o + np.einsum("nij,nj->ni", R, np.nan_to_num(point_i))
        # Eq. 30: misfit of the pure force f_i at the candidate point
        A_p = fit_map(point_b, o, J, dyn, w)
        delta = np.where(hit, np.linalg.norm(np.einsum("nij,nj->ni", A_p[:, :, 0:3], f) - r,
                                             axis=1), np.nan)
        deltas = dict(zip(BODY_NAMES, delta.tolist()))
        ok = hit & (delta <= cfg.max_relative_delta * r_norm)
        if not ok.any():
            return Isolation("none", np.zeros(3), np.zeros(3), deltas)
        buried = self._occluded(R, o, point_b)
        if cfg.outer_surface and (ok & ~buried).any():
            ok &= ~buried
        best = int(np.nanargmin(np.where(ok, delta, np.nan)))
        ties = ok & (delta <= delta[best] + cfg.tie_tolerance * r_norm)
        if ties.sum() > 1:
            outer = ties & ~buried
            ties = outer if outer.any() else ties
            incidence = -np.einsum("ij,ij->i", self._normals(point_i),
                                   np.einsum("nji,nj->ni", R, u))
            best = int(np.argmax(np.where(ties, incidence, -np.inf)))
        if np.linalg.norm(f[best]) < cfg.min_force:
            return Isolation("none", np.zeros(3), np.zeros(3), deltas)
        return Isolation(BODY_NAMES[best], point_i[best].copy(), R_tb @ f[best], deltas)


class ContactTracker:
    """Isolation over a contact episode: the point is fixed on the body (Sect. IV.C).

    The paper's isolation assumes the point of application does not change
    during the contact; each tick's isolation (Eq. 26-30) is one noisy
    measurement of that point, so the tracker keeps their running mean in the
    body's frame and reconstructs the force at it (Eq. 25). A different body
    replaces the tracked one only after winning ``switch_ticks`` ticks in a row
    (the misfits of a link and its parent can tie within the noise). The
    episode ends, and the mean restarts, when the detection (Eq. 22) clears.
    """

    def __init__(self, isolator: Isolator):
        self.isolator = isolator
        self._core = None       # the compiled tracker, on the isolator's compiled isolation
        if isolator._core is not None:
            self._core = numerics.native_module("flight._native").ContactTracker(
                isolator._core, isolator.cfg.switch_ticks)
        self.reset()

    def reset(self) -> None:
        self.body = "none"
        if self._core is not None:
            self._core.reset()
            return
        self._sum, self._count = np.zeros(3), 0
        self._challenger, self._wins = "none", 0

    def update(self, dyn: FlightDynamics, R_tb: np.ndarray, m_ext_c_hat: np.ndarray,
               tau_ext_star_hat: np.ndarray, detected: bool,
               f_ext_t_hat: np.ndarray | None = None) -> Isolation:
        if not detected:
            self.reset()
            return Isolation("none", np.zeros(3), np.zeros(3), {})
        if self._core is not None:
            iso = _isolation(*self._core.update(_compiled_model(dyn), R_tb, m_ext_c_hat,
                                                tau_ext_star_hat,
                                                self.isolator.force_input(f_ext_t_hat)))
            self.body = iso.body
            return iso
        iso = self.isolator.isolate(dyn, R_tb, m_ext_c_hat, tau_ext_star_hat, f_ext_t_hat)
        if iso.body == "none":
            self._challenger, self._wins = "none", 0
        elif iso.body == self.body or self.body == "none":
            self.body = iso.body
            self._sum, self._count = self._sum + iso.point_i, self._count + 1
            self._challenger, self._wins = "none", 0
        else:
            self._wins = self._wins + 1 if iso.body == self._challenger else 1
            self._challenger = iso.body
            if self._wins >= self.isolator.cfg.switch_ticks:
                self.body, self._sum, self._count = iso.body, iso.point_i.copy(), 1
                self._challenger, self._wins = "none", 0
        if self.body == "none":
            return iso
        point = self._sum / self._count
        f_b, _ = reconstruct_wrench(dyn, self.body, point, m_ext_c_hat, tau_ext_star_hat, R_tb,
                                    f_ext_t_hat, self.isolator.weights)
        return Isolation(self.body, point, R_tb @ f_b, iso.delta)
