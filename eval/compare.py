"""The learned policy's goal figures from benchmark reports, and the training-curve figure.

    python -m eval.compare out/bench_learned [out/bench_learned_rollers ...]   # ratios learned / PID
    python -m eval.compare --curve runs/NAME --png docs/img/training_curve.png [--pid-lin-rmse X]

Tracking error ("RMSE averaged over scenarios"): per paper scenario (tag ``paper``) the linear-velocity RMSE
``sqrt(rmse_xdot^2 + rmse_ydot^2)`` (m/s), averaged over the scenarios; the per-component means too. Push: the
smallest survived impulse over the four directions (``min``), and the mean. Success: randomised runs completed.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from odd_gym.tasks import scenarios as sc

PAPER = [n for n, s in sc.SCENARIOS.items() if "paper" in s.tags]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def figures(bench: Path) -> dict[str, dict[str, float]]:
    """Per policy: lin_rmse, rmse_<c> means over the paper scenarios present, falls, robust successes, push."""
    out: dict[str, dict[str, float]] = {}
    for r in _rows(bench / "summary.csv"):
        if r["scenario"] not in PAPER:
            continue
        f = out.setdefault(r["policy"], {"n": 0, "lin_rmse": 0.0, "rmse_xdot": 0.0, "rmse_ydot": 0.0,
                                         "rmse_phidot": 0.0, "rmse_ddot": 0.0, "falls": 0, "succ": 0, "runs": 0})
        f["n"] += 1
        f["lin_rmse"] += math.hypot(float(r["rmse_xdot"]), float(r["rmse_ydot"]))
        for c in ("xdot", "ydot", "phidot", "ddot"):
            f[f"rmse_{c}"] += float(r[f"rmse_{c}"])
        f["falls"] += int(float(r["fell"]))
        if r.get("robust_n") not in (None, "", "nan"):
            f["succ"] += int(float(r["robust_successes"]))
            f["runs"] += int(float(r["robust_n"]))
    for f in out.values():
        for k in ("lin_rmse", "rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot"):
            f[k] /= max(1, f["n"])
        f["success_rate"] = f["succ"] / f["runs"] if f["runs"] else float("nan")
    push = bench / "push.csv"
    if push.exists():
        for r in _rows(push):
            f = out.setdefault(r["policy"], {})
            f.setdefault("push", {})[r["direction"]] = float(r["survived_Ns"])
        for f in out.values():
            if "push" in f:
                f["push_min"] = min(f["push"].values())
                f["push_mean"] = sum(f["push"].values()) / len(f["push"])
    return out


def ratios(figs: dict[str, dict[str, float]], policy: str, baseline: str = "pid") -> dict[str, float]:
    a, b = figs[policy], figs[baseline]
    out = {k: a[k] / b[k] for k in ("lin_rmse", "rmse_xdot", "rmse_ydot", "rmse_phidot", "rmse_ddot")
           if b.get(k)}
    for k in ("push_min", "push_mean"):
        if k in a and b.get(k):
            out[k] = a[k] / b[k]
    return out


def plot_curve(run: Path, png: Path, pid_lin_rmse: float | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _rows(run / "curve.csv")
    t = [float(r["wall_s"]) / 60 for r in rows]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    a1.plot(t, [float(r["ep_return"]) for r in rows], "o-", ms=3)
    a1.set_ylabel("mean episode return")
    a1b = a1.twinx()
    a1b.plot(t, [float(r["ep_len"]) / 200 for r in rows], "--", color="gray", lw=1)
    a1b.set_ylabel("episode length s (dashed)")
    a2.plot(t, [float(r["lin_rmse"]) for r in rows], "o-", ms=3, color="C1", label="learned (deterministic)")
    if pid_lin_rmse:
        a2.axhline(pid_lin_rmse, color="k", ls=":", label="tuned PID")
    a2.set_ylabel("lin. velocity RMSE m/s\n(a_square, d_circle_y, nominal)")
    a2.set_xlabel("training wall-clock (min, 2 CPU cores)")
    a2.set_ylim(0, min(0.6, max(float(r["lin_rmse"]) for r in rows) * 1.1))
    a2.legend()
    import yaml

    algo = str(yaml.safe_load((run / "config.yaml").read_text()).get("algo", "ppo")).upper()
    fig.suptitle(f"{algo} on ODD-v0: {run.name}")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", nargs="*", type=Path, help="benchmark output folders (summary.csv, push.csv)")
    ap.add_argument("--policy", default=None, help="the policy column to compare with pid (default: the other one)")
    ap.add_argument("--curve", type=Path, default=None, help="a train.ppo run folder (curve.csv)")
    ap.add_argument("--png", type=Path, default=Path("docs/img/training_curve.png"))
    ap.add_argument("--pid-lin-rmse", type=float, default=None)
    args = ap.parse_args(argv)
    for b in args.bench:
        figs = figures(b)
        pol = args.policy or next(p for p in figs if p != "pid")
        print(f"== {b}")
        for p in ("pid", pol):
            f = figs[p]
            print(f"  {p}: lin_rmse {f['lin_rmse']:.4f}  xdot {f['rmse_xdot']:.4f} ydot {f['rmse_ydot']:.4f} "
                  f"phidot {f['rmse_phidot']:.4f} ddot {f['rmse_ddot']:.4f}  nominal falls {f['falls']}  "
                  f"randomised success {f['succ']}/{f['runs']}  push {f.get('push', {})}")
        print("  ratios learned/pid:", {k: round(v, 3) for k, v in ratios(figs, pol).items()})
    if args.curve:
        plot_curve(args.curve, args.png, args.pid_lin_rmse)
        print("wrote", args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
