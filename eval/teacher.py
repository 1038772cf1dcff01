"""What the end-to-end policy imitates: the training config's teacher (:class:`train.teacher.TeacherPolicy`: the tuned
PID's law with the config's changes and reflexes, driving the ``ik`` map) against the tuned PID.

    python -m eval.teacher [--config train/configs/e2e.yaml] [--set KEY=VALUE ...] [--pushes]

Runs both on every scenario with the nominal robot (seed 0, in this process) and prints, per scenario, the teacher's
tracking RMSE of each component and its battery energy over the PID's, then the means over the paper scenarios; with
``--pushes`` the largest push survived per direction (1 N s steps from 10 N s, the benchmark's protocol otherwise).
The student's own figures are the benchmark's (``python -m eval.benchmark``); this is the ceiling cloning aims at.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from eval.push import DIRECTIONS, PushSpec, trial_episode
from eval.runner import make_env, run_episode
from odd_gym.tasks import metrics
from odd_gym.tasks import scenarios as sc
from odd_gym.tasks.episode import Episode
from policies.pid import CascadePid
from train import config as train_config
from train.imitate import teacher_policy

ROOT = Path(__file__).resolve().parent.parent
COMPONENTS = ("xdot", "ydot", "phidot", "ddot")


def largest_push(env, policy, direction: str, start: float = 10.0, stop: float = 25.0) -> float:
    """N s: the largest impulse survived in 1 N s steps from ``start`` before the first failure (0: none)."""
    good = 0.0
    spec = PushSpec("teacher", direction)
    for j in np.arange(start, stop + 1e-9, 1.0):
        if not survives(env, policy, trial_episode(spec, float(j), env.unwrapped.dt, env.unwrapped.params)):
            break
        good = float(j)
    return good


def survives(env, policy, ep: Episode) -> bool:
    """Run push trial ``ep`` (:func:`eval.push.trial_episode`) on the single env ``env``: its push through
    :func:`run_episode`'s hook, as the batched runner applies it; whether the robot stayed up."""
    k0, impulse, duration = ep.push  # type: ignore[misc]

    def push_at(k: int, *_: object) -> None:
        if k == k0:
            env.unwrapped.push(impulse, duration)

    return not bool(run_episode(env, policy, ep.scenario, ep.seed, on_step=push_at)["terminated"])


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    ap = argparse.ArgumentParser(prog="python -m eval.teacher", description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "train/configs/e2e.yaml")
    ap.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE",
                    help="config overrides as train.ppo's, e.g. imitation.steering_gain_scale=1.25 (repeatable)")
    ap.add_argument("--pushes", action="store_true", help="also the largest push per direction (both policies)")
    args = ap.parse_args(argv)
    try:
        cfg = train_config.load(args.config, args.set)
    except (train_config.TrainConfigError, OSError) as exc:
        print(f"eval.teacher: {exc}", file=sys.stderr)
        return 2
    if cfg.env.action.base != "ik":
        print(f"eval.teacher: {args.config} has no ik map (env.action.base: {cfg.env.action.base})", file=sys.stderr)
        return 2
    env = make_env()
    pols = {"pid": CascadePid(env.params, env.dt),
            "teacher": teacher_policy(cfg, env.params, env.dt)}
    print("| scenario | " + " | ".join(f"{c} RMSE" for c in COMPONENTS) + " | energy | (teacher / PID) |")
    print("|---|---|---|---|---|---|---|")
    sums = {p: {c: 0.0 for c in COMPONENTS} for p in pols}
    for s in sc.get("all"):
        m = {}
        for name, pol in pols.items():
            log = run_episode(env, pol, s, 0)
            m[name] = metrics.evaluate(log, s, env.dt, env.params.phase_resistance, env.params.back_emf_constant)
            if "paper" in s.tags:
                for c in COMPONENTS:
                    sums[name][c] += m[name][f"rmse_{c}"]
        t, p = m["teacher"], m["pid"]
        cells = [f"{t[f'rmse_{c}'] / p[f'rmse_{c}']:.2f}" if p[f"rmse_{c}"] > 0 else "-" for c in COMPONENTS]
        print(f"| {s.name} | " + " | ".join(cells) + f" | {t['energy'] / p['energy']:.2f} |" + (
            " fell |" if t["fell"] or t["end_stop"] else " |"))
    print("| **mean over the paper scenarios** | " + " | ".join(
        f"**{sums['teacher'][c] / sums['pid'][c]:.3f}**" for c in COMPONENTS) + " | | |")
    if args.pushes:
        for name, pol in pols.items():
            print(f"{name}: largest push survived (N s): " + ", ".join(
                f"{d} {largest_push(env, pol, d):g}" for d in DIRECTIONS))
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
