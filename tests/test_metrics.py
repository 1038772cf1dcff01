"""odd_gym.tasks.metrics on synthetic logs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odd_gym.tasks import metrics
from odd_gym.tasks.scenarios import SCENARIOS, Gate, Scenario

DT = 0.005
R_OHM, KE = 0.2, 0.4


def perfect_log(s: Scenario, origin=(0.3, -0.2), yaw0=0.4) -> dict:
    """What a perfect tracker would log on ``s``."""
    ref = s.reference(DT, origin=origin, yaw0=yaw0)
    n = len(ref.t)
    z = np.zeros((n, 1))
    return {
        "t": ref.t, "command": ref.command, "velocity": ref.command.copy(), "d": ref.d, "pitch": np.zeros(n),
        "B": np.hstack([ref.B, z]), "L": np.hstack([ref.L, z]), "R": np.hstack([ref.R, z]),
        "current": np.zeros((n, 4)), "wheel_speed": np.zeros((n, 4)), "fell": np.array(False),
        "end_stop": np.array(False),
    }


def evaluate(log, s):
    return metrics.evaluate(log, s, DT, R_OHM, KE)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_perfect_tracker_scores_zero(name):
    s = SCENARIOS[name]
    m = evaluate(perfect_log(s), s)
    for k in ("rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot", "rmse_d", "path_err_mean", "path_err_max",
              "end_err", "pitch_rms", "peak_current", "energy"):
        assert m[k] == pytest.approx(0.0, abs=1e-9), k
    assert m["heading_err_end"] == pytest.approx(0.0, abs=1e-7)
    assert m["completed"] and m["success"] and not m["fell"]
    if s.closes:
        assert m["closure_err"] == pytest.approx(0.0, abs=1e-9)
    else:
        assert math.isnan(m["closure_err"])
    if s.gates:
        assert m["gate_clearance"] == pytest.approx(min(g.half_width for g in s.gates))


def test_constant_offsets():
    s = SCENARIOS["a_square"]
    log = perfect_log(s)
    log["velocity"] = log["velocity"] + np.array([0.1, -0.05, 0.2, 0.0])
    log["d"] = log["d"] + 0.01
    log["B"] = log["B"] + np.array([0.03, 0.04, 0.0])
    log["pitch"] = np.full(len(log["t"]), -0.02)
    m = evaluate(log, s)
    assert m["rmse_xdot"] == pytest.approx(0.1) and m["rmse_ydot"] == pytest.approx(0.05)
    assert m["rmse_phidot"] == pytest.approx(0.2) and m["rmse_ddot"] == pytest.approx(0.0)
    # the reference starts at the measured start, so a constant offset of B and d is no error
    assert m["rmse_d"] == pytest.approx(0.0, abs=1e-12) and m["path_err_max"] == pytest.approx(0.0, abs=1e-12)
    assert m["pitch_rms"] == pytest.approx(0.02)


def test_path_error_and_closure():
    s = SCENARIOS["c_circle_x"]
    log = perfect_log(s)
    log["B"] = log["B"].copy()
    log["B"][1:, 0] += 0.05  # offset after the start
    m = evaluate(log, s)
    n = len(log["t"])
    assert m["path_err_max"] == pytest.approx(0.05)
    assert m["path_err_mean"] == pytest.approx(0.05 * (n - 1) / n)
    assert m["closure_err"] == pytest.approx(0.05)
    assert m["end_err"] == pytest.approx(0.05)


def test_rmse_helpers():
    assert metrics.rmse(np.array([3.0, -3.0]), 0.0, axis=None) == pytest.approx(3.0)
    assert np.allclose(metrics.velocity_rmse(np.ones((5, 4)), np.zeros((5, 4))), 1.0)
    assert np.allclose(metrics.d_reference(0.3, np.array([0, 0.1, 0.1, -0.1]), 0.5), [0.3, 0.35, 0.4, 0.35])
    assert metrics.path_error(np.zeros((3, 3)), np.array([[3.0, 4.0]] * 3)) == (5.0, 5.0)


def test_energy():
    n = 101
    cur = np.full((n, 4), 2.0)
    w = np.full((n, 4), 10.0)
    # per motor (R i + K_e w) i = (0.4 + 4) 2 = 8.8 W, four motors, n steps of DT
    assert metrics.energy(cur, w, DT, R_OHM, KE) == pytest.approx(4 * 8.8 * n * DT)
    # braking: (-0.4 + 4)(-2) = -7.2 W per motor: clamped at 0, or counted
    assert metrics.energy(-cur, w, DT, R_OHM, KE) == 0.0
    assert metrics.energy(-cur, w, DT, R_OHM, KE, count_regen=True) == pytest.approx(-4 * 7.2 * n * DT)
    # regeneration of one motor feeds the others on the bus before the clamp
    mixed = np.array([[2.0, 2.0, -2.0, -2.0]])
    p = metrics.electrical_power(mixed, np.full((1, 4), 10.0), R_OHM, KE)
    assert p[0] == pytest.approx(2 * 8.8 - 2 * 7.2)


def test_wilson_known_values():
    lo, hi = metrics.wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert metrics.wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert metrics.wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert metrics.wilson_interval(20, 20) == pytest.approx((0.8389, 1.0), abs=1e-4)
    assert metrics.wilson_interval(0, 0) == (0.0, 1.0)
    s = metrics.success_summary([True] * 18 + [False] * 2)
    assert s["n"] == 20 and s["successes"] == 18 and s["rate"] == pytest.approx(0.9)
    assert s["ci_lo"] == pytest.approx(0.6990, abs=1e-4) and s["ci_hi"] == pytest.approx(0.9721, abs=1e-4)


def test_fall_is_a_failure():
    s = SCENARIOS["a_square"]
    log = perfect_log(s)
    k = 500
    log = {key: (v[: k + 1] if np.ndim(v) else v) for key, v in log.items()}
    log["fell"] = np.array(True)
    m = evaluate(log, s)
    assert m["fell"] and not m["completed"] and not m["success"]
    assert math.isnan(m["closure_err"]) and m["t_end"] == pytest.approx(k * DT)


def test_short_run_without_fall_is_not_complete():
    s = SCENARIOS["stand"]
    log = {key: (v[:100] if np.ndim(v) else v) for key, v in perfect_log(s).items()}
    m = evaluate(log, s)
    assert not m["completed"] and not m["success"]


def test_gate_clearance():
    s = Scenario(name="g", title="g", paper="", segments=((2.0, (0.0, 0.3, 0.0, 0.0)),),
                 gates=(Gate(t0=0.5, t1=1.5, axis="x", half_width=0.06),))
    log = perfect_log(s, origin=(0.0, 0.0), yaw0=0.0)
    # drift before the gate does not count, sway inside it does
    log["B"] = log["B"].copy()
    log["B"][:, 0] += np.where(log["t"] < 0.5, 0.5, 0.5 + 0.02 * np.sin(log["t"] * 10))
    m = evaluate(log, s)
    assert m["gate_clearance"] == pytest.approx(0.06 - 0.02 * (1 + abs(np.sin(5))), abs=2e-3)
    log["L"] = log["L"].copy()
    log["L"][200:, 0] += 0.1
    m = evaluate(log, s)
    assert m["gate_clearance"] < 0 and not m["success"] and m["completed"]


def test_settled_mask_and_windows():
    t = np.arange(0, 4.001, 0.5)
    c = np.zeros((len(t), 4))
    c[3:, 0] = 1.0  # change during step 3, at t = 1.0
    mask = metrics.settled_mask(c, t, (0,), after=1.0)
    assert mask.tolist() == [False, False, True, False, True, True, True, True, True]
    log = {"t": t, "command": c, "velocity": c + 0.1}
    assert metrics.windowed_rmse(log, 0, mask) == pytest.approx(0.1)
    assert math.isnan(metrics.windowed_rmse(log, 0, np.zeros(len(t), bool)))


def test_heading_and_wrap():
    L = np.array([[0.0, 0.5, 0.0], [-0.5, 0.0, 0.0]])
    R = np.array([[0.0, -0.5, 0.0], [0.5, 0.0, 0.0]])
    assert np.allclose(metrics.heading_from_groups(L, R), [0.0, math.pi / 2])
    assert metrics.wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_paired_difference():
    a = np.array([1.0, 2.0, 3.0, np.nan])
    b = np.array([1.5, 2.5, 3.5, 9.0])
    d = metrics.paired_difference(a, b)
    assert d["n"] == 3 and d["mean"] == pytest.approx(0.5) and d["lo"] == pytest.approx(0.5)
