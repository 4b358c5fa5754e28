"""The thrusters' part of the m_ext,c residual (the paper's Fig. 8).

The paper's observer takes the commanded base force f_b (``/actuators/base_wrench``,
the command held over the step) and no thruster torque (m_b = 0: the
allocation asks for none; ours does with ``observer.thrust: allocated``). What
the real thrusters do otherwise (PWM pulses, valve delay, dead-zone, rise and
fall) enters m_ext_c_hat as an external torque about C, in B axes (Eq. 11
inverted, ``flight.dynamics.decoupled_forces``); with ``pwm_model`` (ours, the
default) the observer integrates its model of that thrust, and this part is
what it removes::

    dm_c(t_j; k) = m_thr(t_j) - [p_bc(t_j)]^ (f_thr(t_j) - f_b(t_{k-1}))

with f_thr, m_thr the thrusters' force and torque about the base origin
(``/truth/thrusters`` through the plant's wrench map, ``config/actuators.yaml``)
and p_bc = R_tb^T (p_c - p_b) the robot's CoM from the base origin
(``/truth/com``, ``/truth/base_odom``). Its part of the residual is dm_c through
the observer's own filter (Eq. 21, discretised as in ``flight.observer``)::

    e_k = (dm_c(t_{k-1}; k) + dm_c(t_k; k)) / 2,   r_k = a r_{k-1} + (1 - a) e_k,
    a = exp(-K_m (t_k - t_{k-1})),   r = 0 at the first sample.

The thrust is sampled once a tick, so a pulse edge inside a tick is seen at
the next sample: the part is the residual's up to that sampling.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.rotations import quat_to_matrix
from tools.analysis.load import ObserverParams, Run, ThrusterGeometry


@dataclass
class ThrusterPart:
    """On the ticks where every input series has a sample (B axes)."""

    ns: np.ndarray          # int64 (n,) [ns]
    residual: np.ndarray    # (n, 3) [N m] m_ext_c_hat (/observer/residual_momentum)
    thrusters: np.ndarray   # (n, 3) [N m] its thrusters' part r_k (module docstring)
    f_thr: np.ndarray       # (n, 3) [N] the thrusters' actual force
    f_b: np.ndarray         # (n, 3) [N] the commanded base force of the same stamp


def _common(*stamps: np.ndarray) -> np.ndarray:
    out = stamps[0]
    for s in stamps[1:]:
        out = np.intersect1d(out, s)
    return out


def thruster_residual(run: Run, params: ObserverParams, geometry: ThrusterGeometry
                      ) -> ThrusterPart | None:
    """The module docstring's r_k next to m_ext_c_hat, or None without the input topics."""
    ns = _common(run.thrust.ns, run.f_b_cmd.ns, run.com.ns, run.base_q.ns, run.res_m.ns)
    if len(ns) < 2:
        return None

    def at(series):
        return series.v[np.searchsorted(series.ns, ns)]

    thrust, f_b, p_c, p_b, q = (at(s) for s in (run.thrust, run.f_b_cmd, run.com,
                                                 run.base_p, run.base_q))
    thrust = np.nan_to_num(thrust)            # a thruster missing from a message: no thrust
    f_thr, m_thr = thrust @ geometry.force_map.T, thrust @ geometry.torque_map.T
    p_bc = np.einsum("nji,nj->ni", np.array([quat_to_matrix(x / np.linalg.norm(x)) for x in q]),
                     p_c - p_b)              # R_tb^T (p_c - p_b)
    f_step = f_b[:-1]                        # the command held over (t_{k-1}, t_k]
    e = 0.5 * (m_thr[:-1] - np.cross(p_bc[:-1], f_thr[:-1] - f_step)
               + m_thr[1:] - np.cross(p_bc[1:], f_thr[1:] - f_step))
    a = np.exp(-params.K_m * np.diff(ns) * 1e-9)
    r = np.zeros((len(ns), 3))
    for k in range(1, len(ns)):
        r[k] = a[k - 1] * r[k - 1] + (1.0 - a[k - 1]) * e[k - 1]
    return ThrusterPart(ns, at(run.res_m), r, f_thr, f_b)
