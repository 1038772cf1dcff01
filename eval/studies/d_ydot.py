"""Why "d changes disturb ẏ_B" (the paper, section VI (f)) needs the two wheel groups to roll differently, and by how
much: a measured argument.

B is the midpoint of the group centres L and R, so ``ẏ_B = (ẏ_L + ẏ_R) / 2`` and ``ḋ = ẏ_L - ẏ_R`` (lateral
speeds in B's frame). A controller that commands ẏ_B and ḋ splits them as ``ẏ ± ḋ/2`` over the groups; a group
that realises its lateral command with gain ``g`` (rolling: roller angle, radius, slip) gives ``ẏ_G = g (ẏ ± u/2)``
and the distance loop, closed on the draw-wire, sets ``u`` so that ``ẏ_L - ẏ_R = ḋ``. Then

    ẏ_B = g_L g_R / ((g_L + g_R) / 2) ẏ  +  (g_L - g_R) / (g_L + g_R) ḋ / 2,

so a d change moves ẏ_B by ``Δ = (g_L - g_R) / (g_L + g_R) · ḋ / 2`` -- only when the groups' gains differ, and in
proportion to that difference. For the 10 mm/s that the benchmark counts as a disturbance at the paper's
ḋ = 0.08 m/s the groups must differ by ``|g_L - g_R| ≈ 0.25 · 2 = 0.5``: one group rolling a lateral speed 50 %
worse than the other (a roller-angle difference of ~14 deg at 45 deg, or one group slipping half its speed).

``python -m eval.studies.d_ydot`` measures it on the simulated robot: it runs the PID on scenario (f)
(``f_d_change_y``: ẏ 0.3 m/s, d changed at ±0.08 m/s) for robots whose groups differ by chosen amounts (the left
group's roller angles or wheel radii changed), takes each group's gain from the steady part (its lateral speed in
B's frame over what its wheels' rates give by the nominal kinematics), predicts Δ from the gains and compares it
with the ẏ_B the run shows while d changes. One line per robot; ``--png`` plots measured against predicted.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eval.runner import make_env, make_policy, nominal_params, run_episode
from odd_gym.kinematics import body_velocity
from odd_gym.params import RobotParams
from odd_gym.tasks import scenarios as _scenarios

#: m/s: the benchmark's disturbance floor (eval.report.tables.DISTURBANCE_FLOOR).
FLOOR = 0.01


@dataclass(frozen=True)
class Variant:
    """A robot whose left group (wheels 1, 2) differs from the right: roller angles by ``dalpha_deg`` (their
    magnitude: + is steeper), wheel radii by ``dradius`` (relative)."""

    name: str
    dalpha_deg: float = 0.0
    dradius: float = 0.0
    profile: str = "default"

    def params(self) -> RobotParams:
        p = nominal_params(self.profile)
        a = list(p.roller_angles)
        for i in (0, 1):
            a[i] = math.copysign(abs(a[i]) + math.radians(self.dalpha_deg), a[i])
        off = list(p.wheel_radius_offsets)
        for i in (0, 1):
            off[i] += self.dradius * p.wheel_radius
        return p.replace(roller_angles=tuple(a), wheel_radius_offsets=tuple(off))


VARIANTS = (
    Variant("default"),
    Variant("realistic", profile="realistic"),
    Variant("left rollers +1 deg", dalpha_deg=1.0),
    Variant("left rollers +3 deg", dalpha_deg=3.0),
    Variant("left rollers -3 deg", dalpha_deg=-3.0),
    Variant("left rollers +6 deg", dalpha_deg=6.0),
    Variant("left radius +3 %", dradius=0.03),
)


@dataclass(frozen=True)
class Row:
    name: str
    g_left: float
    g_right: float
    predicted: float
    """m/s: (g_L - g_R) / (g_L + g_R) * |ddot| / 2"""
    measured: float
    """m/s: mean |ydot_B(d changing) - ydot_B(steady)| over the two d changes"""
    steady_error: float
    """m/s: mean ydot_B - its command where d is held (the groups' mean gain)"""
    rmse_dchange: float
    """m/s: ydot_B's RMSE against its command while d changes"""


def _lateral(log: dict, key: str, dt: float) -> np.ndarray:
    """The lateral speed (m/s) of ``key`` (L, R or B) in B's frame: B_y points from R to L."""
    lr = np.asarray(log["L"])[:, :2] - np.asarray(log["R"])[:, :2]
    y_hat = lr / np.linalg.norm(lr, axis=1, keepdims=True)
    v = np.gradient(np.asarray(log[key])[:, :2], dt, axis=0)
    return np.sum(v * y_hat, axis=1)


def measure(v: Variant, dt_settle: float = 0.5) -> Row:
    """Run the PID on (f) for ``v`` and compare the predicted with the measured ydot_B shift."""
    scen = _scenarios.get(["f_d_change_y"])[0]
    env = make_env(v.params())
    try:
        log = run_episode(env, make_policy("pid", env.dt), scen, 0)
    finally:
        env.close()
    dt = env.dt
    t = np.asarray(log["t"])
    cmd = np.asarray(log["command"])
    yl, yr, yb = (_lateral(log, k, dt) for k in ("L", "R", "B"))
    ddot_c = cmd[:, 3]
    # steady: ddot command 0 and at least dt_settle after any change; d changing: the same after its start
    changed = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(ddot_c)) > 0) * 1.0])
    since = np.zeros_like(t)
    last = t[0]
    for k in range(1, len(t)):
        if changed[k] != changed[k - 1]:
            last = t[k]
        since[k] = t[k] - last
    settled = since >= dt_settle
    steady = settled & (ddot_c == 0.0) & (t >= 1.0)
    moving = settled & (ddot_c != 0.0)
    ydot_c = cmd[:, 1]
    # a group's gain: its lateral speed over what its wheels' rates give by the nominal kinematics (what the
    # controller commands it; the wheels' rolling rate is the joint's plus the body's pitch rate)
    nom = nominal_params()
    rates = np.asarray(log["wheel_speed"]) + np.gradient(np.asarray(log["pitch"]), dt)[:, None]
    kin = body_velocity(rates, np.asarray(log["d"]), nom.wheel_radius, nom.wheel_spacing, np.asarray(nom.roller_angles))
    kl, kr = kin[:, 1] + 0.5 * kin[:, 3], kin[:, 1] - 0.5 * kin[:, 3]
    g_l = float(np.mean(yl[steady]) / np.mean(kl[steady]))
    g_r = float(np.mean(yr[steady]) / np.mean(kr[steady]))
    dd = float(np.mean(np.abs(ddot_c[moving])))
    pred = (g_l - g_r) / (g_l + g_r) * dd / 2.0
    base = float(np.mean(yb[steady]))
    shifts = [float(np.mean(yb[moving & (np.sign(ddot_c) == s)]) - base) * s for s in (1.0, -1.0)]
    vb = np.asarray(log["velocity"])[:, 1]
    rmse = float(np.sqrt(np.mean((vb[moving] - ydot_c[moving]) ** 2)))
    steady_err = float(np.mean(yb[steady] - ydot_c[steady]))
    return Row(v.name, g_l, g_r, pred, float(np.mean(shifts)), steady_err, rmse)


def plot(rows: Sequence[Row], path: Path) -> None:
    import matplotlib  # noqa: PLC0415 (matplotlib: only for the figure)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(6.0, 4.6), layout="constrained")
    p = np.array([r.predicted for r in rows]) * 1000
    m = np.array([r.measured for r in rows]) * 1000
    lim = max(abs(p).max(), abs(m).max(), FLOOR * 1000) * 1.15
    ax.plot([-lim, lim], [-lim, lim], color="0.6", lw=1, label="measured = predicted")
    ax.scatter(p, m, color="tab:orange", zorder=3)
    for r, x, y in zip(rows, p, m, strict=True):
        ax.annotate(r.name, (x, y), textcoords="offset points", xytext=(4, -10 if r.name == "realistic" else 4),
                    fontsize=7)
    for sign in (1, -1):
        ax.axhline(sign * FLOOR * 1000, color="tab:red", ls="--", lw=1,
                   label="the benchmark's disturbance floor (10 mm/s)" if sign > 0 else None)
    ax.set_xlabel("predicted ẏ_B shift while d changes, (g_L - g_R)/(g_L + g_R) ḋ/2 (mm/s)")
    ax.set_ylabel("measured ẏ_B shift (mm/s)")
    ax.set_title("Scenario (f), tuned PID: a d change moves ẏ_B\nby the wheel groups' rolling difference only",
                 fontsize=10)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.studies.d_ydot", description=__doc__.splitlines()[0])
    ap.add_argument("--png", type=Path, default=None, help="write the measured-vs-predicted figure here")
    args = ap.parse_args(argv)
    rows = [measure(v) for v in VARIANTS]
    print("| robot | g_L | g_R | predicted shift mm/s | measured shift mm/s | steady ydot error mm/s "
          "| ydot RMSE while d changes mm/s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.name} | {r.g_left:.4f} | {r.g_right:.4f} | {r.predicted * 1000:+.2f} | {r.measured * 1000:+.2f} "
              f"| {r.steady_error * 1000:+.1f} | {r.rmse_dchange * 1000:.1f} |")
    need = 2.0 * 2.0 * FLOOR / 0.08
    print(f"groups' gain difference for a {FLOOR * 1000:.0f} mm/s shift at ddot 0.08 m/s: |g_L - g_R| ~ {need:.2f}")
    if args.png is not None:
        plot(rows, args.png)
        print(f"figure: {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
