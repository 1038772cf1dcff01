"""Sweeps on Ray Tune: N seeds (x grid points) of a training config, each trained, exported and benchmarked in
parallel; the figures with their spread and 95 % confidence intervals over the seeds.

    python -m eval.sweep --config train/configs/sac.yaml --seeds 1 2 3 --out out/sweep/sac
    python -m eval.sweep --config train/configs/ppo.yaml --seeds 1 2 --grid env.pushes.rate=0.3,0.5 \\
        --set total_timesteps=500000 --bench "--quick --scenarios a_square,d_circle_y"
    python -m eval.sweep ... --address ray://HEAD:10001        # a Ray cluster instead of this machine

Every trial (one per seed x grid point, scheduled by Ray Tune with ``--cpus-per-trial`` CPUs each) runs in its
folder ``OUT/trials/<name>/`` what a user would run by hand, as subprocesses (isolated from Ray's worker process):

1. ``python -m train.ppo --config C --out run --no-final-eval --set seed=S progress=false <--set ...> <grid point>``;
2. ``python -m eval.benchmark --policies pid run/export/learned.onnx --out bench --no-plots --no-progress <--bench>``

and reports :func:`figures` of the benchmark's ``summary.csv`` and ``push.csv`` (the learned policy's figures and
their ratios to the PID's, the targets' terms). The driver then writes ``OUT/trials.csv`` (one row per trial) and,
per grid point and figure, n, mean, std (ddof 1) and the 95 % CI of the mean (Student t, n - 1 degrees of freedom;
needs n >= 2) to ``OUT/sweep.csv`` and ``OUT/sweep.md`` (:func:`summarize`). Failed trials are listed, not counted.

Locally Ray starts quietly with ``--num-cpus`` (default 2) and no dashboard. On a cluster (``--address``) this
repository is shipped to the workers as Ray's ``working_dir`` and each trial's folder lives on the node that ran it;
the figures come back to the driver.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import logging
import math
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from train import config as train_config

# Set before ray is first imported (in run_sweep): they keep it quiet.
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_DEDUP_LOGS", "0")
os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")

ROOT = Path(__file__).resolve().parent.parent
#: The figures :func:`figures` reports, in table order (learned policy L, PID P, over the benchmark's scenarios
#: other than ``stand``; ``_ratio``: L / P of the scenario means; ``_worst_ratio``: the largest per-scenario L / P).
FIGURES = (
    "lin_rmse", "lin_rmse_ratio", "rmse_xdot_ratio", "rmse_ydot_ratio", "rmse_phidot_ratio", "rmse_ddot_ratio",
    "rmse_worst_ratio", "energy_worst_ratio", "falls", "push_min_Ns", "push_min_ratio", "robust_success",
    "robust_success_pid", "train_wall_s",
)


# =============================================================================================
# Figures of one benchmark folder, and their statistics over seeds
# =============================================================================================
def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and np.isfinite(a) else math.nan


def figures(bench: Path, learned: str | None = None) -> dict[str, float]:
    """The learned policy's figures (and their ratios to the PID's) in a benchmark folder (``summary.csv``,
    ``push.csv``). ``learned``: its name in the tables (default: the one policy that is not ``pid``)."""
    rows = list(csv.DictReader(open(bench / "summary.csv", newline="")))
    names = sorted({r["policy"] for r in rows} - {"pid"})
    learned = learned or (names[0] if len(names) == 1 else None)
    if learned is None or not any(r["policy"] == "pid" for r in rows):
        raise ValueError(f"{bench}: expected the PID and one other policy, got {sorted({r['policy'] for r in rows})}")
    by = {(r["policy"], r["scenario"]): r for r in rows}
    scen = [s for (p, s) in by if p == "pid" and s != "stand"] or ["stand"]

    def col(pol: str, key: str) -> np.ndarray:
        return np.array([_num(by[(pol, s)].get(key)) for s in scen])

    out: dict[str, float] = {}
    lin = {p: np.hypot(col(p, "rmse_xdot"), col(p, "rmse_ydot")) for p in (learned, "pid")}
    out["lin_rmse"] = float(np.mean(lin[learned]))
    out["lin_rmse_ratio"] = _ratio(out["lin_rmse"], float(np.mean(lin["pid"])))
    worst = []
    for c in ("xdot", "ydot", "phidot", "ddot"):
        a, b = col(learned, f"rmse_{c}"), col("pid", f"rmse_{c}")
        out[f"rmse_{c}_ratio"] = _ratio(float(np.mean(a)), float(np.mean(b)))
        worst += [_ratio(x, y) for x, y in zip(a, b, strict=True) if y > 1e-3 * max(1e-12, float(np.max(b)))]
    out["rmse_worst_ratio"] = float(np.nanmax(worst)) if worst else math.nan
    e = [_ratio(x, y) for x, y in zip(col(learned, "energy"), col("pid", "energy"), strict=True)]
    out["energy_worst_ratio"] = float(np.nanmax(e)) if e else math.nan
    out["falls"] = float(np.nansum(col(learned, "fell")))
    push = bench / "push.csv"
    if push.is_file():
        pr = list(csv.DictReader(open(push, newline="")))
        pmin = {p: min((_num(r["survived_Ns"]) for r in pr if r["policy"] == p), default=math.nan)
                for p in (learned, "pid")}
        out["push_min_Ns"], out["push_min_ratio"] = pmin[learned], _ratio(pmin[learned], pmin["pid"])
    else:
        out["push_min_Ns"] = out["push_min_ratio"] = math.nan
    for p, key in ((learned, "robust_success"), ("pid", "robust_success_pid")):
        n = np.nansum([_num(by[(p, s)].get("robust_n")) for s in scen])
        k = np.nansum([_num(by[(p, s)].get("robust_successes")) for s in scen])
        out[key] = float(k / n) if n > 0 else math.nan
    return out


def summarize(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """n, mean, std (ddof 1) and the ``level`` confidence interval of the mean (Student t, n - 1 dof) of the finite
    values; std and CI are NaN below 2 values."""
    v = np.array([x for x in values if np.isfinite(x)], dtype=float)
    n = len(v)
    mean = float(np.mean(v)) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "std": math.nan, "ci_lo": math.nan, "ci_hi": math.nan}
    std = float(np.std(v, ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "std": std, "ci_lo": mean - half, "ci_hi": mean + half}


# =============================================================================================
# A trial
# =============================================================================================
@dataclass(frozen=True)
class Trial:
    """One training + benchmark: ``group`` names the grid point (its overrides), ``seed`` the training seed."""

    name: str
    group: str
    seed: int
    config: str
    overrides: tuple[str, ...]
    bench_args: tuple[str, ...]
    out: str
    bench_workers: int = 1
    timeout_s: float | None = None


def _run(cmd: list[str], log: Path, cwd: Path, timeout: float | None) -> None:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "osmesa"), OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(cwd), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    with open(log, "w") as f:
        r = subprocess.run(cmd, cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT, timeout=timeout)
    if r.returncode != 0:
        tail = log.read_text().strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"{shlex.join(cmd[1:4])} exited {r.returncode} ({log}): {tail[0]}")


def run_trial(t: Trial) -> dict[str, float]:
    """Train, export and benchmark one trial in ``t.out``; its figures."""
    root = Path(__file__).resolve().parent.parent  # the copy this process imported (Ray's working_dir on a cluster)
    out = Path(t.out)
    out.mkdir(parents=True, exist_ok=True)
    run, bench = out / "run", out / "bench"
    t0 = time.perf_counter()
    _run([sys.executable, "-m", "train.ppo", "--config", t.config, "--out", str(run), "--no-final-eval",
          "--set", f"seed={t.seed}", "progress=false", *t.overrides], out / "train.log", root, t.timeout_s)
    train_wall = time.perf_counter() - t0
    _run([sys.executable, "-m", "eval.benchmark", "--policies", "pid", str(run / "export" / "learned.onnx"),
          "--out", str(bench), "--no-plots", "--no-progress", "--workers", str(t.bench_workers), *t.bench_args],
         out / "bench.log", root, t.timeout_s)
    return dict(figures(bench), train_wall_s=train_wall)


def _trainable(config: dict[str, Any]) -> None:
    from ray import tune  # noqa: PLC0415 (ray is heavy, ~2 s: loaded only by a sweep that runs, not by a refusal)

    t = Trial(**{k: tuple(v) if isinstance(v, list) else v for k, v in config["trial"].items()})
    tune.report(run_trial(t))


def make_trials(config: str, seeds: Sequence[int], grid: Sequence[str], overrides: Sequence[str],
                bench_args: Sequence[str], out: Path, bench_workers: int = 1,
                timeout_s: float | None = None) -> list[Trial]:
    """Seeds x the cartesian product of ``grid`` items ``key=v1,v2,...``."""
    axes = []
    for g in grid:
        key, eq, values = g.partition("=")
        if not eq or not key or not values:
            raise ValueError(f"--grid {g}: expected KEY=V1,V2,... e.g. sac.gamma=0.98,0.99")
        axes.append([f"{key}={v}" for v in values.split(",")])
    trials = []
    for point in itertools.product(*axes) if axes else [()]:
        group = " ".join(point) or "base"
        slug = re.sub(r"[^A-Za-z0-9_.=-]+", "_", "_".join(point)) or "base"
        for s in seeds:
            name = f"{slug}_seed{s}"
            trials.append(Trial(name=name, group=group, seed=int(s), config=str(Path(config).resolve()),
                                overrides=(*overrides, *point), bench_args=tuple(bench_args),
                                out=str((out / "trials" / name).resolve()), bench_workers=bench_workers,
                                timeout_s=timeout_s))
    return trials


# =============================================================================================
# The sweep: Ray Tune, then the tables
# =============================================================================================
@dataclass
class SweepResult:
    trials: list[tuple[Trial, dict[str, float]]] = field(default_factory=list)
    failed: list[tuple[Trial, str]] = field(default_factory=list)


def run_sweep(trials: list[Trial], out: Path, *, address: str | None = None, num_cpus: int = 2,
              cpus_per_trial: float = 1.0) -> SweepResult:
    """Run ``trials`` on Ray Tune (a local Ray, or the cluster at ``address``); collect their figures."""
    import ray  # noqa: PLC0415 (ray is heavy, ~2 s: a refused sweep answers before it loads)
    from ray import tune  # noqa: PLC0415 (same)

    out.mkdir(parents=True, exist_ok=True)
    quiet = dict(logging_level=logging.ERROR, log_to_driver=False, configure_logging=True)
    if address:
        excludes = [".git", ".venv", "runs", "out", "reports", "**/__pycache__"]
        ray.init(address=address, runtime_env={"working_dir": str(ROOT), "excludes": excludes}, **quiet)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}},
                 **quiet)
    try:
        tuner = tune.Tuner(
            tune.with_resources(_trainable, {"cpu": cpus_per_trial}),
            param_space={"trial": tune.grid_search([asdict(t) for t in trials])},
            run_config=tune.RunConfig(name="ray", storage_path=str((out / "ray").resolve()), verbose=0),
        )
        grid = tuner.fit()
    finally:
        ray.shutdown()
    res = SweepResult()
    for r in grid:
        t = Trial(**{k: tuple(v) if isinstance(v, list) else v for k, v in r.config["trial"].items()})
        if r.error is not None:
            res.failed.append((t, str(r.error).strip().splitlines()[-1][:300]))
        else:
            res.trials.append((t, {k: float(r.metrics[k]) for k in FIGURES if k in r.metrics}))
    order = {t.name: i for i, t in enumerate(trials)}
    res.trials.sort(key=lambda x: order[x[0].name])
    res.failed.sort(key=lambda x: order[x[0].name])
    return res


def _fmt(x: float, nd: int = 3) -> str:
    return "–" if not np.isfinite(x) else f"{x:.{nd}f}"


def write_tables(res: SweepResult, out: Path, header: Sequence[str] = ()) -> tuple[Path, Path, Path]:
    """``trials.csv``, ``sweep.csv`` (group, figure, n, mean, std, ci95_lo, ci95_hi) and ``sweep.md``."""
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "group", "seed", *FIGURES])
        for t, fig in res.trials:
            w.writerow([t.name, t.group, t.seed, *(fig.get(k, math.nan) for k in FIGURES)])
    groups = list(dict.fromkeys(t.group for t, _ in res.trials))
    table = {(g, k): summarize([fig.get(k, math.nan) for t, fig in res.trials if t.group == g])
             for g in groups for k in FIGURES}
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["group", "figure", "n", "mean", "std", "ci95_lo", "ci95_hi"])
        for (g, k), s in table.items():
            w.writerow([g, k, s["n"], s["mean"], s["std"], s["ci_lo"], s["ci_hi"]])
    lines = ["# Sweep", "", *header, ""]
    for g in groups:
        seeds = [t.seed for t, _ in res.trials if t.group == g]
        lines += [f"## {g} (seeds {', '.join(map(str, seeds))})", "",
                  "| figure | n | mean | std | 95 % CI | per seed |", "|---|---|---|---|---|---|"]
        for k in FIGURES:
            s = table[(g, k)]
            per = ", ".join(_fmt(fig.get(k, math.nan)) for t, fig in res.trials if t.group == g)
            ci = f"[{_fmt(s['ci_lo'])}, {_fmt(s['ci_hi'])}]" if s["n"] >= 2 else "–"
            lines.append(f"| {k} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['std'])} | {ci} | {per} |")
        lines.append("")
    if res.failed:
        lines += ["## Failed trials", ""] + [f"- {t.name}: {err}" for t, err in res.failed] + [""]
    (out / "sweep.md").write_text("\n".join(lines))
    return out / "trials.csv", out / "sweep.csv", out / "sweep.md"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "train/configs/sac.yaml", help="training config")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="training seeds (default 1 2 3)")
    ap.add_argument("--grid", nargs="*", action="extend", default=[], metavar="KEY=V1,V2",
                    help="config values to sweep (cartesian product, each point x every seed)")
    ap.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE",
                    help="overrides for every trial (repeatable)")
    ap.add_argument("--bench", default="--quick", help="eval.benchmark arguments (default: --quick)")
    ap.add_argument("--bench-workers", type=int, default=1, help="benchmark processes per trial (default 1)")
    ap.add_argument("--out", type=Path, default=Path("out/sweep"), help="sweep folder (default out/sweep)")
    ap.add_argument("--address", default=None, help="a Ray cluster (ray://HOST:PORT or auto); default: local")
    ap.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray (default 2)")
    ap.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs Ray reserves per trial (default 1)")
    ap.add_argument("--trial-timeout", type=float, default=None, help="s per subprocess of a trial (default none)")
    args = ap.parse_args(argv)

    try:
        for g in make_trials(str(args.config), args.seeds[:1], args.grid, args.set, [], args.out):
            train_config.load(args.config, list(g.overrides))
        trials = make_trials(str(args.config), args.seeds, args.grid, args.set, shlex.split(args.bench), args.out,
                             args.bench_workers, args.trial_timeout)
    except (ValueError, OSError) as exc:
        print(f"eval.sweep: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = run_sweep(trials, args.out, address=args.address, num_cpus=args.num_cpus,
                    cpus_per_trial=args.cpus_per_trial)
    wall = time.perf_counter() - t0
    where = args.address or f"local Ray, {args.num_cpus} CPUs"
    header = [f"`{shlex.join(['python', '-m', 'eval.sweep', *(argv if argv is not None else sys.argv[1:])])}`",
              "", f"{len(res.trials)} trials done, {len(res.failed)} failed, {wall:.0f} s ({where}); benchmark "
              f"`{args.bench}`. Figures of the learned policy; `_ratio`: learned / PID (see eval/sweep.py)."]
    paths = write_tables(res, args.out, header)
    print(f"{len(res.trials)}/{len(trials)} trials in {wall:.0f} s; tables: {', '.join(map(str, paths))}")
    return 0 if not res.failed else 1


if __name__ == "__main__":
    sys.exit(main())
