"""tools/analysis/figures.py: the windows and the series the figures draw (synthetic bags of
tests/analysis_bag.py, no DDS).

The figures are drawn without saving and read back from matplotlib: each line's
data against the construction, each window against the contact episode.
"""
from __future__ import annotations

import numpy as np
import pytest

from analysis_bag import DT, EP_A, TICK, N, force_norms, residuals, thruster_part, write_bag
from tools.analysis import figures, load
from tools.analysis.metrics import compute_metrics

SHIFT = 400                        # the "late" bag: 400 contact-free ticks first, ...
LATE_TICKS = range(-SHIFT, 1000)   # ... first contact at 2.5 s, 7 s in all


def inputs(path, compare=None) -> figures.Inputs:
    params, geometry = load.observer_params(), load.thruster_geometry()
    run = load.load_run(path)
    other = load.load_run(compare) if compare is not None else None
    return figures.Inputs(run, compute_metrics(run, params, geometry), params, geometry, other)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("figures")
    return {"synthetic": write_bag(tmp / "synthetic"),
            "other": write_bag(tmp / "other", scenario="other_run", ticks=range(250)),
            "late": write_bag(tmp / "late", ticks=LATE_TICKS, shift=SHIFT)}


@pytest.fixture(scope="module")
def late(bags) -> figures.Inputs:
    return inputs(bags["late"])


@pytest.fixture
def drawn():
    """Draw figures, close them after the test."""
    made = []

    def draw(key, x):
        d = figures.draw(key, x)
        made.append(d)
        return d

    yield draw
    import matplotlib.pyplot as plt
    for d in made:
        if d is not None:
            plt.close(d.figure)


def _by_gid(fig) -> dict[str, object]:
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


# =================================================================== windows
def test_episode_window_holds_the_first_episode_and_its_margins(late):
    run = late.run
    start, end = (SHIFT + EP_A[0]) * DT, (SHIFT + EP_A[-1]) * DT          # 2.5 s, 2.995 s
    w = figures.episode_window([run], 0.5, 1.0)
    assert w == pytest.approx((start - 0.5, end + 1.0))
    assert w[0] <= start and end <= w[1]
    assert not (w[0] <= 0.5 <= w[1]) and not (w[0] <= 6.0 <= w[1])      # far from the contact
    assert figures.episode_window([run], 10.0, 10.0) == pytest.approx((0.0, run.end_s))
    assert run.end_s == pytest.approx((SHIFT + LATE_TICKS[-1]) * DT)


def test_episode_window_without_contact_is_none(bags):
    run = load.load_run(bags["synthetic"])
    run.contact.frames[:] = "none"
    assert figures.episode_window([run], 0.5, 1.0) is None


def test_window_margins():
    params = load.observer_params()                   # K_m = 20 1/s: 5/K_m = 0.25 s
    assert figures.margins("fig7b", params) == pytest.approx((0.5, 1.0))
    assert figures.margins("fig11", params) == (1.0, 2.0)
    assert figures.margins("fig6", params) == (0.1, 0.3)


@pytest.mark.parametrize("key", ["fig7b", "fig11"])
def test_fig7b_and_fig11_show_the_first_contact_episode(late, drawn, key):
    d = drawn(key, late)
    window = figures.episode_window([late.run], *figures.margins(key, late.params))
    start, end = (SHIFT + EP_A[0]) * DT, (SHIFT + EP_A[-1]) * DT
    grid = d.figure.axes                       # 4 x 2, row by row; joints 1-4 left, 5-7 right
    joint_axes = [grid[2 * row + col] for col in range(2) for row in range(4)][:7]
    assert not grid[7].get_lines()
    for ax in joint_axes:
        lo, hi = ax.get_xlim()
        assert (lo, hi) == pytest.approx(window)
        assert lo <= start and end <= hi
        assert hi < late.run.end_s - 1.0 and lo > 0.4                    # far times left out
        t, y = (np.asarray(a) for a in ax.get_lines()[0].get_data())
        inside = y[(t >= lo) & (t <= hi)]
        y_lo, y_hi = ax.get_ylim()
        assert y_lo <= inside.min() and inside.max() <= y_hi              # y fitted ...
        if key == "fig11" and np.ptp(inside) > 0:                        # ... to the window
            assert np.ptp(inside) >= 0.8 * (y_hi - y_lo)
    if key == "fig7b":
        for ax, eps in zip(joint_axes, late.params.threshold_tau):
            assert ax.get_ylim()[0] <= -eps and eps <= ax.get_ylim()[1]  # thresholds in view
    assert f"Window: {window[0]:.2f}-{window[1]:.2f} s, the first contact episode" in d.caption


# ==================================================================== Fig. 6
def test_fig6_draws_both_runs(bags, drawn):
    x = inputs(bags["synthetic"], compare=bags["other"])
    d = drawn("fig6", x)
    axes = d.figure.axes
    assert len(axes) == 2                                   # (a) first contact, (b) every one
    for ax in axes:
        mine, other = ax.get_lines()
        assert (mine.get_label(), other.get_label()) == ("synthetic", "other_run")
        np.testing.assert_allclose(mine.get_ydata(), force_norms(range(N)), atol=1e-12)
        np.testing.assert_allclose(other.get_ydata(), force_norms(range(250)), atol=1e-12)
        np.testing.assert_allclose(other.get_xdata(), np.arange(250) * DT, atol=1e-12)
        assert mine.get_zorder() > other.get_zorder()      # this run's contact drawn on top
    # (a): both runs' first episode is A, widened by 0.1 s before and 0.3 s after
    assert axes[0].get_xlim() == pytest.approx((EP_A[0] * DT - 0.1, EP_A[-1] * DT + 0.3))
    assert f"Both runs: this one and `{bags['other']}`" in d.caption


def test_fig6_alone_draws_one_run(bags, drawn):
    d = drawn("fig6", inputs(bags["synthetic"]))
    assert [len(ax.get_lines()) for ax in d.figure.axes] == [1, 1]
    assert "One run (no --compare)" in d.caption


# ==================================================================== Fig. 8
@pytest.mark.parametrize("which, window", [("synthetic", (0.0, EP_A[0] * DT - DT)),
                                           ("late", ((SHIFT + EP_A[0]) * DT - DT - 2.0,
                                                     (SHIFT + EP_A[0]) * DT - DT))])
def test_fig8_draws_the_residual_its_thrusters_part_and_the_thrust(bags, drawn, which, window):
    """The series the caption names, in the 40 PWM periods (2 s) before the first contact."""
    shift = SHIFT if which == "late" else 0
    x = inputs(bags[which])
    d = drawn("fig8", x)
    ticks = LATE_TICKS if which == "late" else range(N)
    f_thr, r, f_b = thruster_part(ticks)
    m = np.array([residuals(k)[0] for k in ticks])
    lines = _by_gid(d.figure)
    assert set(lines) == {f"{s}.{i}" for s in ("f_thr", "f_b", "m_ext_c", "thrusters")
                          for i in range(3)}
    for i in range(3):
        for gid, expected in ((f"f_thr.{i}", f_thr[:, i]), (f"f_b.{i}", f_b[:, i]),
                              (f"m_ext_c.{i}", m[:, i]), (f"thrusters.{i}", r[:, i])):
            np.testing.assert_allclose(lines[gid].get_ydata(), expected, rtol=0, atol=1e-12,
                                       err_msg=gid)
            np.testing.assert_allclose(lines[gid].get_xdata(),
                                       (np.array(ticks) + shift) * TICK * 1e-9, atol=1e-12)
    for ax in d.figure.axes:
        assert ax.get_xlim() == pytest.approx(window)
    for topic in ("/truth/thrusters", "/actuators/base_wrench", "/observer/residual_momentum"):
        assert topic in d.caption
    assert "40 PWM periods before the first contact" in d.caption
