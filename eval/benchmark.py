"""The ODD Gym benchmark: controllers on the paper's experiments (section VI) and more.

``python -m eval.benchmark`` (console script ``odd-benchmark``) runs every policy on every scenario with the nominal
robot (seed ``--seed``; logged and plotted), on ``--seeds`` randomised robots per scenario (seeds ``--seed`` + 1 ..
``--seed`` + N, the same for every policy) and the push-recovery test, and writes ``report.md``, CSVs and plots into
``--out``. The episodes run on the batched plant: each of ``--workers`` processes steps its share of them together on
one vector env of ``--slots`` robots (:func:`eval.runner.run_jobs`; every robot has its own policy object and
schedule; the numbers are the single env's to the last bit, tests/test_benchmark.py). Deterministic given the seeds.
It prints, and the report records, its wall clock and the machine's load. See ``docs/benchmark.md``.

Examples::

    python -m eval.benchmark                                # PID, LQR, learned, all scenarios, 20 seeds, push
    python -m eval.benchmark --quick --scenarios a_square,c_circle_x
    python -m eval.benchmark --policies pid path/to/policy.onnx --seeds 50 --out out/cmp
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import odd_gym
from eval.push import DIRECTIONS, PushSpec, common_impulses, search_program, series_program
from eval.runner import DEFAULT_SLOTS, RunSpec, check_policies, nominal_params, run_jobs, run_program
from eval.timings import git_commit
from odd_gym.model.solver import DEFAULT_SOLVER, SOLVERS
from odd_gym.model.solver import describe as solver_label
from odd_gym.randomization import Randomization
from odd_gym.tasks import scenarios as _scenarios
from policies.learned import SHIPPED_PATH

DEFAULT_SEEDS = 20
QUICK_SEEDS = 3


@dataclass(frozen=True)
class BenchmarkConfig:
    policies: tuple[str, ...] = ("pid",)
    scenarios: tuple[str, ...] = ("all",)
    robust_scenarios: tuple[str, ...] = ("all",)
    seeds: int = DEFAULT_SEEDS
    seed: int = 0
    contact: str = "virtual"
    workers: int = 2
    slots: int = DEFAULT_SLOTS
    """robots per worker's vector env."""
    push: bool = True
    quick: bool = False
    plots: bool = True
    progress: bool = True
    robot: str | None = None
    """the simulated robot: a profile (``default``, ``realistic``) or a params YAML; None: the default robot."""
    randomization: str = "default"
    """``default`` (the benchmark's ranges) or ``extended`` (plus the built robot's imperfections)."""
    solver: str | None = None
    """contact-solver settings: a physics version (``v1``, ODD-v1's, the default; ``v0``, ODD-v0's)."""
    latency: int = 0
    """control periods (5 ms) the robot's command path delays every policy's actions by (0: none)."""


def _default_policies() -> tuple[str, ...]:
    return ("pid", "lqr", "learned") if SHIPPED_PATH.is_file() else ("pid", "lqr")


#: The PID, the LQR, and the shipped learned policy when the repository has one.
DEFAULT_POLICIES = _default_policies()


def _program(job: Any, dt: float) -> Any:
    """A benchmark job as the batched runner's program: a run (:class:`RunSpec`), a push search
    (:class:`PushSpec`) or a push series (``(PushSpec, impulse N s)``)."""
    if isinstance(job, RunSpec):
        return run_program(job, dt)
    if isinstance(job, PushSpec):
        return search_program(job, dt)
    return series_program(job[0], job[1], dt)


def load_text() -> str:
    """The machine's load now: the 1-minute load average over the CPUs it has (what the time was measured on)."""
    try:
        load = f"load average {os.getloadavg()[0]:.1f}"
    except OSError:
        load = "load average unknown"
    return f"{load} on {os.cpu_count()} CPU(s)"


def build_tasks(cfg: BenchmarkConfig) -> tuple[list[RunSpec], list[RunSpec], list[PushSpec]]:
    """(nominal, randomised, push) job lists."""
    scen = _scenarios.get(list(cfg.scenarios))
    rscen = [s for s in _scenarios.get(list(cfg.robust_scenarios)) if s in scen]
    ranges = _ranges(cfg.randomization)
    lat = cfg.latency
    nominal = [RunSpec(p, s, cfg.seed, None, cfg.contact, keep_log=True, robot=cfg.robot, solver=cfg.solver,
                       latency=lat) for s in scen for p in cfg.policies]
    robust = [RunSpec(p, s, cfg.seed + 1 + i, ranges, cfg.contact, robot=cfg.robot, solver=cfg.solver, latency=lat)
              for s in rscen for i in range(cfg.seeds) for p in cfg.policies]
    pushes = []
    if cfg.push:
        kw = {"step": 2.0, "refine": 1, "observe_s": 2.0} if cfg.quick else {}
        pushes = [PushSpec(p, d, seed=cfg.seed, contact=cfg.contact, robot=cfg.robot, solver=cfg.solver,
                           latency=cfg.latency, **kw) for p in cfg.policies for d in DIRECTIONS]
    return nominal, robust, pushes


def _ranges(name: str) -> Randomization:
    if name == "default":
        return Randomization()
    if name == "extended":
        return Randomization.extended()
    raise ValueError(f"randomization must be 'default' or 'extended', got {name!r}")


def run_benchmark(cfg: BenchmarkConfig, out: Path, progress: Callable[[int], Any] | None = None) -> Path:
    """Run the benchmark described by ``cfg``; write the report into ``out``; return the path of report.md.
    ``progress``: given the number of episode jobs, returns a tqdm-like object (``update(n)``, ``close()``) used
    instead of the bar of ``cfg.progress`` (:mod:`eval.pipeline`'s one bar across its phases)."""
    from eval.report import write_report  # noqa: PLC0415 (eval.report loads matplotlib)

    odd_gym.use_headless_gl()
    t0 = time.perf_counter()
    load0 = load_text()
    nominal, robust, pushes = build_tasks(cfg)
    runs = sorted(robust + nominal, key=lambda r: -r.scenario.duration)  # stable: the order within a length kept
    jobs: list[Any] = [*pushes, *runs]  # longest first: the searches, then the runs by length
    order = {id(j): i for i, j in enumerate(jobs)}
    bar = None
    if progress is not None:
        bar = progress(len(jobs))
    elif cfg.progress:
        from tqdm import tqdm  # noqa: PLC0415 (tqdm: only with a progress bar)

        bar = tqdm(total=len(jobs), desc="benchmark", unit="run", file=sys.stderr)
    try:
        results = run_jobs(jobs, _program, cfg.contact, cfg.solver, workers=cfg.workers, slots=cfg.slots,
                           progress=bar)
    finally:
        if bar is not None:
            bar.close()
    push_res = results[: len(pushes)]
    rob_res = [results[order[id(r)]] for r in robust]
    nom_res = [results[order[id(r)]] for r in nominal]
    series = []
    if push_res and cfg.plots:  # each policy on the same push per direction: the largest one all survived
        common = common_impulses(push_res)
        # one short episode each: one vector env of that many robots, in this process (no workers to start)
        series = run_jobs([(spec, common[spec.direction]) for spec in pushes], _program, cfg.contact, cfg.solver,
                          workers=1, slots=len(pushes))
    elapsed = time.perf_counter() - t0
    load1 = load_text()
    scen = _scenarios.get(list(cfg.scenarios))
    dt = 0.005
    meta = {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": git_commit(),
        "policies": ", ".join(cfg.policies),
        "scenarios": ", ".join(s.name for s in scen),
        "contact model": cfg.contact,
        "contact solver": solver_label(cfg.solver),
        **({"robot": cfg.robot} if cfg.robot is not None else {}),
        **({"randomisation": cfg.randomization} if cfg.randomization != "default" else {}),
        **({"action latency": f"{cfg.latency} control period(s) of 5 ms (policies.latency.DelayedActions)"}
           if cfg.latency else {}),
        "nominal seed": cfg.seed,
        "randomised seeds per scenario": (f"{cfg.seeds} ({cfg.seed + 1} .. {cfg.seed + cfg.seeds})"
                                          if robust else "none"),
        "runs": f"{len(nominal)} nominal, {len(robust)} randomised, {len(pushes)} push series"
                + (" (quick)" if cfg.quick else ""),
        "runtime": "",  # stamped below, once the tables and figures are written too
    }
    path = write_report(out, list(cfg.policies), scen, nom_res, rob_res, push_res, dt, meta,
                        ranges_table=_ranges(cfg.randomization).table(), plots=cfg.plots, push_series=series,
                        workers=cfg.workers)
    total = time.perf_counter() - t0
    runtime = (f"{total:.0f} s wall clock ({elapsed:.0f} s of episodes on {cfg.workers} worker(s) x {cfg.slots} "
               f"robots, then the tables{' and figures' if cfg.plots else ''}); {load0} at the start, "
               f"{load1.split(' on ')[0]} after the episodes, {load_text().split(' on ')[0]} at the end")
    text = path.read_text().replace("- runtime: \n", f"- runtime: {runtime}\n", 1)
    path.write_text(text)
    print(f"benchmark: {runtime}")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="odd-benchmark", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="scenarios: " + ", ".join(_scenarios.SCENARIOS))
    ap.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES),
                    help=f"policy names or files for policies.make (default: {' '.join(DEFAULT_POLICIES)})")
    ap.add_argument("--scenarios", default="all", help="'all' or a comma-separated list (default: all)")
    ap.add_argument("--robust-scenarios", default="all",
                    help="scenarios also run on the randomised robots: 'all', a list, or 'none' (default: all)")
    ap.add_argument("--seeds", type=int, default=None,
                    help=f"randomised robots per scenario (default {DEFAULT_SEEDS}; {QUICK_SEEDS} with --quick)")
    ap.add_argument("--seed", type=int, default=0, help="nominal seed; randomised seeds follow it (default 0)")
    ap.add_argument("--quick", action="store_true", help="few seeds and a coarse push test (smoke runs, tests)")
    ap.add_argument("--no-push", action="store_true", help="skip the push-recovery test")
    ap.add_argument("--no-plots", action="store_true", help="skip the figures")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--out", type=Path, default=Path("out/benchmark"), help="report folder (default out/benchmark)")
    ap.add_argument("--contact", default="virtual", choices=["virtual", "rollers"])
    ap.add_argument("--workers", type=int, default=2,
                    help="worker processes, each with one vector env (default 2)")
    ap.add_argument("--slots", type=int, default=DEFAULT_SLOTS,
                    help=f"robots in each worker's vector env (default {DEFAULT_SLOTS})")
    ap.add_argument("--robot", default=None,
                    help="the simulated robot: a profile (default, realistic) or a params YAML, e.g. one written by "
                         "python -m sysid fit (default: the default robot; policies are built for the default)")
    ap.add_argument("--solver", default=None, choices=sorted(SOLVERS),
                    help=f"contact-solver settings: a physics version (default {DEFAULT_SOLVER}, "
                         "ODD-v1's; v0: ODD-v0's)")
    ap.add_argument("--action-latency", type=int, default=0, metavar="K",
                    help="every policy's actions reach the wheels K control periods (5 ms) late (default 0)")
    ap.add_argument("--randomization", default="default", choices=["default", "extended"],
                    help="randomised robots: the benchmark's ranges, or extended with the built robot's imperfections")
    args = ap.parse_args(argv)
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    if seeds < 0:
        ap.error("--seeds must be >= 0")
    try:
        scen = tuple(s.name for s in _scenarios.get(args.scenarios))
        rscen = () if args.robust_scenarios == "none" else tuple(s.name for s in _scenarios.get(args.robust_scenarios))
    except ValueError as exc:
        ap.error(str(exc))
    if not scen or (not rscen and args.robust_scenarios != "none"):
        ap.error("--scenarios / --robust-scenarios name no scenario ('all', a comma-separated list; robust: or 'none')")
    if not 0 <= args.action_latency <= 20:
        ap.error(f"--action-latency must be 0..20 control periods, got {args.action_latency}")
    if args.seed < 0 or args.workers < 1 or args.slots < 1:
        ap.error(f"need --seed >= 0, --workers >= 1 and --slots >= 1, got {args.seed}, {args.workers}, {args.slots}")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file, not a report folder")
    if args.robot is not None:
        try:
            nominal_params(args.robot)
        except (ValueError, OSError) as exc:
            ap.error(f"--robot: {exc}")
    check_policies(ap, args.policies)  # fail here, not in a worker
    cfg = BenchmarkConfig(policies=tuple(args.policies), scenarios=scen, robust_scenarios=rscen or ("all",),
                          seeds=seeds if rscen else 0, seed=args.seed, contact=args.contact,
                          workers=max(1, args.workers), slots=max(1, args.slots), push=not args.no_push,
                          quick=args.quick, plots=not args.no_plots, progress=not args.no_progress, robot=args.robot,
                          randomization=args.randomization, solver=args.solver, latency=args.action_latency)
    path = run_benchmark(cfg, args.out)
    print(f"report: {path}")
    print(f"tables: {path.parent / 'summary.csv'}, {path.parent / 'results.csv'}; plots: {path.parent / 'plots'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
