"""Command schedules that are not in the benchmark: all four commands varying at once, drawn at random.

The paper's scenarios change one or two commands at a time; a user drives the robot with all of them at once. A
*varied* schedule (:func:`varied_scenario`) is, after the usual 1 s stand-still, ``segments`` segments of 1-2.5 s
each, every segment drawing all four commands anew: forward speed ``U(+-0.1 .. 0.5)`` m/s, lateral speed
``U(+-0.05 .. 0.3)`` m/s, yaw rate ``U(+-0.1 .. 0.8)`` rad/s and spacing rate ``U(0.02 .. 0.08)`` m/s in a direction
that keeps the reference spacing within 0.25-0.45 m (the slides' range is 0.20-0.50 m), then the 1.5 s stop.
Schedule ``k`` is drawn from seed ``k`` alone, so every policy meets the same ones (``tags = ("varied",)``).

``python -m eval.varied --policies pid lqr learned --schedules 10 --out out/varied`` runs every policy on the nominal
robot (and, with ``--robots N``, on N randomised robots of the benchmark's ranges per schedule) and writes
``varied.md`` and ``varied.csv``: per policy, the mean over schedules of each component's tracking RMSE, the mean
and peak wheel current, the share of time some wheel draws >= 10 A, battery energy, falls; and each figure's ratio
to the first policy's (the PID by default).
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np

from eval.runner import RunSpec, check_policies, run_many
from eval.timings import git_commit
from odd_gym.randomization import Randomization
from odd_gym.tasks.scenarios import SETTLE_S, STOP_S, Scenario

#: m: the reference spacing stays within this range.
D_RANGE = (0.25, 0.45)
FIGURES = ("rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot", "mean_current", "peak_current",
           "high_current_share", "energy")


def _mag(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.choice((-1.0, 1.0)) * rng.uniform(lo, hi))


def varied_scenario(seed: int, segments: int = 8, d0: float = 0.32) -> Scenario:
    """Schedule ``seed``: see the module docstring."""
    rng = np.random.default_rng([0x7A41, int(seed)])
    legs = [(SETTLE_S, (0.0, 0.0, 0.0, 0.0))]
    d = d0
    for _ in range(segments):
        dur = float(np.round(rng.uniform(1.0, 2.5), 2))
        rate = float(rng.uniform(0.02, 0.08))
        lo, hi = D_RANGE
        up_ok, down_ok = d + rate * dur <= hi, d - rate * dur >= lo
        sign = float(rng.choice((-1.0, 1.0))) if (up_ok and down_ok) else (1.0 if up_ok else -1.0)
        if not (up_ok or down_ok):
            rate = 0.0
        ddot = sign * rate
        d += ddot * dur
        cmd = (_mag(rng, 0.1, 0.5), _mag(rng, 0.05, 0.3), _mag(rng, 0.1, 0.8), ddot)
        legs.append((dur, cmd))
    legs.append((STOP_S, (0.0, 0.0, 0.0, 0.0)))
    return Scenario(name=f"varied_{seed}", title=f"varied schedule {seed}: all four commands at once", paper="",
                    segments=tuple(legs), d0=d0, tags=("varied",),
                    notes="random segments of xdot, ydot, phidot and ddot together (eval/varied.py)")


def run(policies: list[str], schedules: int, robots: int = 0, segments: int = 8, workers: int = 2,
        contact: str = "virtual") -> dict[str, dict[str, float]]:
    """Per policy the means over schedules (and robots) of :data:`FIGURES`, plus ``falls`` and ``runs``."""
    scen = [varied_scenario(k, segments) for k in range(schedules)]
    specs = [RunSpec(p, s, 0, None, contact) for p in policies for s in scen]
    ranges = Randomization()
    specs += [RunSpec(p, s, 1 + i, ranges, contact) for p in policies for s in scen for i in range(robots)]
    res = run_many(specs, workers=workers)
    out: dict[str, dict[str, float]] = {}
    for p in policies:
        mine = [r for r in res if r.policy == p]
        row = {k: float(np.mean([r.metrics[k] for r in mine])) for k in FIGURES}
        row["falls"] = float(sum(int(r.metrics["fell"]) + int(r.metrics["end_stop"]) for r in mine))
        row["runs"] = float(len(mine))
        out[p] = row
    return out


def write(out_dir: Path, figs: dict[str, dict[str, float]], meta: dict[str, str]) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    pols = list(figs)
    base = figs[pols[0]]
    with open(out_dir / "varied.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", *FIGURES, "falls", "runs"])
        for p in pols:
            w.writerow([p, *(f"{figs[p][k]:.6g}" for k in FIGURES), int(figs[p]["falls"]), int(figs[p]["runs"])])
    head = ["policy", "xdot RMSE m/s", "ydot RMSE m/s", "phidot RMSE rad/s", "ddot RMSE m/s", "mean I A", "peak I A",
            "time >= 10 A", "energy J", "falls"]
    lines = ["# Varied command schedules (eval/varied.py)", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in pols:
        r = figs[p]
        cells = [p, *(f"{r[k]:.4f}" for k in FIGURES[:4]), f"{r['mean_current']:.2f}", f"{r['peak_current']:.1f}",
                 f"{100 * r['high_current_share']:.1f} %", f"{r['energy']:.0f}",
                 f"{int(r['falls'])}/{int(r['runs'])}"]
        lines.append("| " + " | ".join(cells) + " |")
    if len(pols) > 1:
        lines += ["", f"Ratios to {pols[0]}:", "", "| policy | " + " | ".join(FIGURES) + " |",
                  "|" + "---|" * (len(FIGURES) + 1)]
        for p in pols[1:]:
            cells = [f"{figs[p][k] / base[k]:.2f}" if base[k] else "-" for k in FIGURES]
            lines.append(f"| {p} | " + " | ".join(cells) + " |")
    path = out_dir / "varied.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.varied", description=__doc__.splitlines()[0])
    ap.add_argument("--policies", nargs="+", default=["pid", "learned"], help="names or files (first: the baseline)")
    ap.add_argument("--schedules", type=int, default=10, help="varied schedules (seeds 0 .. N-1)")
    ap.add_argument("--segments", type=int, default=8, help="segments per schedule (1-2.5 s each)")
    ap.add_argument("--robots", type=int, default=0, help="randomised robots per schedule besides the nominal one")
    ap.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("out/varied"))
    args = ap.parse_args(argv)
    if args.schedules < 1 or args.robots < 0 or args.segments < 1 or args.workers < 1:
        ap.error("need --schedules >= 1, --robots >= 0, --segments >= 1 and --workers >= 1")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file, not a report folder")
    check_policies(ap, args.policies)  # fail here, not in a worker
    t0 = time.perf_counter()
    figs = run(args.policies, args.schedules, args.robots, args.segments, args.workers, args.contact)
    meta = {"date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "commit": git_commit(),
            "schedules": f"{args.schedules} x {args.segments} segments, {args.robots} randomised robots each",
            "contact model": args.contact, "runtime": f"{time.perf_counter() - t0:.0f} s on {args.workers} workers"}
    path = write(args.out, figs, meta)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
