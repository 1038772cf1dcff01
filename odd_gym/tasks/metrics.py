"""Metrics of a logged benchmark run. Pure numpy functions on a :class:`RunLog`-like mapping.

A log (see :func:`odd_gym.tasks.episode.run_episode`) holds, on the policy-step grid ``t_k = k dt`` (k = 0..n, row 0
is the state after reset): ``t``, ``command`` (n+1, 4; row k is the command held during step k), ``velocity`` (n+1, 4:
true [xdot_B, ydot_B, phidot_B, ddot]), ``d``, ``pitch``, ``B``/``L``/``R`` (n+1, 3 world positions),
``current`` and ``wheel_speed`` (n+1, 4), and the flags ``fell`` and ``end_stop``. A run that terminated early is
shorter than its scenario; metrics are then taken over the part that ran (``completed`` is False).

Definitions (``docs/benchmark.md`` has the same text):

* ``rmse_<component>`` -- root mean square of (true - commanded) over steps 1..n, for each of xdot_B, ydot_B,
  phidot_B and ddot; ``rmse_d`` -- of d against ``d_ref(t) = d(0) + int ddot_cmd dt``.
* ``path_err_mean`` / ``path_err_max`` -- distance in the world xy plane between B and its reference at the same
  time; the reference starts at B's measured start position and heading.
* ``closure_err`` -- |B(end) - B(start)| in xy, for a scenario whose reference closes and a run that completed;
  NaN otherwise. ``end_err`` -- |B(end) - B_ref(end)|.
* ``heading_err_end`` -- heading at the end minus the reference heading (deg, wrapped), the heading taken from
  the L -> R axis.
* ``pitch_rms`` (rad), ``peak_current`` (max |i| over the four motors, A), ``mean_current`` (mean |i| over the
  four motors and steps 1..n, A), ``high_current_share`` (the share of steps 1..n in which some motor draws
  >= :data:`HIGH_CURRENT` A).
* ``energy`` -- J drawn from the battery: ``int max(0, sum_i (R i_i + K_e w_i) i_i) dt`` with R the phase
  resistance, K_e the back-EMF constant, i the torque current and w the wheel speed relative to its group (what
  the motor turns): the DC-equivalent motor model of :class:`odd_gym.actuators.MotorModel`. Regeneration by one
  motor feeds the others on the shared bus; a net negative bus power is clamped at 0 (not credited).
  ``energy_net`` counts it (the battery absorbs it). Rectangle rule at the policy rate.
* ``fell`` / ``end_stop`` -- the episode ended by a fall / by a slide reaching its end stop; ``success`` -- it
  completed (neither) and cleared every gate of the scenario.
* ``gate_clearance`` -- for scenarios with gates: the smallest (half-width - sway) over gates and over B, L, R (m);
  negative means the robot would have touched the obstacle.
* Success rates come with the Wilson score interval (:func:`wilson_interval`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from odd_gym.tasks.scenarios import Gate, Scenario

COMPONENTS = ("xdot", "ydot", "phidot", "ddot")
#: A: the current above which a wheel counts as "high" in ``high_current_share`` (half the C620's 20 A limit).
HIGH_CURRENT = 10.0


def rmse(x: np.ndarray, ref: np.ndarray | float = 0.0, axis: int | None = 0) -> np.ndarray | float:
    """Root mean square of ``x - ref`` along ``axis`` (NaN for no samples)."""
    e = np.asarray(x, dtype=float) - np.asarray(ref, dtype=float)
    if e.size == 0:
        return float("nan") if axis is None or e.ndim <= 1 else np.full(e.shape[1 - axis], np.nan)
    return np.sqrt(np.mean(e * e, axis=axis))


def velocity_rmse(velocity: np.ndarray, command: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(4,) RMSE of each body-velocity component against its command over the rows where ``mask`` holds."""
    v, c = np.asarray(velocity, dtype=float), np.asarray(command, dtype=float)
    if mask is not None:
        v, c = v[mask], c[mask]
    return np.asarray(rmse(v, c, axis=0), dtype=float).reshape(4)


def d_reference(d0: float, ddot_cmd: np.ndarray, dt: float) -> np.ndarray:
    """(n+1,) d_ref(t_k) = d0 + sum_{j<=k} ddot_cmd[j] dt, with ``ddot_cmd`` on the log's grid (row 0 unused)."""
    c = np.asarray(ddot_cmd, dtype=float)
    return d0 + np.concatenate([[0.0], np.cumsum(c[1:] * dt)])


def path_error(pos: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(mean, max) xy distance (m) between positions and their reference at the same times."""
    p, r = np.asarray(pos, dtype=float)[:, :2], np.asarray(ref, dtype=float)[: len(pos), :2]
    if len(p) == 0:
        return float("nan"), float("nan")
    e = np.linalg.norm(p - r, axis=1)
    return float(np.mean(e)), float(np.max(e))


def closure_error(pos: np.ndarray) -> float:
    """m: xy distance between the last and the first position."""
    p = np.asarray(pos, dtype=float)
    return float(np.linalg.norm(p[-1, :2] - p[0, :2]))


def heading_from_groups(L: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Heading (rad) of B from the world positions of L and R: B_y points from R to L."""
    v = np.asarray(L, dtype=float)[:, :2] - np.asarray(R, dtype=float)[:, :2]
    return np.arctan2(v[:, 1], v[:, 0]) - 0.5 * math.pi


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def electrical_power(current: np.ndarray, wheel_speed: np.ndarray, resistance: float, back_emf: float) -> np.ndarray:
    """(n,) bus power (W): sum over motors of (R i + K_e w) i."""
    i, w = np.asarray(current, dtype=float), np.asarray(wheel_speed, dtype=float)
    return np.sum((resistance * i + back_emf * w) * i, axis=-1)


def energy(current: np.ndarray, wheel_speed: np.ndarray, dt: float, resistance: float, back_emf: float,
           count_regen: bool = False) -> float:
    """J: time integral of the bus power (rectangle rule); net negative power clamped at 0 unless count_regen."""
    p = electrical_power(current, wheel_speed, resistance, back_emf)
    if not count_regen:
        p = np.maximum(p, 0.0)
    return float(np.sum(p) * dt)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (default 95 %) of a binomial proportion; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def gate_clearance(log: Mapping[str, Any], ref_B: np.ndarray, ref_L: np.ndarray, ref_R: np.ndarray,
                   gates: tuple[Gate, ...] | list[Gate]) -> float:
    """m: min over gates and over B, L, R of (half_width - max |sway|), the sway being the motion along the gate's
    axis relative to the reference, both counted from the gate's start time. NaN without gates; -inf when the
    run ended before a gate closed."""
    if not gates:
        return float("nan")
    t = np.asarray(log["t"], dtype=float)
    out = math.inf
    for g in gates:
        k0 = int(np.searchsorted(t, g.t0 - 1e-9))
        k1 = int(np.searchsorted(t, g.t1 + 1e-9))
        if k1 > len(t) or k0 >= len(t) or t[-1] < g.t1 - 1e-9:
            return -math.inf
        ax = 0 if g.axis == "x" else 1
        for key, ref in (("B", ref_B), ("L", ref_L), ("R", ref_R)):
            p = np.asarray(log[key], dtype=float)[k0:k1, ax]
            r = np.asarray(ref, dtype=float)[k0:k1, ax]
            sway = np.max(np.abs((p - p[0]) - (r - r[0])))
            out = min(out, g.half_width - float(sway))
    return out


def evaluate(log: Mapping[str, Any], scenario: Scenario, dt: float, resistance: float, back_emf: float) -> dict:
    """All per-run metrics of ``log`` (a run of ``scenario`` at policy period ``dt``) as a flat dict."""
    t = np.asarray(log["t"], dtype=float)
    n_full = int(sum(scenario.step_counts(dt)))
    n = len(t) - 1
    completed = (n >= n_full) and not bool(log["fell"]) and not bool(log["end_stop"])
    B, L, R = (np.asarray(log[k], dtype=float) for k in ("B", "L", "R"))
    yaw = heading_from_groups(L, R)
    d = np.asarray(log["d"], dtype=float)
    ref = scenario.reference(dt, origin=(B[0, 0], B[0, 1]), yaw0=float(yaw[0]), d0=float(d[0]))
    vel = np.asarray(log["velocity"], dtype=float)
    cmd = np.asarray(log["command"], dtype=float)
    out: dict[str, Any] = {}
    r = velocity_rmse(vel[1:], cmd[1:])
    for name, v in zip(COMPONENTS, r, strict=True):
        out[f"rmse_{name}"] = float(v)
    out["rmse_d"] = float(rmse(d[1:], ref.d[1 : n + 1], axis=None))
    out["path_err_mean"], out["path_err_max"] = path_error(B, ref.B)
    out["end_err"] = float(np.linalg.norm(B[-1, :2] - ref.B[n]))
    out["closure_err"] = closure_error(B) if (scenario.closes and completed) else float("nan")
    out["heading_err_end"] = float(np.degrees(wrap_angle(yaw[-1] - ref.yaw[n])))
    out["pitch_rms"] = float(rmse(log["pitch"], 0.0, axis=None))
    cur = np.asarray(log["current"], dtype=float)
    ws = np.asarray(log["wheel_speed"], dtype=float)
    out["peak_current"] = float(np.max(np.abs(cur))) if cur.size else float("nan")
    out["mean_current"] = float(np.mean(np.abs(cur[1:]))) if len(cur) > 1 else float("nan")
    out["high_current_share"] = (float(np.mean(np.max(np.abs(cur[1:]), axis=1) >= HIGH_CURRENT))
                                 if len(cur) > 1 else float("nan"))
    out["energy"] = energy(cur[1:], ws[1:], dt, resistance, back_emf)
    out["energy_net"] = energy(cur[1:], ws[1:], dt, resistance, back_emf, count_regen=True)
    out["fell"] = bool(log["fell"])
    out["end_stop"] = bool(log["end_stop"])
    out["completed"] = bool(completed)
    out["t_end"] = float(t[-1])
    gc = gate_clearance(log, ref.B, ref.L, ref.R, scenario.gates)
    out["gate_clearance"] = gc
    out["success"] = bool(completed and (not scenario.gates or gc >= 0.0))
    out.update(window_metrics(log))
    return out


def window_metrics(log: Mapping[str, Any], after: float = 1.0) -> dict[str, float]:
    """RMSE of xdot_B, ydot_B and phidot_B in windows, transients (``after`` s past a command change) excluded:

    * ``rmse_<c>_dchange`` -- while a spacing rate is commanded (d changing);
    * ``rmse_<c>_dsteady`` -- while the robot is commanded to move with d held (after the first d change, where
      there is such a window: the robot is up to speed);
    * ``rmse_xdot_ylegs`` -- xdot_B (commanded 0) while only ydot_B is commanded (the square's B_y legs).
    """
    t = np.asarray(log["t"], dtype=float)
    c = np.asarray(log["command"], dtype=float)
    rows = np.arange(len(t)) >= 1
    moving = np.any(c[:, :3] != 0, axis=1)
    change = rows & (c[:, 3] != 0) & settled_mask(c, t, (0, 1, 2), after)
    steady = rows & (c[:, 3] == 0) & moving & settled_mask(c, t, (0, 1, 2, 3), after)
    # Compare with the motion after the first d change where there is some (the robot is up to speed then).
    first = np.flatnonzero(change)
    if first.size and np.any(steady & (t >= t[first[0]])):
        steady &= t >= t[first[0]]
    ylegs = rows & (c[:, 0] == 0) & (c[:, 1] != 0) & (c[:, 2] == 0) & settled_mask(c, t, (0, 1, 2), after)
    out = {}
    for i, name in enumerate(COMPONENTS[:3]):
        out[f"rmse_{name}_dchange"] = windowed_rmse(log, i, change)
        out[f"rmse_{name}_dsteady"] = windowed_rmse(log, i, steady)
    out["rmse_xdot_ylegs"] = windowed_rmse(log, 0, ylegs)
    return out


def windowed_rmse(log: Mapping[str, Any], component: int, mask: np.ndarray) -> float:
    """RMSE of one body-velocity component (0..3) against its command over the rows of ``mask``."""
    v = np.asarray(log["velocity"], dtype=float)[:, component]
    c = np.asarray(log["command"], dtype=float)[:, component]
    m = np.asarray(mask, dtype=bool)[: len(v)]
    return float(rmse(v[m], c[m], axis=None)) if m.any() else float("nan")


def settled_mask(command: np.ndarray, t: np.ndarray, components: tuple[int, ...], after: float = 1.0) -> np.ndarray:
    """Rows at least ``after`` s past the last change of the given command components (transients excluded)."""
    c = np.asarray(command, dtype=float)[:, list(components)]
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, dtype=bool)
    # Row k changed when c[k] != c[k-1]; the change happened at t[k-1] (the start of step k).
    changed = np.concatenate([[True], np.any(c[1:] != c[:-1], axis=1)])
    start = np.concatenate([[t[0]], t[:-1]])
    last_change = np.maximum.accumulate(np.where(changed, start, -np.inf))
    return (t - last_change) >= after


def success_summary(successes: list[bool] | np.ndarray) -> dict[str, float]:
    """{"n", "successes", "rate", "ci_lo", "ci_hi"} of a list of per-seed successes."""
    s = np.asarray(successes, dtype=bool)
    k, n = int(s.sum()), int(s.size)
    lo, hi = wilson_interval(k, n)
    return {"n": n, "successes": k, "rate": (k / n) if n else float("nan"), "ci_lo": lo, "ci_hi": hi}


def paired_difference(a: np.ndarray, b: np.ndarray, z: float = 1.959963984540054) -> dict[str, float]:
    """Mean of (b - a) over pairs where both are finite, with a normal-approximation 95 % interval."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    diff = b[ok] - a[ok]
    n = int(diff.size)
    if n == 0:
        return {"n": 0, "mean": float("nan"), "lo": float("nan"), "hi": float("nan")}
    m = float(diff.mean())
    half = z * float(diff.std(ddof=1)) / math.sqrt(n) if n > 1 else float("nan")
    return {"n": n, "mean": m, "lo": m - half, "hi": m + half}
