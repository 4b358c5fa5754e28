"""Actuator allocation (Sect. V.E): base force to the thrusters, base torque to the VSCMGs.

* Thrusters: the base force f_b (in base) is split over the thrusters by
  non-negative least squares on their wrench map, asking for f_b and zero
  torque about the base CoM, so any thruster layout in ``config/actuators.yaml``
  works; forces beyond f_max are scaled down together (direction kept). Each
  thrust is then pulse-width modulated: valve on-time t_on = T_pwm f / f_max
  in the coming 50 ms period (rise, fall, delay and dead-zone are left to the
  plant, as on the real valves).
* VSCMGs: the steering law Eq. 67-71 with the gimbal-acceleration term
  neglected, inverted by a weighted singularity-robust pseudo-inverse
  (Nakamura & Hanafusa; Schaub's VSCMG weighting)::

      [gamma_dot; omega_w_dot] = -G# (m_b + [omega_b]^ U_s I_ws omega_w)        (Eq. 67)
      G# = Wt G^T (G Wt G^T + lambda E)^-1,  lambda = lambda_0 exp(-mu det(G Wt G^T))

  with Wt = diag(w_gimbal E_k, w_wheel E_k).

:meth:`Allocator.allocate` runs compiled (native/flight_allocation.cpp, the NNLS
ported from scipy's) when its :class:`FlightDynamics` is; the Python code below
is the reference.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flight.dynamics import FlightDynamics
from sim_bridge import numerics
from sim_bridge.config import CONFIG_DIR, Fields, load_section
from sim_bridge.rotations import skew
from sim_bridge.schema import ActuatorsConfig, ThrusterConfig, VscmgConfig


@dataclass(frozen=True)
class SteeringConfig:
    """Singularity-robust steering parameters (all ours; the paper cites [37])."""

    sr_lambda0: float     # damping added to G Wt G^T at a singularity (its units)
    sr_mu: float          # decay rate of that damping with det(G Wt G^T)
    gimbal_weight: float  # Wt entries for the gimbal rates
    wheel_weight: float   # Wt entries for the wheel accelerations

    @staticmethod
    def from_fields(f: Fields) -> "SteeringConfig":
        cfg = SteeringConfig(sr_lambda0=f.number("sr_lambda0", ge=0),
                             sr_mu=f.number("sr_mu", ge=0),
                             gimbal_weight=f.number("gimbal_weight", gt=0),
                             wheel_weight=f.number("wheel_weight", gt=0))
        f.done()
        return cfg

    @staticmethod
    def from_allocator(allocator: Fields) -> "SteeringConfig":
        """From the ``allocator`` section, whose only field is ``steering``."""
        cfg = SteeringConfig.from_fields(allocator.sub("steering"))
        allocator.done()
        return cfg


class ThrusterAllocator:
    """f_b [N, base] -> valve on-times [s] for one PWM period.

    Pulses shorter than the valves' dead-zone (``min_on_time``) would never fire
    and leave a dead band on the CoM error; the on-time they ask for is carried
    over to the next periods instead (first-order error feedback, as in
    pulse-width pulse-frequency modulators), so the mean impulse still follows
    the request. The carry is kept per thruster and dropped when the request
    for that thruster stops.
    """

    def __init__(self, cfg: ThrusterConfig):
        self.cfg = cfg
        torque_map = np.cross(cfg.positions, cfg.directions).T     # about the base CoM
        self.A = np.vstack([cfg.directions.T, torque_map])          # (6, n) wrench per newton
        self.carry = np.zeros(len(cfg.names))                       # [s] on-time not yet fired

    def forces(self, f_b: np.ndarray) -> np.ndarray:
        """Non-negative thrusts [N] giving f_b with zero torque, scaled into [0, f_max]."""
        from scipy.optimize import nnls   # (here: the compiled allocator has its own)
        u, _ = nnls(self.A, np.concatenate([f_b, np.zeros(3)]))
        peak = u.max(initial=0.0)
        if peak > self.cfg.f_max:
            u *= self.cfg.f_max / peak
        return u

    def on_times(self, f_b: np.ndarray) -> np.ndarray:
        """PWM on-times [s] of one period: mean thrust equals the allocated force (see class)."""
        return self.modulate(self.forces(f_b))

    def modulate(self, forces: np.ndarray) -> np.ndarray:
        """On-times for the thrusts ``forces`` [N] with the dead-zone carry; call once per period."""
        wanted = forces / self.cfg.f_max * self.cfg.pwm_period
        self.carry[wanted <= 0.0] = 0.0
        total = wanted + self.carry
        fire = total >= self.cfg.min_on_time
        on = np.where(fire, np.minimum(total, self.cfg.pwm_period), 0.0)
        self.carry = np.where(fire, 0.0, total)
        return on


class VscmgSteering:
    """Eq. 67-71: base torque m_b [N m, base] -> gimbal rates and wheel accelerations."""

    def __init__(self, vs: VscmgConfig, cfg: SteeringConfig):
        self.vs, self.cfg = vs, cfg
        self.U_s0, self.U_t0, self.U_g = (u.T for u in vs.axes())   # (3, k) columns
        self.I_ws = vs.I_w[0]
        self.I_cs, self.I_ct, self.I_cg = vs.I_c
        k = vs.count
        self.Wt = np.diag(np.concatenate([np.full(k, cfg.gimbal_weight),
                                          np.full(k, cfg.wheel_weight)]))

    def axes(self, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spin and transverse axes U_s, U_t (3, k) at gimbal angles gamma."""
        c, s = np.cos(gamma), np.sin(gamma)
        return c * self.U_s0 + s * self.U_t0, -s * self.U_s0 + c * self.U_t0

    def G(self, omega_b: np.ndarray, gamma: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        """G = [C D] of Eq. 68-71."""
        U_s, U_t = self.axes(gamma)
        dI = self.I_cs - self.I_ct
        W = U_t * (dI * (U_s.T @ omega_b)) + U_s * (dI * (U_t.T @ omega_b))      # Eq. 71
        C = W + U_t * (self.I_ws * omega_w) + skew(omega_b) @ self.U_g * self.I_cg  # Eq. 69
        D = U_s * self.I_ws                                                       # Eq. 70
        return np.hstack([C, D])                                                  # Eq. 68

    def commands(self, m_b: np.ndarray, omega_b: np.ndarray, gamma: np.ndarray,
                 omega_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gamma_dot, omega_w_dot) commands for the torque m_b, Eq. 67, saturated."""
        G = self.G(omega_b, gamma, omega_w)
        U_s, _ = self.axes(gamma)
        GW = G @ self.Wt
        GWG = GW @ G.T
        lam = self.cfg.sr_lambda0 * np.exp(-self.cfg.sr_mu * np.linalg.det(GWG))
        rhs = m_b + skew(omega_b) @ U_s @ (self.I_ws * omega_w)
        x = -GW.T @ np.linalg.solve(GWG + lam * np.eye(3), rhs)
        k = self.vs.count
        return (np.clip(x[:k], -self.vs.max_gimbal_rate, self.vs.max_gimbal_rate),
                np.clip(x[k:], -self.vs.max_wheel_acceleration, self.vs.max_wheel_acceleration))

    def torque(self, gamma_dot: np.ndarray, omega_w_dot: np.ndarray, omega_b: np.ndarray,
               gamma: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        """Eq. 66 without the gimbal-acceleration term: the m_b these commands produce."""
        G = self.G(omega_b, gamma, omega_w)
        U_s, _ = self.axes(gamma)
        return -G @ np.concatenate([gamma_dot, omega_w_dot]) - skew(omega_b) @ U_s @ (
            self.I_ws * omega_w)


@dataclass
class ActuatorCommands:
    thruster_on_times: np.ndarray   # [s] for the PWM period starting at this tick
    gimbal_rates: np.ndarray        # [rad/s]
    wheel_accelerations: np.ndarray  # [rad/s^2]
    joint_torques: np.ndarray       # [N m]
    f_b: np.ndarray                 # [N] base force the thrusters are asked for (after saturation)
    m_b: np.ndarray                 # [N m] base torque asked of the VSCMGs


class Allocator:
    """Decoupled control inputs -> actuator commands: Eq. 11, thruster PWM, Eq. 67."""

    def __init__(self, actuators: ActuatorsConfig, steering: SteeringConfig,
                 dyn: FlightDynamics):
        self.thrusters = ThrusterAllocator(actuators.thrusters)
        self.steering = VscmgSteering(actuators.vscmg, steering)
        self.dyn = dyn
        self._held_on_times = np.zeros(len(actuators.thrusters.names))
        self._core = None       # the compiled allocation, if the dynamics are compiled
        if dyn.compiled is not None:
            self._core = numerics.native_module("flight._native").AllocatorCore(
                dyn.compiled, thrusters=self.thrusters, steering=self.steering)

    def allocate(self, R_tb: np.ndarray, f_t: np.ndarray, m_star: np.ndarray,
                 omega_b: np.ndarray, gamma: np.ndarray, omega_w: np.ndarray,
                 period_start: bool = True) -> ActuatorCommands:
        """``dyn`` must be updated at this tick's joint angles (Eq. 11 uses p_bc, J_v_bar).

        ``period_start``: this tick starts a PWM period, the only ticks whose on-times
        the plant latches; in between the period's on-times are repeated.
        """
        if self._core is not None:      # the thrusters' carry and held on-times change in place
            return ActuatorCommands(*self._core.allocate(
                R_tb, f_t, m_star, omega_b, gamma, omega_w, period_start, self.thrusters.carry,
                self._held_on_times))
        f_b, m_b, tau = self.dyn.forces_from_decoupled(R_tb, f_t, m_star[:3], m_star[3:])
        forces = self.thrusters.forces(f_b)
        f_b_alloc = self.thrusters.A[:3] @ forces
        # The thrust actually asked for may be saturated: keep Eq. 11's compensation honest
        # by recomputing the torque and joint terms with the allocated base force.
        if not np.allclose(f_b_alloc, f_b):
            m_b = m_star[:3] + np.cross(self.dyn.p_bc_b, f_b_alloc)
            tau = m_star[3:] + self.dyn.J_v_bar.T @ f_b_alloc
        g_dot, w_dot = self.steering.commands(m_b, omega_b, gamma, omega_w)
        on_times = self.thrusters.modulate(forces) if period_start else self._held_on_times
        self._held_on_times = on_times
        return ActuatorCommands(on_times, g_dot, w_dot, tau, f_b_alloc, m_b)


def load_steering(path=CONFIG_DIR / "allocator.yaml") -> SteeringConfig:
    return SteeringConfig.from_allocator(load_section(path, "allocator"))
