"""Contact creep: how far the simulated motion strays from ideal Mecanum rolling at the low speeds where it matters.

``python -m eval.creep`` balances the robot with the tuned PID (noiseless sensors unless stated), commands a slow
spacing rate (10, 20, 40 mm/s) or a combined motion, and compares, after a 1 s settle, the true motion with what
ideal rolling predicts from the wheels' true spin (:func:`odd_gym.kinematics.body_velocity`; a wheel's spin
relative to the ground is its hinge rate plus the body's pitch rate). The PID closes its d loop on the draw-wire,
so the commanded rate is met; the wheels spin faster than ideal rolling needs by the creep. Printed per case:
mean error of ddot (mm/s and % of the command) and, for the combined motion, the mean error of each body rate.

Each case runs on the ideal robot as it is (the solver's soft contacts) and with ``noslip_iterations`` (MuJoCo's
noslip post-pass), and the cost of one ``mj_step`` in both, measured on the same states in alternating rounds.
Figures in docs/model.md ("Creep").
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import policies
from odd_gym.env import OddEnv
from odd_gym.kinematics import body_velocity
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_GYRO, T_VEL, T_WHEEL
from odd_gym.sensors import SensorNoise

SPEEDS = (0.010, 0.020, 0.040)
"""m/s: spacing rates of the pure-d cases."""
COMBINED = (0.2, 0.1, 0.4, 0.02)
"""[xdot, ydot, phidot, ddot] of the combined case."""


def rolling_error(params: RobotParams, command, contact: str = "virtual", seconds: float = 3.0,
                  noise: bool = False, seed: int = 0) -> tuple[np.ndarray, list[tuple]]:
    """Mean (true - ideal-rolling) body rates [xdot, ydot, phidot, ddot] after a 1 s settle while the PID follows
    ``command``; and the states (qpos, qvel, ctrl) every 4th policy step (for :func:`step_cost`)."""
    env = OddEnv(params=params, contact=contact, sensor_noise=None if noise else SensorNoise.none())
    pid = policies.make("pid", env)
    cmd = np.asarray(command, dtype=float)
    d0 = 0.26 if cmd[3] > 0 else (0.44 if cmd[3] < 0 else params.d_init)
    obs, _ = env.reset(seed=seed, options={"command": cmd, "d": d0, "pitch": 0.0, "yaw": 0.0})
    pid.reset()
    plant = env.task.plant
    r, w, alpha = params.wheel_radius, params.wheel_spacing, np.asarray(params.roller_angles)
    errs, states = [], []
    for k in range(int(round(seconds / env.dt))):
        obs, _, terminated, _, _ = env.step(pid.act(obs))
        if terminated:
            raise RuntimeError(f"the robot fell or hit an end stop under command {command}")
        tr = plant.truth[0]
        if k * env.dt >= 1.0:
            spin = tr[T_WHEEL:T_WHEEL + 4] + tr[T_GYRO + 1]  # hinge rate + pitch rate
            ideal = body_velocity(spin, tr[T_D], r, w, alpha)
            errs.append(tr[T_VEL:T_VEL + 4] - ideal)
        if k % 4 == 0:
            be = plant.backend
            states.append((be.qpos[0].copy(), be.qvel[0].copy(), be.ctrl[0].copy()))
    env.close()
    return np.mean(errs, axis=0), states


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.creep", description=__doc__.splitlines()[0])
    ap.add_argument("--noslip", type=int, default=2, help="noslip iterations of the fixed case (default 2)")
    ap.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    ap.add_argument("--robot", default="default", help="profile or params YAML (default: the ideal robot)")
    a = ap.parse_args(argv)
    from odd_gym.model import build_model

    base = RobotParams.load(a.robot)
    cases = {"solver (today)": base.replace(noslip_iterations=0),
             f"noslip {a.noslip}": base.replace(noslip_iterations=a.noslip)}
    print(f"contact {a.contact}, robot {a.robot}; PID, noiseless sensors unless stated; mean over 1-3 s\n")
    print("| case | " + " | ".join(f"ddot {1e3 * v:.0f} mm/s: error mm/s (%)" for v in SPEEDS)
          + " | combined " + str(list(COMBINED)) + ": error xdot, ydot mm/s; phidot mrad/s; ddot mm/s"
          + " | combined, with sensor noise |")
    print("|---|" + "---|" * (len(SPEEDS) + 2))
    states: dict[str, list[tuple]] = {}
    for name, p in cases.items():
        cells = []
        for v in SPEEDS:
            e, st = rolling_error(p, (0.0, 0.0, 0.0, v), a.contact)
            states.setdefault(name, []).extend(st)
            cells.append(f"{1e3 * e[3]:+.3f} ({100 * e[3] / v:+.2f} %)")
        for noise in (False, True):
            e, st = rolling_error(p, COMBINED, a.contact, noise=noise)
            states[name].extend(st)
            cells.append(f"{1e3 * e[0]:+.2f}, {1e3 * e[1]:+.2f}; {1e3 * e[2]:+.2f}; {1e3 * e[3]:+.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    models = {name: build_model(p, a.contact) for name, p in cases.items()}
    cost = step_cost(models, states)
    ref = cost["solver (today)"]
    print("\ncost per mj_step (each model on its own runs' states, alternating rounds, median of 7, thread CPU time): "
          + ", ".join(f"{k} {v:.1f} us ({v / ref:.2f}x)" for k, v in cost.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
