"""A lower bound on the benchmark's xdot tracking error: the balancing robot's non-minimum-phase zero.

Derivation (docs/benchmark.md, "What any controller can reach"). Linearise the robot about upright standing as
one pitching body (everything but the rotating wheels: mass ``m_b``, CoM ``l`` above the wheel axle, pitch inertia
``I_b`` about its CoM) on wheels of radius ``r``, mass ``m_w`` and axle inertia ``I_w`` (sums over the four
wheels). The angular momentum about a fixed point on the floor, ``L = A xdot + C thetadot`` with
``A = m_b (r + l) + m_w r + I_w / r`` and ``C = m_b l (r + l) + I_b``, changes only by gravity,
``dL/dt = m_b g l theta``: the motor torques are internal and the floor's friction acts at floor level. (The
motors' reflected rotor inertia, MuJoCo's hinge armature, is joint-space inertia without momentum of its own, and
a real rotor's ``I_rotor N qdot`` is N = 19 times smaller than the armature's ``N^2 I_rotor qdot``: neither
enters ``L``.) So the axle speed is ``xdot = (m_b g l Theta - C thetadot) / A`` with ``Theta`` the integral of
the pitch: with ``z = V - (m_b g l / A) Theta`` the speed error ``V - xdot`` is ``z - tau^2 z''``,
``tau^2 = C / (m_b g l)``: a right-half-plane zero at ``s = 1 / tau``. For a step of size V, no causal
controller (without preview) gets the integral of the squared error below ``2 tau V^2`` (Qiu & Davison,
Automatica 29(2), 1993: the cheapest tracking error for a step is ``2 / z`` per real RHP zero ``z``).

A benchmark scenario's xdot command is a sequence of steps ``dV_i`` seconds apart (>= 1.5 s >> tau), so its xdot
RMSE over its duration ``T`` is at least ``sqrt(sum_i 2 tau dV_i^2 / T)``. The lateral, yaw and spacing motions
are not balanced (the wheel line is their support), so they carry no such bound.

``python -m eval.limits [--summary reports/benchmark/summary.csv]`` prints tau (and checks the momentum identity
against the MuJoCo model with real contacts under random motor torques), the bound per paper scenario and, from a
benchmark summary, each policy's xdot RMSE against it.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import odd_gym
from eval.runner import make_env, make_policy, run_episode
from odd_gym.params import RobotParams
from odd_gym.tasks import scenarios as sc

G = 9.81


@dataclass(frozen=True)
class PitchPlant:
    """The linearised pitch dynamics' constants (SI units; see the module docstring)."""

    m_b: float
    """kg: the pitching body (everything but the rotating wheel parts)."""
    l: float  # noqa: E741 - the usual name
    """m: its CoM above the wheel axle."""
    I_b: float
    """kg m^2: its pitch inertia about its CoM."""
    A: float
    """kg m: coefficient of xdot in the angular momentum about a floor point."""
    C: float
    """kg m^2: coefficient of thetadot."""

    @property
    def tau(self) -> float:
        """s: 1 / (the right-half-plane zero of xdot)."""
        return math.sqrt(self.C / (self.m_b * G * self.l))


def _split_bodies(model) -> tuple[list[int], list[int], list[int]]:
    """(pitching bodies, rotating wheel bodies = the hubs' subtrees, hub ids) of a compiled model."""
    hubs = [model.body(f"hub{i}").id for i in range(1, 5)]

    def rotating(b: int) -> bool:
        while b > 0:
            if b in hubs:
                return True
            b = int(model.body_parentid[b])
        return False

    body, wheel = [], []
    for b in range(1, model.nbody):
        (wheel if rotating(b) else body).append(b)
    return body, wheel, hubs


def pitch_plant(params=None) -> PitchPlant:
    """The constants from the compiled MuJoCo model at its initial (upright) pose."""
    import mujoco  # noqa: PLC0415 (MuJoCo on use: importers choose MUJOCO_GL first)

    from odd_gym.model import build_model  # noqa: PLC0415 (MuJoCo on use: importers choose MUJOCO_GL first)

    params = params if params is not None else RobotParams.default()
    m = build_model(params)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body, wheel, hubs = _split_bodies(m)
    axle_z = float(np.mean([d.xpos[h][2] for h in hubs]))

    def inertia_yy(b: int, about: np.ndarray) -> float:
        rot = d.ximat[b].reshape(3, 3)
        i_world = rot @ np.diag(m.body_inertia[b]) @ rot.T
        dx, dz = d.xipos[b][0] - about[0], d.xipos[b][2] - about[2]
        return float(i_world[1, 1] + m.body_mass[b] * (dx * dx + dz * dz))

    m_b = float(sum(m.body_mass[b] for b in body))
    com = sum(m.body_mass[b] * d.xipos[b] for b in body) / m_b
    l = float(com[2] - axle_z)  # noqa: E741
    i_b = sum(inertia_yy(b, com) for b in body)
    r = params.wheel_radius
    m_w = float(sum(m.body_mass[b] for b in wheel))
    i_w = sum(inertia_yy(b, np.array([0.0, 0.0, axle_z])) for b in wheel)  # about the axle (the hubs' centres)
    return PitchPlant(m_b=m_b, l=l, I_b=i_b, A=m_b * (r + l) + m_w * r + i_w / r, C=m_b * l * (r + l) + i_b)


def xdot_rmse_bound(scenario, tau: float, dt: float = 0.005) -> float:
    """m/s: the lower bound on ``scenario``'s xdot RMSE (steps of its commanded xdot, over its duration)."""
    x = scenario.step_commands(dt)[:, 0]
    steps = np.diff(np.concatenate([[0.0], x, [x[-1]]]))
    return float(math.sqrt(np.sum(2.0 * tau * steps**2) / scenario.duration))


def check_identity(plant: PitchPlant, seconds: float = 1.0, seed: int = 0) -> float:
    """Relative RMS error of ``xdot = (m_b g l Theta - C thetadot) / A`` against the MuJoCo model (virtual
    contacts) started at rest, upright, under smooth random common-mode wheel torques (open loop, so it tips
    over: the comparison stops at |pitch| > 0.1 rad)."""
    import mujoco  # noqa: PLC0415 (MuJoCo on use: importers choose MUJOCO_GL first)

    from odd_gym.model import build_model  # noqa: PLC0415 (MuJoCo on use: importers choose MUJOCO_GL first)

    params = RobotParams.default()
    m = build_model(params)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    mujoco.mj_forward(m, d)
    body, _, hubs = _split_bodies(m)

    def geometry() -> tuple[float, float]:
        com = sum(m.body_mass[b] * d.xipos[b] for b in body) / sum(m.body_mass[b] for b in body)
        axle = np.mean([d.xpos[h] for h in hubs], axis=0)
        return math.atan2(com[0] - axle[0], com[2] - axle[2]), float(axle[0])

    for _ in range(int(0.3 / m.opt.timestep)):  # settle the suspension on the floor, wheels held
        d.ctrl[:] = 0.0
        mujoco.mj_step(m, d)
        d.qvel[:] = 0.0
    theta0, x0 = geometry()
    n = int(seconds / m.opt.timestep)
    knots = rng.uniform(-1.0, 1.0, int(seconds / 0.05) + 2)
    h = m.opt.timestep
    th, xs = [theta0], [x0]
    for k in range(n):
        t = k * h / 0.05
        j = int(t)
        tq = knots[j] + (knots[j + 1] - knots[j]) * (t - j)
        d.ctrl[:] = 0.5 * tq  # N m at each wheel, common mode: pure pitch / forward motion
        mujoco.mj_step(m, d)
        a, x = geometry()
        th.append(a)
        xs.append(x)
        if abs(a - theta0) > 0.1:
            break
    th, xs = np.array(th) - theta0, np.array(xs)
    xdot = np.gradient(xs, h)
    thdot = np.gradient(th, h)
    big_theta = np.concatenate([[0.0], np.cumsum(0.5 * (th[1:] + th[:-1]) * h)])
    pred = (plant.m_b * G * plant.l * big_theta - plant.C * thdot) / plant.A
    return float(np.sqrt(np.mean((pred - xdot) ** 2)) / np.sqrt(np.mean(xdot**2)))


def transient_share(policy_name: str = "pid", scenario: str = "a_square", window_s: float = 1.0) -> float:
    """Share of ``policy_name``'s squared xdot error (nominal robot, seed 0) that falls in the ``window_s`` after
    each step of the scenario's xdot command."""
    env = make_env()
    s = sc.get(scenario)[0]
    log = run_episode(env, make_policy(policy_name, env.dt), s, 0)
    env.close()
    e2 = (log["velocity"][:, 0] - log["command"][:, 0]) ** 2
    t, c = log["t"], log["command"][:, 0]
    near = np.zeros(len(t), bool)
    for i in np.nonzero(np.diff(c))[0] + 1:
        near |= (t >= t[i]) & (t < t[i] + window_s)
    return float(e2[near].sum() / e2.sum())


def main(argv: list[str] | None = None) -> int:
    odd_gym.use_headless_gl()

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summary", type=Path, default=Path("reports/benchmark/summary.csv"),
                    help="a benchmark summary.csv whose nominal xdot RMSEs to compare with the bound")
    args = ap.parse_args(argv)
    plant = pitch_plant()
    print(f"pitching body {plant.m_b:.2f} kg, CoM {plant.l * 1000:.0f} mm above the axle, I_b {plant.I_b:.3f} kg m^2;"
          f" A {plant.A:.3f} kg m, C {plant.C:.3f} kg m^2 -> tau {plant.tau * 1000:.0f} ms "
          f"(RHP zero at {1 / plant.tau:.2f} rad/s)")
    print(f"momentum identity vs MuJoCo (random torques, real contacts): {100 * check_identity(plant):.1f} % RMS")
    print(f"share of the tuned PID's squared xdot error in the 1 s after each xdot step (a_square): "
          f"{100 * transient_share():.1f} %")
    rows = {}
    if args.summary.is_file():
        with open(args.summary) as f:
            for r in csv.DictReader(f):
                if r.get("kind", "nominal") == "nominal" and r["scenario"] in sc.SCENARIOS:
                    rows.setdefault(r["policy"], {})[r["scenario"]] = float(r["rmse_xdot"])
    paper = [s for s in sc.SCENARIOS.values() if "paper" in s.tags]
    pols = sorted(rows)
    print("| scenario | bound xdot RMSE m/s | " + " | ".join(f"{p} m/s (x bound)" for p in pols) + " |")
    print("|---|---|" + "---|" * len(pols))
    bounds = []
    for s in paper:
        b = xdot_rmse_bound(s, plant.tau)
        bounds.append(b)
        cells = [f"{rows[p][s.name]:.3f} ({rows[p][s.name] / b:.2f})" if b > 0 and s.name in rows[p] else
                 (f"{rows[p][s.name]:.3f}" if s.name in rows[p] else "-") for p in pols]
        print(f"| {s.name} | {b:.3f} | " + " | ".join(cells) + " |")
    print(f"mean over the paper scenarios: bound {np.mean(bounds):.4f} m/s" + "".join(
        f"; {p} {np.mean([rows[p][s.name] for s in paper if s.name in rows[p]]):.4f}" for p in pols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
