"""Does the env's reward rank controllers as the benchmark's figures do? A reward is a measurement: check it first.

    python -m eval.reward_check [--env ODD-v1] [--schedules 6] [--robots 1] [--workers 2] [--out out/reward_check]

Runs a fixed set of controllers (:data:`CONTROLLERS`: the tuned PID, its hand-set start, four detuned PIDs, the LQR,
the shipped learned and residual policies and the e2e teacher) on the varied command schedules of
:mod:`eval.varied` (all four commands at once, not the benchmark's scenarios), on the nominal robot and on
``--robots`` randomised robots per schedule, and scores every run twice:

* by the **env's return** (the sum of the reward of ``--env``'s task over the episode, the scripted commands as
  the task's command), and
* by the **benchmark's figures**: per channel the tracking RMSE of the true body velocity (xdot, ydot, phidot,
  ddot, :func:`odd_gym.tasks.metrics.evaluate`), combined into one *tracking score*: the mean over the four
  channels of the controller's RMSE over the tuned PID's on the same run (1.0 = the PID; lower is better). A run
  that falls or hits a slide end stop scores :data:`FALL_SCORE`.

It prints, per controller, the mean return and tracking score over the runs with their spread, the Spearman rank
correlation between the two (return high <-> score low), and the share of *clearly different* pairs they order
alike: a pair is clearly different when its paired score difference over the runs is beyond two standard errors and
beyond :data:`CLEAR_MARGIN` of the score. It also checks that the return separates the tuned PID from each detuned
variant that the figures rank clearly worse: the paired return difference beyond two standard errors. Targets:
every clearly different pair ordered alike, Spearman >= 0.9, every clearly worse detuned variant separated. Exit
status 1 when a target is missed, so a reward change that breaks the ranking is caught.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
from scipy import stats

import odd_gym
import policies
from eval.varied import varied_scenario
from odd_gym.params import RobotParams
from odd_gym.randomization import Randomization, sample
from odd_gym.tasks import metrics
from odd_gym.tasks.episode import parallel_map, run_episode
from policies.pid import CascadePid, PidGains, load_gains
from train import config as train_config

ROOT = Path(__file__).resolve().parent.parent
COMPONENTS = metrics.COMPONENTS
#: Tracking score of a run that fell or hit an end stop (the PID scores 1.0; a fall is worse than any tracking).
FALL_SCORE = 10.0
#: A pair is clearly different only when its mean score difference is also beyond this share of the score.
CLEAR_MARGIN = 0.02


# ---------------------------------------------------------------------------------------------------------------
# The controllers
# ---------------------------------------------------------------------------------------------------------------
Builder = Callable[[RobotParams, float], Any]


def _pid(scale: dict[str, dict[str, float]] | None = None, handset: bool = False) -> Builder:
    """A cascade PID from the tuned gains (or the hand-set start) with some gains scaled: {loop: {gain: factor}}."""

    def build(params: RobotParams, dt: float) -> Any:
        g = PidGains() if handset else load_gains()
        for loop, factors in (scale or {}).items():
            lg = getattr(g, loop)
            lg = dataclasses.replace(lg, **{k: getattr(lg, k) * f for k, f in factors.items()})
            g = dataclasses.replace(g, **{loop: lg})
        return CascadePid(params, dt, gains=g)

    return build


def _named(name: str) -> Builder:
    def build(params: RobotParams, dt: float) -> Any:
        return policies.make(name, SimpleNamespace(params=params, dt=dt))

    return build


def _teacher(params: RobotParams, dt: float) -> Any:
    from train.imitate import teacher_policy  # noqa: PLC0415 (torch and SB3: the train extra, only for the teacher)

    return teacher_policy(train_config.load(ROOT / "train/configs/e2e.yaml", []), params, dt)


#: name -> builder(params, dt). The first is the reference of the tracking score. Besides the tuned PID: its
#: hand-set start (docs/pid.md), five detuned variants (one loop's gains scaled), a softer pitch PD (which tracks
#: the varied schedules *better* than the tuned gains: a ranking is not "tuned first" by construction), the LQR, the
#: shipped end-to-end and residual policies and the e2e config's teacher.
CONTROLLERS: dict[str, Builder] = {
    "pid": _pid(),
    "pid_handset": _pid(handset=True),
    "pid_speed_x0.5": _pid({"balance": {"kp_v": 0.5, "ki_v": 0.5}}),
    "pid_steer_x0.25": _pid({"steering": {"kp": 0.25, "kp_v": 0.25, "ki_v": 0.25}}),
    "pid_dist_x0.5": _pid({"distance": {"kp": 0.5, "kp_v": 0.5, "ki_v": 0.5}}),
    "pid_dist_x0.25": _pid({"distance": {"kp": 0.25, "kp_v": 0.25, "ki_v": 0.25}}),
    "pid_kd_x0.5": _pid({"balance": {"kd": 0.5}}),
    "pid_pitch_x0.5": _pid({"balance": {"kp": 0.5, "kd": 0.5}}),
    "lqr": _named("lqr"),
    "learned": _named("learned"),
    "residual": _named(str(ROOT / "policies/shipped/residual.onnx")),
    "teacher": _teacher,
}
#: The detuned variants: the return must separate the tuned PID from each that the figures rank clearly worse.
DETUNED = ("pid_speed_x0.5", "pid_steer_x0.25", "pid_dist_x0.5", "pid_dist_x0.25", "pid_kd_x0.5")


# ---------------------------------------------------------------------------------------------------------------
# Runs
# ---------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    controller: str
    schedule: int
    robot: int
    """0: the nominal robot; k > 0: the k-th randomised robot of the benchmark's ranges (drawn from the seed)."""
    env_id: str
    segments: int = 8
    keep_log: bool = False


def run_job(job: Job) -> dict[str, Any]:
    """One controller on one schedule and robot: the env's return and the benchmark's per-run figures."""
    odd_gym.use_headless_gl()
    nominal = RobotParams.default()
    seed = 1000 * job.schedule + job.robot
    if job.robot == 0:
        params, noise = nominal, None
    else:
        params, noise, _ = sample(seed, Randomization(), nominal)
    env = gym.make(job.env_id, params=params, sensor_noise=noise, max_episode_steps=10**6).unwrapped
    scen = varied_scenario(job.schedule, job.segments)
    try:
        policy = CONTROLLERS[job.controller](nominal, env.dt)
        log = run_episode(env, policy, scen, seed)
    finally:
        env.close()
    m = metrics.evaluate(log, scen, env.dt, params.phase_resistance, params.back_emf_constant)
    out = {"controller": job.controller, "schedule": job.schedule, "robot": job.robot,
           "return": float(np.sum(log["reward"])), "failed": bool(m["fell"] or m["end_stop"]),
           "energy": float(m["energy"]), **{f"rmse_{c}": float(m[f"rmse_{c}"]) for c in COMPONENTS}}
    if job.keep_log:
        out["log"] = log
        out["dt"] = env.dt
    return out


def tracking_scores(rows: list[dict[str, Any]], reference: str = "pid") -> dict[tuple[str, int, int], float]:
    """(controller, schedule, robot) -> the run's tracking score against ``reference`` on the same run."""
    ref = {(r["schedule"], r["robot"]): r for r in rows if r["controller"] == reference}
    out = {}
    for r in rows:
        base = ref[(r["schedule"], r["robot"])]
        if r["failed"]:
            s = FALL_SCORE
        else:
            s = float(np.mean([r[f"rmse_{c}"] / max(base[f"rmse_{c}"], 1e-9) for c in COMPONENTS]))
        out[(r["controller"], r["schedule"], r["robot"])] = s
    return out


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of a - b and its standard error."""
    d = np.asarray(a) - np.asarray(b)
    se = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("inf")
    return float(np.mean(d)), se


def analyse(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The ranking figures of the module docstring from the per-run rows."""
    scores = tracking_scores(rows)
    names = [c for c in CONTROLLERS if any(r["controller"] == c for r in rows)]
    runs = sorted({(r["schedule"], r["robot"]) for r in rows})
    by = {(r["controller"], r["schedule"], r["robot"]): r for r in rows}
    ret = {c: np.array([by[(c, *k)]["return"] for k in runs]) for c in names}
    sco = {c: np.array([scores[(c, *k)] for k in runs]) for c in names}
    energy = {c: np.array([by[(c, *k)]["energy"] for k in runs]) for c in names}
    table = {c: {"return": float(ret[c].mean()), "return_std": float(ret[c].std()),
                 "score": float(sco[c].mean()), "score_std": float(sco[c].std()),
                 "energy": float(energy[c].mean()), "failures": int(sum(by[(c, *k)]["failed"] for k in runs)),
                 **{f"rmse_{ch}": float(np.mean([by[(c, *k)][f"rmse_{ch}"] for k in runs])) for ch in COMPONENTS}}
             for c in names}
    rho = float(stats.spearmanr([table[c]["return"] for c in names], [-table[c]["score"] for c in names]).statistic)
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ds, se = _paired(sco[a], sco[b])
            clear = abs(ds) > 2 * se and abs(ds) > CLEAR_MARGIN * min(table[a]["score"], table[b]["score"])
            dr, _ = _paired(ret[a], ret[b])
            pairs.append({"a": a, "b": b, "d_score": ds, "se": se, "clear": bool(clear),
                          "d_return": dr, "alike": bool(np.sign(dr) == -np.sign(ds))})
    clear = [p for p in pairs if p["clear"]]
    sep = {}
    for d in DETUNED:
        if d in names and "pid" in names:
            dr, se = _paired(ret["pid"], ret[d])
            pair = next(p for p in pairs if {p["a"], p["b"]} == {"pid", d})
            worse = pair["clear"] and (pair["d_score"] < 0) == (pair["a"] == "pid")
            sep[d] = {"d_return": dr, "se": se, "separated": bool(dr > 2 * se), "clearly_worse": bool(worse)}
    return {"table": table, "spearman": rho, "pairs": pairs, "clear_pairs": len(clear),
            "alike": sum(p["alike"] for p in clear), "separation": sep, "runs": len(runs)}


def report(res: dict[str, Any], meta: dict[str, str]) -> str:
    t = res["table"]
    lines = ["# Does the env's return rank controllers as the benchmark does? (eval/reward_check.py)", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "| controller | return (mean +- std) | tracking score (x PID) | " + " | ".join(
        f"{c} RMSE" for c in COMPONENTS) + " | energy J | failures |", "|" + "---|" * 9]
    for c, r in sorted(t.items(), key=lambda kv: -kv[1]["return"]):
        lines.append(f"| {c} | {r['return']:.1f} +- {r['return_std']:.1f} | {r['score']:.3f} +- {r['score_std']:.3f} | "
                     + " | ".join(f"{r[f'rmse_{ch}']:.4f}" for ch in COMPONENTS)
                     + f" | {r['energy']:.0f} | {r['failures']}/{res['runs']} |")
    lines += ["", f"- Spearman (return vs -score) over {len(t)} controllers: **{res['spearman']:.3f}** (target >= 0.9)",
              f"- clearly different pairs ordered alike: **{res['alike']} / {res['clear_pairs']}** (target: all)"]
    bad = [p for p in res["pairs"] if p["clear"] and not p["alike"]]
    for p in bad:
        lines.append(f"  - reversed: {p['a']} vs {p['b']}: score {p['d_score']:+.3f} +- {p['se']:.3f}, "
                     f"return {p['d_return']:+.1f}")
    for d, s in res["separation"].items():
        verdict = "separated" if s["separated"] else (
            "**not separated**" if s["clearly_worse"] else "not separated, nor clearly worse by the figures")
        lines.append(f"- pid vs {d}: return {s['d_return']:+.1f} +- {s['se']:.1f} (paired, 1 SE): {verdict}")
    return "\n".join(lines) + "\n"


def targets_met(res: dict[str, Any]) -> bool:
    return (res["spearman"] >= 0.9 and res["alike"] == res["clear_pairs"]
            and all(s["separated"] for s in res["separation"].values() if s["clearly_worse"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.reward_check", description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="ODD-v1", help="registered env id whose reward is scored (default ODD-v1)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS),
                    metavar="NAME", help="a subset of: " + ", ".join(CONTROLLERS) + " (pid is always run)")
    ap.add_argument("--schedules", type=int, default=8, help="varied schedules (seeds 0 .. N-1)")
    ap.add_argument("--segments", type=int, default=8, help="segments per schedule (1-2.5 s each)")
    ap.add_argument("--robots", type=int, default=1, help="randomised robots per schedule besides the nominal one")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("out/reward_check"))
    args = ap.parse_args(argv)

    if args.env not in odd_gym.ENV_IDS:  # an ODD env (CartPole-v1 is registered too)
        ap.error(f"--env {args.env!r} is not registered (known: {', '.join(odd_gym.ENV_IDS)})")
    if args.schedules < 2 or args.robots < 0 or args.segments < 1 or args.workers < 1:
        ap.error("need --schedules >= 2 (a spread needs runs), --robots >= 0, --segments >= 1, --workers >= 1")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file, not a report folder")
    names = ["pid", *[c for c in args.controllers if c != "pid"]]
    jobs = [Job(c, s, k, args.env, args.segments) for c in names for s in range(args.schedules)
            for k in range(args.robots + 1)]
    t0 = time.perf_counter()
    rows = parallel_map(run_job, jobs, workers=args.workers)
    res = analyse(rows)
    meta = {"date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "env": args.env,
            "runs per controller": f"{res['runs']} ({args.schedules} varied schedules x {args.robots + 1} robots: "
                                   "nominal + randomised)",
            "runtime": f"{time.perf_counter() - t0:.0f} s on {args.workers} workers"}
    text = report(res, meta)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "reward_check.md").write_text(text)
    (args.out / "reward_check.json").write_text(json.dumps({"meta": meta, **res, "rows": rows}, indent=1))
    print(text)
    return 0 if targets_met(res) else 1


if __name__ == "__main__":
    sys.exit(main())
