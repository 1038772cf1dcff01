"""Contact creep: how far the simulated motion strays from ideal Mecanum rolling at the low speeds where it matters.

``python -m eval.studies.creep`` balances the robot with the tuned PID (noiseless sensors unless stated), commands a
slow spacing rate (10, 20, 40 mm/s) or a combined motion, and compares, after a 1 s settle, the true motion with what
ideal rolling predicts from the wheels' true spin (:func:`odd_gym.kinematics.body_velocity`; a wheel's spin
relative to the ground is its hinge rate plus the body's pitch rate). The PID closes its d loop on the draw-wire,
so the commanded rate is met; the wheels spin faster than ideal rolling needs by the creep. Printed per case:
mean error of ddot (mm/s and % of the command) and, for the combined motion, the mean error of each body rate.

Each case runs on the ideal robot with the ODD-v0 contact settings (``solver="v0"``: pyramidal cones), with v0 plus
``noslip_iterations`` (MuJoCo's noslip post-pass) and with the default ODD-v1 settings (``solver="v1"``), and the
cost of one ``mj_step`` in each, measured on the same states in alternating rounds.

``python -m eval.studies.creep --settings`` measures the contact-solver settings that :mod:`odd_gym.model.solver` chose
between (:data:`SETTINGS`): per setting the *schedule residual* (:func:`schedule_residual`: the PID drives the
four 12 s schedules of :func:`schedule_12s`, all four commands varying at once, and the mean of (true - ideal
rolling) body rates after the 1 s stand-still is given in % of the command scale, the env's command ranges
``[0.8 m/s, 0.5 m/s, 1.5 rad/s, 0.12 m/s]``; the largest magnitude over the schedules), the same outside the 0.4 s
after each command step (*steady*), the 10 mm/s creep, and the step cost (:func:`vector_step_cost`: robot-steps/s
of the vector env, every setting in every round, ratios to the first setting within a round). Figures in
docs/model.md ("Creep", "Contact settings").
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import time

import mujoco
import numpy as np

import policies
from eval.varied import varied_scenario
from odd_gym.config import CommandRanges
from odd_gym.env import OddEnv
from odd_gym.kinematics import body_velocity
from odd_gym.model import build_model
from odd_gym.model.solver import SOLVERS, SolverSettings
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_GYRO, T_VEL, T_WHEEL
from odd_gym.sensors import SensorNoise
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import Scenario
from odd_gym.vector_env import OddVectorEnv

SPEEDS = (0.010, 0.020, 0.040)
"""m/s: spacing rates of the pure-d cases."""
COMBINED = (0.2, 0.1, 0.4, 0.02)
"""[xdot, ydot, phidot, ddot] of the combined case."""


def rolling_error(params: RobotParams, command, contact: str = "virtual", seconds: float = 3.0,
                  noise: bool = False, seed: int = 0, solver=None) -> tuple[np.ndarray, list[tuple]]:
    """Mean (true - ideal-rolling) body rates [xdot, ydot, phidot, ddot] after a 1 s settle while the PID follows
    ``command``; and the states (qpos, qvel, ctrl) every 4th policy step (for :func:`step_cost`). ``solver``: the
    contact-solver settings (a version name or :class:`SolverSettings`; None: the default)."""
    env = OddEnv(params=params, contact=contact, sensor_noise=None if noise else SensorNoise.none(), solver=solver)
    pid = policies.make("pid", env)
    cmd = np.asarray(command, dtype=float)
    d0 = 0.26 if cmd[3] > 0 else (0.44 if cmd[3] < 0 else params.d_init)
    plant = env.task.plant
    errs, states = [], []

    def on_step(k: int, _obs: np.ndarray, _info: dict, terminated: bool) -> None:
        if k == 0:
            return
        if terminated:
            raise RuntimeError(f"the robot fell or hit an end stop under command {command}")
        if (k - 1) * env.dt >= 1.0:
            errs.append(_rolling_residual(plant.truth[0], params))
        if (k - 1) % 4 == 0:
            be = plant.backend
            states.append((be.qpos[0].copy(), be.qvel[0].copy(), be.ctrl[0].copy()))

    hold = Scenario(name="creep", title="held command", paper="", d0=d0, segments=((seconds, tuple(cmd)),))
    try:
        run_episode(env, pid, hold, seed, on_step)
    finally:
        env.close()
    return np.mean(errs, axis=0), states


def _rolling_residual(truth: np.ndarray, params: RobotParams) -> np.ndarray:
    """True minus ideal-rolling body rates [xdot, ydot, phidot, ddot] of one robot's truth row: ideal rolling of the
    wheels' true spin relative to the ground (hinge rate + pitch rate)."""
    spin = truth[T_WHEEL:T_WHEEL + 4] + truth[T_GYRO + 1]
    ideal = body_velocity(spin, truth[T_D], params.wheel_radius, params.wheel_spacing, np.asarray(params.roller_angles))
    return truth[T_VEL:T_VEL + 4] - ideal


def step_cost(models: dict[str, mujoco.MjModel], states: dict[str, list[tuple]], rounds: int = 7,
              substeps: int = 4) -> dict[str, float]:
    """Median µs per ``mj_step`` of each model from its recorded states, the models alternating each round. CPU
    time of this thread (``time.thread_time``), so that other processes on a shared machine count less."""
    res: dict[str, list[float]] = {k: [] for k in models}
    for _ in range(rounds):
        for name, m in models.items():
            d = mujoco.MjData(m)
            n = 0
            t0 = time.thread_time()
            for q, v, c in states[name]:
                d.qpos[:] = q
                d.qvel[:] = v
                d.ctrl[:] = c
                for _ in range(substeps):
                    mujoco.mj_step(m, d)
                    n += 1
            res[name].append((time.thread_time() - t0) / n * 1e6)
    return {k: float(np.median(v)) for k, v in res.items()}


#: Command scale of the schedule residual: the env's command ranges [xdot, ydot, phidot, ddot].
COMMAND_SCALE = np.array([CommandRanges().xdot_max, CommandRanges().ydot_max, CommandRanges().phidot_max,
                          CommandRanges().ddot_max])
#: Schedules of :func:`schedule_12s` (seeds of :func:`eval.varied.varied_scenario`).
SCHEDULE_SEEDS = (0, 1, 2, 3)
#: s after each command step left out of the *steady* residual.
TRANSIENT_S = 0.4


def schedule_12s(seed: int):
    """Varied schedule ``seed`` (:func:`eval.varied.varied_scenario`: all four commands drawn anew every 1-2.5 s)
    with the number of segments that makes it last closest to 12 s (11.5-12.5 s for seeds 0-3)."""
    return min((varied_scenario(seed, k) for k in range(3, 10)), key=lambda sc: abs(sc.duration - 12.0))


def schedule_errors(params: RobotParams, scenario, contact: str = "virtual", solver=None,
                    noise: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(true - ideal rolling) body rates ``(steps, 4)`` of every policy step while the PID drives ``scenario``, and
    the times ``(steps,)``; ideal rolling of the wheels' true spin (hinge rate + pitch rate) as in
    :func:`rolling_error`."""
    env = OddEnv(params=params, contact=contact, sensor_noise=None if noise else SensorNoise.none(), solver=solver)
    pid = policies.make("pid", env)
    n = len(scenario.step_commands(env.dt))
    plant = env.task.plant
    errs = np.zeros((n, 4))

    def on_step(k: int, _obs: np.ndarray, _info: dict, terminated: bool) -> None:
        if terminated:
            raise RuntimeError(f"the robot fell or hit an end stop on {scenario.name}")
        if k:
            errs[k - 1] = _rolling_residual(plant.truth[0], params)

    try:
        run_episode(env, pid, scenario, 0, on_step)
    finally:
        env.close()
    return errs, (np.arange(n) + 1) * env.dt


def schedule_residual(params: RobotParams | None = None, contact: str = "virtual", solver=None,
                      seeds=SCHEDULE_SEEDS, noise: bool = False) -> dict[str, np.ndarray]:
    """The schedule residual (module docstring) of the contact settings ``solver``: ``{"all": (n_seeds, 4),
    "steady": (n_seeds, 4)}``, the mean (true - ideal rolling) rates after the 1 s stand-still in % of
    :data:`COMMAND_SCALE`, over the whole schedule and outside the :data:`TRANSIENT_S` after each command step."""
    params = RobotParams.default() if params is None else params
    out: dict[str, list] = {"all": [], "steady": []}
    for seed in seeds:
        sc = schedule_12s(seed)
        e, t = schedule_errors(params, sc, contact, solver, noise)
        after = t > sc.segments[0][0]
        steady = after.copy()
        for tb in np.cumsum([dur for dur, _ in sc.segments]):
            steady &= ~((t > tb) & (t <= tb + TRANSIENT_S))
        out["all"].append(100 * e[after].mean(axis=0) / COMMAND_SCALE)
        out["steady"].append(100 * e[steady].mean(axis=0) / COMMAND_SCALE)
    return {k: np.asarray(v) for k, v in out.items()}


def vector_step_cost(solvers: dict[str, object], rounds: int = 7, n: int = 16, steps: int = 400,
                     contact: str = "virtual") -> dict[str, list[float]]:
    """Robot-steps/s of the vector env (``n`` robots, one thread) per setting: the PID closes every robot's loop
    on the env's own random commands (all four channels), only ``venv.step`` is timed (thread CPU time), every
    setting runs in every round (alternating), the first round is a warm-up and is dropped."""
    envs = {k: OddVectorEnv(n, contact=contact, nthread=1, solver=s) for k, s in solvers.items()}
    rates: dict[str, list[float]] = {k: [] for k in solvers}
    for rnd in range(rounds + 1):
        for k, venv in envs.items():
            pids = [policies.make("pid", venv) for _ in range(n)]
            obs, _ = venv.reset(seed=rnd)
            spent = 0.0
            for _ in range(steps):
                act = np.stack([pids[i].act(obs[i]) for i in range(n)])
                t0 = time.thread_time()
                obs, _, term, trunc, _ = venv.step(act)
                spent += time.thread_time() - t0
                for i in np.flatnonzero(term | trunc):
                    pids[i].reset()
            if rnd:
                rates[k].append(n * steps / spent)
    for venv in envs.values():
        venv.close()
    return rates


_V0 = SOLVERS["v0"]["virtual"]
_ELL = _V0.replace(cone="elliptic")
#: The settings ``--settings`` compares (label -> settings of the virtual model); the first is the reference.
SETTINGS: dict[str, SolverSettings] = {
    "v0 (ODD-v0: pyramidal, impratio 1.5)": _V0,
    "v0, tolerance 1e-6": _V0.replace(tolerance=1e-6),
    "v0 + noslip 1": _V0.replace(noslip_iterations=1),
    "v0 + noslip 2": _V0.replace(noslip_iterations=2),
    "v0 + noslip 2, noslip_tolerance 1e-4": _V0.replace(noslip_iterations=2, noslip_tolerance=1e-4),
    "v0 + noslip 2, tolerance 1e-7": _V0.replace(noslip_iterations=2, tolerance=1e-7),
    "v0 + noslip 2, tolerance 1e-6": _V0.replace(noslip_iterations=2, tolerance=1e-6),
    "v0 + noslip 2, tolerance 1e-5": _V0.replace(noslip_iterations=2, tolerance=1e-5),
    "v0 + noslip 2, tolerance 1e-6, ls_iterations 4": _V0.replace(noslip_iterations=2, tolerance=1e-6,
                                                                   ls_iterations=4),
    "v0, impratio 3": _V0.replace(impratio=3.0),
    "elliptic, impratio 1.5": _ELL,
    "elliptic + noslip 2": _ELL.replace(noslip_iterations=2),
    "elliptic, impratio 20": _ELL.replace(impratio=20.0),
    "elliptic, impratio 50": _ELL.replace(impratio=50.0),
    "elliptic, impratio 20, tolerance 1e-6": _ELL.replace(impratio=20.0, tolerance=1e-6),
    "v1 (ODD-v1, the default)": SOLVERS["v1"]["virtual"],
}


def settings_table(settings: dict[str, SolverSettings] | None = None, rounds: int = 7) -> list[str]:
    """Markdown rows of ``--settings``: residuals (:func:`schedule_residual`), 10 mm/s creep, step cost."""
    settings = SETTINGS if settings is None else settings
    rows = ["| settings (virtual model) | schedule residual ddot: worst, % of 0.12 m/s (per schedule) | xdot, ydot, "
            "phidot: worst % | steady ddot: worst % | creep at ddot 10 mm/s, % of ddot | combined "
            + str(list(COMBINED)) + ": ddot error mm/s | robot-steps/s | step cost (x the first; median, range over "
            "rounds) |", "|---|---|---|---|---|---|---|---|"]
    cells: dict[str, list[str]] = {}
    for name, s in settings.items():
        try:
            res = schedule_residual(solver=s)
            e10, _ = rolling_error(RobotParams.default(), (0.0, 0.0, 0.0, 0.01), solver=s)
        except RuntimeError as exc:
            cells[name] = [f"fell ({exc})", "-", "-", "-", "-"]
            continue
        ec, _ = rolling_error(RobotParams.default(), COMBINED, solver=s)
        a, st = res["all"], res["steady"]
        worst = a[np.argmax(np.abs(a[:, 3])), 3]
        cells[name] = [f"{worst:+.2f} ({', '.join(f'{v:+.2f}' for v in a[:, 3])})",
                       ", ".join(f"{v:.2f}" for v in np.abs(a[:, :3]).max(axis=0)),
                       f"{st[np.argmax(np.abs(st[:, 3])), 3]:+.2f}", f"{100 * e10[3] / 0.01:+.2f}",
                       f"{1e3 * ec[3]:+.3f}"]
        print(f"  {name}: " + "; ".join(cells[name]), flush=True)
    ok = {k: s for k, s in settings.items() if "-" not in cells[k][1:]}
    rates = vector_step_cost(ok, rounds=rounds)
    ref = np.asarray(rates[next(iter(ok))])
    for name in settings:
        if name in rates:
            r = ref / np.asarray(rates[name])
            cost = [f"{np.median(rates[name]):.0f}", f"{np.median(r):.2f} ({r.min():.2f}-{r.max():.2f})"]
        else:
            cost = ["-", "-"]
        rows.append(f"| {name} | " + " | ".join(cells[name] + cost) + " |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.studies.creep", description=__doc__.splitlines()[0])
    ap.add_argument("--noslip", type=int, default=2, help="noslip iterations of the fixed case (default 2)")
    ap.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    ap.add_argument("--robot", default="default", help="profile or params YAML (default: the ideal robot)")
    ap.add_argument("--settings", action="store_true",
                    help="compare the contact-solver settings of SETTINGS: schedule residual, creep, step cost")
    ap.add_argument("--rounds", type=int, default=7, help="timing rounds of --settings (after one warm-up)")
    a = ap.parse_args(argv)
    if a.settings:
        print(f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()} "
              f"({len(os.sched_getaffinity(0))} CPUs), mujoco {mujoco.__version__}; PID, noiseless sensors, "
              f"virtual model; schedules: seeds {list(SCHEDULE_SEEDS)} of eval.varied, "
              + ", ".join(f"{schedule_12s(k).duration:.2f} s" for k in SCHEDULE_SEEDS)
              + f"; step cost: vector env of 16 robots on 1 thread, {a.rounds} alternating rounds of 400 steps\n")
        print("\n".join(settings_table(rounds=a.rounds)))
        res = schedule_residual(contact="rollers", solver="v0")["all"]
        print("\nrollers model (v0 = v1 settings), schedule residual ddot per schedule: "
              + ", ".join(f"{v:+.2f}" for v in res[:, 3]) + " %; xdot, ydot, phidot worst: "
              + ", ".join(f"{v:.2f}" for v in np.abs(res[:, :3]).max(axis=0)) + " %")
        return 0

    base = RobotParams.load(a.robot)
    cases = {"v0 (ODD-v0)": (base.replace(noslip_iterations=0), "v0"),
             f"v0 + noslip {a.noslip}": (base.replace(noslip_iterations=a.noslip), "v0"),
             "v1 (ODD-v1, default)": (base, "v1")}
    print(f"contact {a.contact}, robot {a.robot}; PID, noiseless sensors unless stated; mean over 1-3 s\n")
    print("| case | " + " | ".join(f"ddot {1e3 * v:.0f} mm/s: error mm/s (%)" for v in SPEEDS)
          + " | combined " + str(list(COMBINED)) + ": error xdot, ydot mm/s; phidot mrad/s; ddot mm/s"
          + " | combined, with sensor noise |")
    print("|---|" + "---|" * (len(SPEEDS) + 2))
    states: dict[str, list[tuple]] = {}
    for name, (p, solver) in cases.items():
        cells = []
        for v in SPEEDS:
            e, st = rolling_error(p, (0.0, 0.0, 0.0, v), a.contact, solver=solver)
            states.setdefault(name, []).extend(st)
            cells.append(f"{1e3 * e[3]:+.3f} ({100 * e[3] / v:+.2f} %)")
        for noise in (False, True):
            e, st = rolling_error(p, COMBINED, a.contact, noise=noise, solver=solver)
            states[name].extend(st)
            cells.append(f"{1e3 * e[0]:+.2f}, {1e3 * e[1]:+.2f}; {1e3 * e[2]:+.2f}; {1e3 * e[3]:+.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    models = {name: build_model(p, a.contact, solver=solver) for name, (p, solver) in cases.items()}
    cost = step_cost(models, states)
    ref = cost["v0 (ODD-v0)"]
    print("\ncost per mj_step (each model on its own runs' states, alternating rounds, median of 7, thread CPU time): "
          + ", ".join(f"{k} {v:.1f} us ({v / ref:.2f}x)" for k, v in cost.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
