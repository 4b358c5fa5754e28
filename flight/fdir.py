"""Sensor-fault detection for the collision observer (ours, beyond the paper).

The momentum residuals of Eq. 20-22 cannot tell an external force from a
sensor that lies: a stuck or jumping encoder changes M*(q) and dT/dq, a frozen
gyro changes h_c, and either reads as a contact once it has lasted. What the
observer can check before it trusts a sample:

* **validity**: a sample with NaN/Inf (the sensors' "invalid measurement"
  marker, or a malformed message) is a fault of that input (nodes/observer.py);
* **encoder / joint-velocity consistency** (:class:`EncoderCheck`): over a
  window of ``encoder_window`` seconds, the encoder increment
  ``q_m(t) - q_m(t - W)`` must match the trapezoidal integral of the joint
  velocity sensor ``∫ qd_m dt`` within ``encoder_threshold`` [rad]. The noise
  of the difference is about sqrt(2) σ_q = 7e-5 rad (Table 3: σ_q = 5e-5 rad,
  σ_qd = 1e-4 rad/s adds 2e-6 over 0.1 s), so the default 2e-3 rad is about
  30 σ. A joint flagged once stays flagged ``hold_time`` seconds after its last
  inconsistent window.

What it can and cannot tell apart:

* a stuck encoder is seen once the joint has moved ``encoder_threshold``
  since it stuck (at 0.05 rad/s: 40 ms); while the joint is still, a stuck
  encoder reads the truth and is neither detectable nor harmful;
* a jump (an encoder bias appearing, a stuck encoder freeing) larger than the
  threshold is seen at once, for ``encoder_window`` seconds; a **constant bias
  afterwards is not detectable** (an offset encoder integrates consistently):
  the observer then runs on the biased angle (M*(q) off by the bias, no false
  contact for small biases, but the controller holds the wrong pose);
* the check cannot say which of the two sensors of a joint is wrong (encoder
  or joint velocity): the joint is flagged;
* it does not see torque-sensor faults (only their NaN marker): a biased
  torque sensor reads as an external joint torque, i.e. a contact.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from sim_bridge import numerics
from sim_bridge.config import Fields


@dataclass(frozen=True)
class SensorFaultConfig:
    encoder_window: float = 0.1      # [s] W of the consistency check
    encoder_threshold: float = 2e-3  # [rad] |Δq_m - ∫ qd_m dt| above this over W: inconsistent
    hold_time: float = 0.5           # [s] a fault stays flagged this long after its last sign

    @staticmethod
    def from_fields(f: Fields) -> "SensorFaultConfig":
        cfg = SensorFaultConfig(encoder_window=f.number("encoder_window", gt=0),
                                encoder_threshold=f.number("encoder_threshold", gt=0),
                                hold_time=f.number("hold_time", ge=0))
        f.done()
        return cfg


class EncoderCheck:
    """Encoder increments against the integrated joint-velocity sensor, per joint.

    With compiled numerics (``numerics_choice``, as FlightDynamics) each sample is
    one call of native/flight_fdir.cpp, which then holds the state below.
    """

    def __init__(self, cfg: SensorFaultConfig, n_joints: int, numerics_choice: str | None = None):
        self.cfg = cfg
        self.n = n_joints
        self._core = None       # the compiled check, if selected
        if numerics.use_native(numerics_choice):
            self._core = numerics.native_module("flight._native").EncoderCheck(
                cfg.encoder_window, cfg.encoder_threshold, cfg.hold_time, n_joints)
        self.reset()
        self._last_bad = np.full(n_joints, -np.inf)   # [s] last inconsistent sample per joint
        self._misfit = np.zeros(n_joints)             # [rad] |Δq - ∫qd| of the last full window
        self._peak = np.zeros(n_joints)               # [rad] largest misfit while flagged

    @property
    def last_bad(self) -> np.ndarray:
        """[s] last inconsistent sample per joint (-inf: none)."""
        return self._core.last_bad if self._core is not None else self._last_bad

    @property
    def misfit(self) -> np.ndarray:
        """[rad] |Δq - ∫qd| of the last full window, per joint."""
        return self._core.misfit if self._core is not None else self._misfit

    @property
    def peak(self) -> np.ndarray:
        """[rad] largest misfit while flagged, per joint (0 when not flagged)."""
        return self._core.peak if self._core is not None else self._peak

    def reset(self) -> None:
        """Forget the window (after a gap in the samples: NaN, a skipped tick)."""
        self._samples: deque = deque()   # (t, q, qd, cumulative ∫qd up to t)
        if self._core is not None:
            self._core.reset()

    def update(self, t: float, q_m: np.ndarray, qd_m: np.ndarray) -> np.ndarray:
        """Add a valid sample at time t [s]; returns the joints flagged now (bool, (n,))."""
        if self._core is not None:
            return self._core.update(t, q_m, qd_m)
        s = self._samples
        if s:
            t0, _, qd0, integral0 = s[-1]
            integral = integral0 + 0.5 * (qd0 + qd_m) * (t - t0)   # trapezoid
        else:
            integral = np.zeros(self.n)
        s.append((t, np.array(q_m, dtype=float), np.array(qd_m, dtype=float), integral))
        # The oldest sample at least W before t starts the window.
        while len(s) > 2 and s[1][0] <= t - self.cfg.encoder_window + 1e-9:
            s.popleft()
        t_a, q_a, _, integral_a = s[0]
        if t - t_a >= self.cfg.encoder_window - 1e-9:
            self._misfit = np.abs((q_m - q_a) - (integral - integral_a))
            self._last_bad[self._misfit > self.cfg.encoder_threshold] = t
        flagged = self.flagged(t)
        self._peak = np.where(flagged, np.maximum(self._peak, self._misfit), 0.0)
        return flagged

    def flagged(self, t: float) -> np.ndarray:
        """The joints flagged at time t [s]: inconsistent within the last hold_time."""
        if self._core is not None:
            return self._core.flagged(t)
        return t - self._last_bad <= self.cfg.hold_time + 1e-9
