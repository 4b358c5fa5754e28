"""``freeflyer calibrate-accel-bias``: the velocity KF's accelerometer-bias prior from a
commissioning run.

The KF (flight/velocity_kf.py, Eq. 75-76 with b_a in the state, ours) starts
from ``velocity_kf.accel_bias_prior`` with σ ``accel_bias_prior_sigma``
(config/estimators.yaml). A cold start (0, σ = rms(b_a,0) of Table 3) leaves
the bias unresolved for the first tens of seconds: the 3 Hz camera (Eq. 77)
cannot pin it faster, and the velocity estimate drifts by the bias error
between camera samples. A spacecraft calibrates its IMU before operations;
this command is that step. It runs a contact-free scenario (default
``config/scenarios/contact_free_long.yaml``, 30 s, the arm moving) in one
process (tools/loop.py: the flight stages' own code) with the KF started
cold, and takes the filter's b̂_a at the end::

    accel_bias_prior       = b̂_a(T)
    accel_bias_prior_sigma = max_i sqrt(P_bb,ii(T) + q_ba T)

where q_ba = σ_ba² (Table 3's random walk) and T the run's length: the true
bias of a run starts where the calibration run's started, so the σ adds the
walk over the calibration (the prior's age). They are printed beside the
current values; ``--write`` edits the two lines of the parameter file in
place (comments kept) and checks that the result loads.
"""
from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from sim_bridge.config import CONFIG_DIR, ConfigError, load_section
from sim_bridge.schema import load_sensors
from tools.calibrate import (CalibrationError, edit_entry, require_contact_free, write_edited,
                             yaml_list, yaml_number)

SECTION = "velocity_kf"


@dataclass(frozen=True)
class BiasCalibration:
    b_a_hat: np.ndarray     # [m/s²] the filter's estimate at the end of the run
    sigma: float            # [m/s²] the prior's σ (module docstring)
    filter_sigma: np.ndarray   # [m/s²] the filter's own σ per axis at the end
    duration: float         # [s] simulated


def cold_section(estimators: Path, sensors: Path) -> dict:
    """The ``velocity_kf`` section of ``estimators`` with a cold-start prior: 0, σ = rms(b_a,0)
    of ``sensors`` (Table 3)."""
    from flight.velocity_kf import cold_prior, load_velocity_kf
    section = asdict(cold_prior(load_velocity_kf(estimators), load_sensors(sensors)))
    section["accel_bias_prior"] = list(section["accel_bias_prior"])     # YAML has no tuples
    return section


def calibrate(scenario: Path, config_dir: Path = CONFIG_DIR) -> BiasCalibration:
    """Run ``scenario`` (contact-free) with the KF started cold; its b̂_a and σ at the end."""
    from tools.loop import document_loop
    sc = require_contact_free(scenario)
    doc = yaml.safe_load(Path(scenario).read_text())
    doc["/**/velocity_kf"] = {"ros__parameters": {SECTION: cold_section(
        config_dir / "estimators.yaml", config_dir / "sensors.yaml")}}
    with document_loop(doc, config_dir) as loop:
        loop.run()
    kf = loop.stages["velocity_kf"].kf
    if not kf.ready or not kf.with_bias:
        raise CalibrationError("the velocity KF did not start (no camera sample) or does not "
                               "estimate b_a (velocity_kf.estimate_accel_bias: false)")
    P_bb = kf.P_full[kf.i_b, kf.i_b]
    q_ba = load_sensors(config_dir / "sensors.yaml").accelerometer["sigma_bias"] ** 2
    sigma = math.sqrt(float(np.max(np.diag(P_bb))) + q_ba * sc.duration)
    return BiasCalibration(kf.accel_bias, sigma, np.sqrt(np.diag(P_bb)), sc.duration)


def format_table(cal: BiasCalibration, current: tuple[np.ndarray, float], config: Path) -> str:
    lines = [f"accelerometer bias after {cal.duration:g} s (velocity KF, cold start):",
             f"{'axis':<6} {'b_a_hat':>12} {'filter σ':>10} {'current prior':>14}"]
    for axis, b, s, c in zip("xyz", cal.b_a_hat, cal.filter_sigma, current[0]):
        lines.append(f"{axis:<6} {b:>12.3e} {s:>10.2e} {c:>14.3e}")
    lines.append(f"prior σ (filter σ and the walk over the run): {cal.sigma:.2e} "
                 f"(current {current[1]:.2e}, {config})")
    return "\n".join(lines)


def _significant(values, digits: int = 4) -> list[float]:
    """``values`` to ``digits`` significant digits (what the calibration resolves)."""
    return [float(f"{v:.{digits}g}") for v in values]


def main(args) -> int:
    """The ``freeflyer calibrate-accel-bias`` subcommand (argparse namespace from tools/cli.py)."""
    config = Path(args.config)
    try:
        print(f"[calibrate] running {args.scenario} (one process, KF cold)", file=sys.stderr,
              flush=True)
        cal = calibrate(Path(args.scenario), config.parent)
        section = load_section(config, SECTION)
        current = (np.asarray(section.vector("accel_bias_prior", 3)),
                   section.number("accel_bias_prior_sigma"))
    except (CalibrationError, ConfigError, OSError) as exc:
        print(f"freeflyer calibrate-accel-bias: {exc}", file=sys.stderr)
        return 2
    print(format_table(cal, current, config))
    if args.write:
        from flight.velocity_kf import load_velocity_kf
        try:
            text = edit_entry(config.read_text(), SECTION, "accel_bias_prior",
                              yaml_list(_significant(cal.b_a_hat)))
            text = edit_entry(text, SECTION, "accel_bias_prior_sigma",
                              yaml_number(_significant([cal.sigma])[0]))
            write_edited(config, text, load_velocity_kf)
        except (CalibrationError, OSError) as exc:
            print(f"freeflyer calibrate-accel-bias: {exc}", file=sys.stderr)
            return 2
        print(f"wrote the calibrated prior into {config}")
    return 0
