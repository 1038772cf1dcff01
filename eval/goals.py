"""The learned policy's goals (issue 11) from a benchmark folder, each figure against its target, met or not.

    python -m eval.goals out/benchmark [--policy learned] [--baseline pid] [--also lqr]

From ``summary.csv`` and ``push.csv`` of ``python -m eval.benchmark`` (nominal rows of the paper scenarios, the
randomised successes, the push series):

* tracking, per component c of xdot, ydot, phidot, ddot: the mean over the paper scenarios of the RMSE against
  the baseline's mean (target <= 1.0) and the largest per-scenario ratio (target <= 1.1);
* xdot's excess over the floor no controller can beat (:func:`eval.limits.xdot_rmse_bound`), mean over the paper
  scenarios, against the baseline's (target <= the baseline's);
* the smallest push survived over +-x and +-y against the baseline's (target >= 1.5);
* battery energy, the largest per-scenario ratio over all scenarios (target <= 1.5); the standing scenario's mean
  current (target <= 1.5 x); slide end stops (nominal runs; target none);
* randomised success (target >= the baseline's).

``--also`` adds the same figures of another policy (e.g. the LQR) beside them, with the learned policy's ratio to it.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from eval.limits import pitch_plant, xdot_rmse_bound
from odd_gym.tasks import scenarios as sc

PAPER = [n for n, s in sc.SCENARIOS.items() if "paper" in s.tags]
COMPONENTS = ("xdot", "ydot", "phidot", "ddot")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _f(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def figures(bench: Path, policy: str) -> dict[str, float]:
    """The raw figures of ``policy`` in the benchmark folder ``bench``."""
    rows = [r for r in _rows(bench / "summary.csv") if r["policy"] == policy]
    if not rows:
        raise ValueError(f"{bench}: no rows of policy {policy!r}")
    by = {r["scenario"]: r for r in rows}
    paper = [by[n] for n in PAPER if n in by]
    tau = pitch_plant().tau
    out: dict[str, float] = {"n_paper": float(len(paper))}
    for c in COMPONENTS:
        out[f"rmse_{c}"] = float(np.mean([_f(r[f"rmse_{c}"]) for r in paper]))
        for r in paper:
            out[f"rmse_{c}:{r['scenario']}"] = _f(r[f"rmse_{c}"])
    out["xdot_excess"] = float(np.mean([_f(r["rmse_xdot"]) - xdot_rmse_bound(sc.SCENARIOS[r["scenario"]], tau)
                                        for r in paper]))
    for r in rows:
        out[f"energy:{r['scenario']}"] = _f(r["energy"])
    if "stand" in by:
        out["stand_mean_current"] = _f(by["stand"].get("mean_current", "nan"))
        out["stand_peak_current"] = _f(by["stand"]["peak_current"])
    out["end_stops"] = float(sum(int(_f(r["end_stop"]) > 0) for r in rows))
    out["falls"] = float(sum(int(_f(r["fell"]) > 0) for r in rows))
    succ = [(_f(r.get("robust_successes", "nan")), _f(r.get("robust_n", "nan"))) for r in rows]
    succ = [(s, n) for s, n in succ if math.isfinite(n) and n > 0]
    out["robust_successes"] = float(sum(s for s, _ in succ)) if succ else float("nan")
    out["robust_runs"] = float(sum(n for _, n in succ)) if succ else float("nan")
    push = bench / "push.csv"
    if push.is_file():
        vals = {r["direction"]: _f(r["survived_Ns"]) for r in _rows(push) if r["policy"] == policy}
        if vals:
            out["push_min"] = min(vals.values())
            for k, v in vals.items():
                out[f"push:{k}"] = v
    return out


def goals(a: dict[str, float], b: dict[str, float]) -> list[tuple[str, str, str, str, bool]]:
    """(goal, policy, baseline, ratio or value, met) rows of ``a`` against the baseline ``b``."""
    out = []
    for c in COMPONENTS:
        r = a[f"rmse_{c}"] / b[f"rmse_{c}"]
        out.append((f"{c} RMSE, mean over paper scenarios (<= 1.0x)", f"{a[f'rmse_{c}']:.4f}",
                    f"{b[f'rmse_{c}']:.4f}", f"{r:.3f}x", r <= 1.0))
        per = {k.split(":")[1]: a[k] / b[k] for k in a if k.startswith(f"rmse_{c}:") and b.get(k)}
        worst = max(per, key=per.get)
        out.append((f"{c} RMSE, worst paper scenario (<= 1.1x)", f"{a[f'rmse_{c}:{worst}']:.4f}",
                    f"{b[f'rmse_{c}:{worst}']:.4f}", f"{per[worst]:.2f}x ({worst})", per[worst] <= 1.1))
    out.append(("xdot excess over the floor, mean (<= baseline's)", f"{a['xdot_excess']:.4f}",
                f"{b['xdot_excess']:.4f}", f"{a['xdot_excess'] / b['xdot_excess']:.2f}x",
                a["xdot_excess"] <= b["xdot_excess"]))
    if "push_min" in a and "push_min" in b:
        r = a["push_min"] / b["push_min"]
        dirs = " ".join(f"{d} {a.get(f'push:{d}', float('nan')):g}" for d in ("+x", "-x", "+y", "-y"))
        out.append(("smallest push survived, +-x +-y (>= 1.5x)", f"{a['push_min']:g} N s ({dirs})",
                    f"{b['push_min']:g} N s", f"{r:.2f}x", r >= 1.5))
    en = {k.split(":")[1]: a[k] / b[k] for k in a if k.startswith("energy:") and b.get(k)}
    worst = max(en, key=en.get)
    out.append(("battery energy, worst scenario (<= 1.5x)", f"{a[f'energy:{worst}']:.1f} J",
                f"{b[f'energy:{worst}']:.1f} J", f"{en[worst]:.2f}x ({worst})", en[worst] <= 1.5))
    if "stand_mean_current" in a and b.get("stand_mean_current"):
        r = a["stand_mean_current"] / b["stand_mean_current"]
        out.append(("standing mean current (<= 1.5x)", f"{a['stand_mean_current']:.2f} A "
                    f"(peak {a['stand_peak_current']:.1f})", f"{b['stand_mean_current']:.2f} A "
                    f"(peak {b['stand_peak_current']:.1f})", f"{r:.2f}x", r <= 1.5))
    out.append(("slide end stops, nominal runs (none)", f"{int(a['end_stops'])}", f"{int(b['end_stops'])}", "-",
                a["end_stops"] == 0))
    if math.isfinite(a["robust_runs"]) and math.isfinite(b["robust_runs"]):
        out.append(("randomised success (>= baseline's)", f"{int(a['robust_successes'])}/{int(a['robust_runs'])}",
                    f"{int(b['robust_successes'])}/{int(b['robust_runs'])}", "-",
                    a["robust_successes"] / a["robust_runs"] >= b["robust_successes"] / b["robust_runs"]))
    return out


def table(rows: list[tuple[str, str, str, str, bool]], policy: str, baseline: str) -> str:
    lines = [f"| goal | {policy} | {baseline} | ratio | met |", "|---|---|---|---|---|"]
    lines += [f"| {g} | {a} | {b} | {r} | {'yes' if ok else '**no**'} |" for g, a, b, r, ok in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.goals", description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path, help="a benchmark output folder (summary.csv, push.csv)")
    ap.add_argument("--policy", default="learned")
    ap.add_argument("--baseline", default="pid")
    ap.add_argument("--also", nargs="*", default=[], help="further baselines to compare the policy with (e.g. lqr)")
    args = ap.parse_args(argv)
    try:
        a = figures(args.bench, args.policy)
        print(table(goals(a, figures(args.bench, args.baseline)), args.policy, args.baseline))
        for other in args.also:
            print()
            print(table(goals(a, figures(args.bench, other)), args.policy, other))
    except (ValueError, OSError, KeyError) as exc:
        print(f"eval.goals: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
