"""One command trains, exports and benchmarks your own policy against the PID and the shipped one.

    python -m eval.pipeline --config train/configs/e2e.yaml --out runs/mine [--seeds 1 2 3] [--set KEY=VALUE ...]
        [--quick] [--estimate]

Per training seed (``--seeds``; default: the config's own) it runs ``python -m train --config CFG --out
OUT/seed_N --set seed=N ...`` as a child process (its log in ``OUT/seed_N/train.log``), exports the final model
(:func:`train.export.export_run`: ``OUT/seed_N/export/<OUT's name>_sN.onnx``), then one benchmark of the PID, the
shipped ``learned`` policy and every seed's file (:func:`eval.benchmark.run_benchmark`: ``OUT/benchmark/``), and
prints the figures of :mod:`eval.ablation` -- every figure as a ratio to the PID's, mean +- std over your seeds,
beside the shipped policy's -- into ``OUT/summary.md`` too.

**Time.** Before it starts it prints an estimate per phase: the work the config asks for (DAgger rounds, RL
decisions, benchmark episodes) times per-unit costs measured on the project's 2-core dev VM
(:data:`REFERENCE`), scaled by a 0.3 s speed probe of this machine against the same probe there. One progress
bar runs across all phases in units of estimated seconds, so its rate and ETA are the measured ones: a machine
twice as slow as estimated shows half the rate and twice the remaining time. The summary puts each phase's
estimate beside its wall clock (``OUT/pipeline.json``). ``--estimate`` prints the estimate and stops.

**Again.** Re-running the same command goes on where it stopped: a seed with an export is not trained again, one
with a run folder but no final model is resumed (``python -m train --resume``), the benchmark is rerun. Ctrl-C
stops the training child cleanly (it saves a checkpoint); the pipeline then says how to go on.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from eval.ablation import summarise
from eval.benchmark import DEFAULT_SEEDS, QUICK_SEEDS, BenchmarkConfig, build_tasks, load_text, run_benchmark
from odd_gym import layout
from odd_gym.errors import ConfigError
from policies.learned import SHIPPED_PATH

ROOT = Path(__file__).resolve().parents[1]

#: Per-unit costs on the project's 2-core x86_64 dev VM (seconds; measured 2026-12-21 17:25 UTC by this module's
#: ``--calibrate``, load ~1.3, MuJoCo 4.2.0, torch 2.13.0 CPU; two calibrations an hour apart differed by up to
#: 1.6x in a term, which is why the bar's ETA follows the measured rate): the training child's start and env build;
#: one robot-decision of DAgger collection; one imitation gradient step per 1000 samples of its batch and per 65 536
#: weights of the actor; per RL decision, its collection and its update per epoch and per 65 536 weights of actor
#: and critic; one export; per simulated second, a benchmark run's and a push trial's; the benchmark's fixed part;
#: the speed probe (10 000 bare ``mj_step``).
REFERENCE: dict[str, float] = {
    "train_start_s": 7.7,
    "collect_s_per_decision": 4.29e-05,
    "fit_s_per_kstep": 0.00987,
    "rl_collect_s_per_decision": 0.000112,
    "rl_update_s_per_sample": 7.62e-06,
    "export_s": 3.0,
    "bench_s_per_sim_s": 0.0142,
    "bench_push_s_per_sim_s": 0.0294,
    "bench_fixed_s": 3.9,
    "probe_s": 0.18,
}
REFERENCE_MACHINE = "the 2-core x86_64 dev VM, 2026-12-21"


# =============================================================================================
# The estimate
# =============================================================================================
def speed_probe(steps: int = 10000) -> float:
    """Seconds for ``steps`` bare ``mj_step`` of the default robot standing, one thread
    (:func:`eval.speed.bare_mj_steps_per_second`): this machine's time against :data:`REFERENCE`'s ``probe_s``
    (measured the same way there). The best of three rounds (the machine may be shared)."""
    from eval.speed import bare_mj_steps_per_second  # noqa: PLC0415 (MuJoCo: only when estimating)

    return min(steps / bare_mj_steps_per_second(steps) for _ in range(3))


def _actor_weights(hidden: tuple[int, ...] | list[int], n_in: int = layout.OBS_SIZE + 4, n_out: int = 4) -> int:
    """Weights of an MLP (the default input: the observation and the ``ik`` map's four extra inputs)."""
    sizes = [n_in, *hidden, n_out]
    return sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=False))


def train_estimate(cfg: Any, ref: dict[str, float] = REFERENCE) -> tuple[float, float, float]:
    """(start, imitation, RL) seconds on the reference machine for the training run ``cfg`` (a
    :class:`train.config.TrainConfig`): the child's start, DAgger's rounds (collection per robot-decision, fits per
    sample and weight), the RL phase (collection per decision, updates per epoch, sample and weight of actor and
    critic)."""
    im = cfg.imitation
    n_in = layout.OBS_SIZE + len(getattr(cfg.env.action, "inputs", ()) or ())
    wa = _actor_weights(cfg.policy.hidden, n_in) / 65536
    t_im = 0.0
    if im.enabled and not cfg.init_from:
        per_round = (im.steps * cfg.n_envs * ref["collect_s_per_decision"]
                     + im.gradient_steps * im.batch_size / 1000 * wa * ref["fit_s_per_kstep"])
        t_im = im.iterations * per_round
    t_rl = 0.0
    if cfg.total_timesteps:
        vf = getattr(cfg.ppo, "vf_hidden", None) or cfg.policy.hidden
        w = wa + _actor_weights(vf, n_in, n_out=1) / 65536
        epochs = cfg.ppo.n_epochs if cfg.algo == "ppo" else 1
        t_rl = cfg.total_timesteps * (ref["rl_collect_s_per_decision"] + epochs * w * ref["rl_update_s_per_sample"])
    return ref["train_start_s"], t_im, t_rl


def _push_trials(p: Any) -> float:
    """Trials of one push search (:func:`eval.push.search_program`): waves of 4 up to the first failure (taken
    at ~12 N s, about where the controllers here fail), then the refinements."""
    n = int(p.max_impulse / p.step + 1e-9)
    return min(n, math.ceil(12.0 / p.step / 4) * 4) + p.refine


def bench_estimate(bcfg: BenchmarkConfig, ref: dict[str, float] = REFERENCE) -> tuple[float, int]:
    """(seconds on the reference machine, episode jobs) of the benchmark ``bcfg``: its simulated seconds of
    scenario runs and of push trials, each at its measured cost, plus a fixed part (workers, report)."""
    nominal, robust, pushes = build_tasks(bcfg)
    run_s = sum(r.scenario.duration for r in nominal + robust)
    push_s = sum(_push_trials(p) * (p.settle_s + p.observe_s) for p in pushes)
    t = ref["bench_fixed_s"] + run_s * ref["bench_s_per_sim_s"] + push_s * ref["bench_push_s_per_sim_s"]
    return t, len(nominal) + len(robust) + len(pushes)


def calibrate(workdir: Path) -> dict[str, float]:
    """Measure :data:`REFERENCE` on this machine (what ``--calibrate`` prints, to be pasted when the reference
    machine changes): small runs of the real commands, each timed whole (child start included), differenced."""
    cfg = ROOT / "train" / "configs" / "e2e.yaml"
    common = ["progress=false", "n_envs=64", "checkpoint_every=1000000", "eval_every=0"]

    def timed_train(tag: str, sets: list[str]) -> float:
        out = workdir / tag
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "train", "--config", str(cfg), "--out", str(out),
                            "--no-final-eval", "--set", *common, *sets], cwd=ROOT, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"calibration run {tag} failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
        return time.perf_counter() - t0

    tiny = ["imitation.iterations=1", "imitation.steps=2", "imitation.gradient_steps=1",
            "imitation.batch_size=64", "total_timesteps=0"]
    start = timed_train("start", tiny)
    n_col = 64 * 1000
    col = timed_train("collect", [*tiny[:1], "imitation.steps=1000", *tiny[2:]])
    collect = (col - start) / n_col
    fit = timed_train("fit", [*tiny[:1], "imitation.steps=2", "imitation.gradient_steps=600",
                              "imitation.batch_size=4096", "total_timesteps=0"])
    wa = _actor_weights((256, 256)) / 65536
    fit_k = (fit - start) / (600 * 4.096 * wa)
    rl = {}
    for epochs in (1, 6):
        rl[epochs] = timed_train(f"rl{epochs}", [*tiny, "total_timesteps=65536", f"ppo.n_epochs={epochs}",
                                                 "ppo.batch_size=4096"]) - start
    w = wa + _actor_weights((256, 256), n_out=1) / 65536
    upd = (rl[6] - rl[1]) / (5 * w * 65536)
    rl_col = rl[1] / 65536 - w * upd
    def timed_bench(tag: str, bcfg: BenchmarkConfig) -> float:
        t0 = time.perf_counter()
        run_benchmark(bcfg, workdir / tag)
        return time.perf_counter() - t0

    unit = {**REFERENCE, "bench_fixed_s": 0.0, "bench_s_per_sim_s": 1.0, "bench_push_s_per_sim_s": 1.0}
    small = BenchmarkConfig(policies=("pid",), scenarios=("stand",), seeds=0, push=False, plots=False, progress=False)
    fixed = timed_bench("fixed", small)
    runs = BenchmarkConfig(policies=("pid", "lqr"), seeds=20, push=False, plots=False, progress=False)
    run_cost = (timed_bench("runs", runs) - fixed) / bench_estimate(runs, unit)[0]
    push = BenchmarkConfig(policies=("pid",), scenarios=("stand",), seeds=0, plots=False, progress=False)
    push_sim = bench_estimate(push, unit)[0] - bench_estimate(small, unit)[0]
    push_cost = (timed_bench("push", push) - fixed) / push_sim
    return {"train_start_s": round(start, 1), "collect_s_per_decision": float(f"{collect:.3g}"),
            "fit_s_per_kstep": float(f"{fit_k:.3g}"), "rl_collect_s_per_decision": float(f"{rl_col:.3g}"),
            "rl_update_s_per_sample": float(f"{upd:.3g}"), "export_s": REFERENCE["export_s"],
            "bench_s_per_sim_s": float(f"{run_cost:.3g}"), "bench_push_s_per_sim_s": float(f"{push_cost:.3g}"),
            "bench_fixed_s": round(fixed, 1),
            "probe_s": float(f"{speed_probe():.3g}")}


@dataclass
class Phase:
    name: str
    estimate_s: float
    """seconds on this machine, estimated (reference x speed factor)"""
    wall_s: float | None = None
    skipped: str | None = None


@dataclass
class Plan:
    phases: list[Phase] = field(default_factory=list)
    speed_factor: float = 1.0
    """this machine's probe time over the reference's (> 1: slower)"""

    @property
    def total_s(self) -> float:
        return sum(p.estimate_s for p in self.phases if p.skipped is None)

    def table(self) -> str:
        lines = ["| phase | estimate | wall clock |", "|---|---|---|"]
        for p in self.phases:
            wall = "skipped (" + p.skipped + ")" if p.skipped else (_mmss(p.wall_s) if p.wall_s is not None
                                                                     else "-")
            lines.append(f"| {p.name} | {_mmss(p.estimate_s)} | {wall} |")
        done = [p for p in self.phases if p.wall_s is not None and p.skipped is None]
        lines.append(f"| all | {_mmss(self.total_s)} | "
                     f"{_mmss(sum(p.wall_s or 0 for p in done)) if done else '-'} |")
        return "\n".join(lines)


def _mmss(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    return f"{int(s // 60)} min {int(round(s % 60)):02d} s" if s >= 60 else f"{s:.0f} s"


# =============================================================================================
# One bar across the phases (units: estimated seconds)
# =============================================================================================
class Bar:
    """A tqdm bar whose total is the plan's estimated seconds; each phase moves it by its share. The time left it
    shows: the estimate left divided by the rate measured since the start (estimated seconds done per second), or,
    before any phase has reported progress, the estimate left less the time spent."""

    def __init__(self, total: float, enabled: bool = True) -> None:
        from tqdm import tqdm  # noqa: PLC0415

        self.total = total
        self.bar = tqdm(total=round(total, 1), unit="est-s", file=sys.stderr, disable=not enabled,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} elapsed{postfix}", mininterval=1.0)
        self.offset = 0.0
        self.t0 = time.perf_counter()
        self._shown = -1e9

    def _show(self, n: float, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._shown < 1.0:  # a log file gets a line a second at most
            return
        self._shown = now
        self.bar.n = round(n, 1)
        spent = now - self.t0
        left = (self.total - n) * spent / n if n > 0 and spent > 0 else self.total - spent
        self.bar.set_postfix_str(f"~{_mmss(max(0.0, left))} left", refresh=False)
        self.bar.refresh()

    def start(self, phase: Phase) -> None:
        self.bar.set_description_str(phase.name, refresh=False)
        self._show(self.offset, force=True)

    def within(self, phase: Phase, fraction: float) -> None:
        self._show(self.offset + phase.estimate_s * min(1.0, max(0.0, fraction)))

    def done(self, phase: Phase) -> None:
        if phase.skipped is None:
            self.offset += phase.estimate_s
        self._show(self.offset, force=True)

    def close(self) -> None:
        self.bar.close()


class _JobProgress:
    """What :func:`eval.benchmark.run_benchmark` updates per finished job, moving the pipeline's bar."""

    def __init__(self, bar: Bar, phase: Phase, total: int) -> None:
        self.bar, self.phase, self.total, self.n = bar, phase, max(1, total), 0

    def update(self, n: int = 1) -> None:
        self.n += n
        self.bar.within(self.phase, self.n / self.total)

    def close(self) -> None:
        pass


# =============================================================================================
# The phases
# =============================================================================================
def _train_fraction(run: Path, cfg: Any, est_im: float, est_all: float) -> float:
    """How far a training child is, from its run folder (imitation.csv rows, progress.json timesteps)."""
    f = 0.0
    try:
        if cfg.imitation.enabled and not cfg.init_from and (run / "imitation.csv").is_file():
            rows = max(0, len((run / "imitation.csv").read_text().strip().splitlines()) - 1)
            f = est_im / est_all * rows / max(1, cfg.imitation.iterations)
        if cfg.total_timesteps and (run / "progress.json").is_file():
            steps = json.loads((run / "progress.json").read_text()).get("timesteps", 0)
            f = est_im / est_all + (1 - est_im / est_all) * steps / cfg.total_timesteps
    except (OSError, ValueError):
        pass
    return f


def train_seed(config: Path, overrides: list[str], seed: int, run: Path, bar: Bar, phase: Phase, cfg: Any,
               est_im: float) -> None:
    """Train (or resume) one seed in a child process; raises RuntimeError with the log's last line on failure."""
    if phase.skipped is not None:
        return
    if (run / "meta.json").is_file():
        cmd = [sys.executable, "-m", "train", "--resume", str(run)]
    else:
        cmd = [sys.executable, "-m", "train", "--config", str(config), "--out", str(run), "--no-final-eval",
               "--set", f"seed={seed}", "progress=false", *overrides]
    run.mkdir(parents=True, exist_ok=True)
    log = run / "train.log"
    with open(log, "a") as f:
        f.write(f"# {' '.join(cmd)}\n")
        f.flush()
        # the child runs where this command runs (relative paths in --out / --set mean the same to both), with
        # this checkout importable
        env = dict(os.environ)
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
        try:
            while proc.poll() is None:
                bar.within(phase, _train_fraction(run, cfg, est_im, phase.estimate_s))
                time.sleep(1.0)
        except KeyboardInterrupt:  # the child got the SIGINT too: it saves and stops
            proc.wait()
            raise
    if proc.returncode != 0 or not (run / "final" / "model.zip").is_file():
        last = [x for x in log.read_text(errors="replace").strip().splitlines() if x.strip()]
        raise RuntimeError(f"training seed {seed} failed (exit {proc.returncode}): "
                           f"{last[-1] if last else 'no output'} (log: {log})")


def export_seed(run: Path, name: str, phase: Phase) -> Path:
    from train.export import export_run  # noqa: PLC0415 (torch: only once something is exported)

    if phase.skipped is not None:
        return run / "export" / f"{name}.onnx"
    path, _ = export_run(run, out=run / "export", name=name)
    return path


# =============================================================================================
# The command
# =============================================================================================
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m eval.pipeline", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See docs/training.md, 'One command'.")
    ap.add_argument("--config", type=Path, required=True, help="a training config (train/configs/*.yaml)")
    ap.add_argument("--out", type=Path, required=True, help="the pipeline's folder (seed runs, benchmark, summary)")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="training seeds (default: the config's seed); report mean +- std over them")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="training config overrides")
    ap.add_argument("--quick", action="store_true",
                    help=f"the benchmark's quick form ({QUICK_SEEDS} randomised robots, coarse push test)")
    ap.add_argument("--bench-seeds", type=int, default=None,
                    help=f"randomised robots per scenario (default {DEFAULT_SEEDS}; {QUICK_SEEDS} with --quick)")
    ap.add_argument("--scenarios", default="all", help="the benchmark's scenarios ('all' or a list)")
    ap.add_argument("--no-push", action="store_true", help="skip the benchmark's push test")
    ap.add_argument("--no-plots", action="store_true", help="skip the benchmark's figures")
    ap.add_argument("--no-shipped", action="store_true", help="do not benchmark the shipped learned policy")
    ap.add_argument("--estimate", action="store_true", help="print the time estimate and stop")
    ap.add_argument("--calibrate", action="store_true", help=argparse.SUPPRESS)  # measures REFERENCE (minutes)
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _refuse(msg: str) -> int:
    print(f"eval.pipeline: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if "--calibrate" in argv:  # measure the reference costs on this machine and print them
        import tempfile  # noqa: PLC0415

        with tempfile.TemporaryDirectory(prefix="odd-calibrate-") as d:
            print(json.dumps(calibrate(Path(d)), indent=1))
        return 0
    a = build_parser().parse_args(argv)
    from odd_gym.tasks import scenarios as _scenarios  # noqa: PLC0415
    from train import config as train_config  # noqa: PLC0415

    if a.out.exists() and not a.out.is_dir():
        return _refuse(f"--out {a.out} is a file, not a folder")
    if not a.config.is_file():
        return _refuse(f"--config {a.config}: no such file")
    overrides = [o for o in a.set if o.partition("=")[0] not in ("seed", "progress")]
    if len(overrides) != len(a.set):
        return _refuse("--set seed=... / progress=...: the pipeline sets them (use --seeds)")
    try:
        base = train_config.load(a.config, overrides)
        seeds = list(a.seeds) if a.seeds else [base.seed]
        if len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
            return _refuse(f"--seeds must be distinct and >= 0, got {seeds}")
        cfgs = {s: train_config.load(a.config, [*overrides, f"seed={s}"]) for s in seeds}
        scen = tuple(x.name for x in _scenarios.get(a.scenarios))
    except (ConfigError, ValueError, OSError) as exc:
        return _refuse(str(exc).splitlines()[0])
    bseeds = a.bench_seeds if a.bench_seeds is not None else (QUICK_SEEDS if a.quick else DEFAULT_SEEDS)
    if bseeds < 0:
        return _refuse(f"--bench-seeds must be >= 0, got {bseeds}")
    name = "".join(c if c.isalnum() or c in "-_" else "_" for c in a.out.resolve().name) or "mine"
    runs = {s: a.out / f"seed_{s}" for s in seeds}
    files = {s: runs[s] / "export" / f"{name}_s{s}.onnx" for s in seeds}
    shipped = [] if a.no_shipped or not SHIPPED_PATH.is_file() else ["learned"]
    pols = ("pid", *shipped, *(str(files[s]) for s in seeds))
    bcfg = BenchmarkConfig(policies=pols, scenarios=scen, seeds=bseeds, push=not a.no_push, quick=a.quick,
                           plots=not a.no_plots, progress=False)

    # -- the estimate ------------------------------------------------------------------------------
    factor = speed_probe() / REFERENCE["probe_s"]
    plan = Plan(speed_factor=factor)
    est_im: dict[int, float] = {}
    for s in seeds:
        start, t_im, t_rl = train_estimate(cfgs[s])
        est_im[s] = (start + t_im) * factor
        trained = (runs[s] / "final" / "model.zip").is_file()
        plan.phases.append(Phase(f"train seed {s}", (start + t_im + t_rl) * factor,
                                 skipped="trained before" if trained else None))
        exported = trained and files[s].is_file() and (files[s].stat().st_mtime
                                                       >= (runs[s] / "final" / "model.zip").stat().st_mtime)
        plan.phases.append(Phase(f"export seed {s}", REFERENCE["export_s"] * factor,
                                 skipped="exported before" if exported else None))
    b_est, n_jobs = bench_estimate(bcfg)
    plan.phases.append(Phase(f"benchmark ({len(pols)} policies, {n_jobs} jobs)", b_est * factor))
    print(f"eval.pipeline: {len(seeds)} seed(s) of {a.config} -> {a.out}; this machine {factor:.2f}x the "
          f"reference's time ({REFERENCE_MACHINE}; {load_text()}); estimate {_mmss(plan.total_s)}:")
    print(plan.table())
    if a.estimate:
        return 0

    # -- the phases ---------------------------------------------------------------------------------
    a.out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {"command": " ".join(["python -m eval.pipeline", *argv]),
                              "config": str(a.config), "seeds": seeds, "overrides": overrides,
                              "speed_factor": factor, "reference": REFERENCE, "load_start": load_text()}
    bar = Bar(plan.total_s, enabled=not a.no_progress)
    t_all = time.perf_counter()
    try:
        for k, s in enumerate(seeds):
            tr, ex = plan.phases[2 * k], plan.phases[2 * k + 1]
            bar.start(tr)
            t0 = time.perf_counter()
            train_seed(a.config, overrides, s, runs[s], bar, tr, cfgs[s], est_im[s])
            tr.wall_s = time.perf_counter() - t0
            bar.done(tr)
            bar.start(ex)
            t0 = time.perf_counter()
            export_seed(runs[s], files[s].stem, ex)
            ex.wall_s = time.perf_counter() - t0
            bar.done(ex)
        bp = plan.phases[-1]
        bar.start(bp)
        t0 = time.perf_counter()
        report = run_benchmark(bcfg, a.out / "benchmark", progress=lambda n: _JobProgress(bar, bp, n))
        bp.wall_s = time.perf_counter() - t0
        bar.done(bp)
    except KeyboardInterrupt:
        bar.close()
        print("\neval.pipeline: stopped; the same command goes on where it stopped", file=sys.stderr)
        return 130
    except RuntimeError as exc:
        bar.close()
        print(f"eval.pipeline: {exc}", file=sys.stderr)
        return 1
    bar.close()
    wall = time.perf_counter() - t_all

    # -- the summary ------------------------------------------------------------------------------
    groups = {f"yours ({a.config.stem})": [str(files[s]) for s in seeds]}  # the benchmark names files by path
    if shipped:
        groups["shipped learned"] = ["learned"]
    table = summarise(report.parent, groups, baseline="pid", also=None)
    record.update({"phases": [asdict(p) for p in plan.phases], "wall_s": wall, "load_end": load_text(),
                   "report": str(report)})
    (a.out / "pipeline.json").write_text(json.dumps(record, indent=1) + "\n")
    text = (f"# {a.out.name}: {a.config} against the PID{' and the shipped policy' if shipped else ''}\n\n"
            f"`{record['command']}`; {len(seeds)} seed(s) {seeds}; the benchmark's report: "
            f"[{report.relative_to(a.out)}]({report.relative_to(a.out)}).\n\n"
            + table.split("\n", 2)[2] + "\n## Time\n\n"
            + f"This machine {factor:.2f}x the reference's time by the speed probe; {record['load_start']} at the "
              f"start, {record['load_end']} at the end.\n\n" + plan.table() + "\n")
    (a.out / "summary.md").write_text(text)
    print(text)
    print(f"eval.pipeline: {a.out / 'summary.md'}; policies: {', '.join(str(files[s]) for s in seeds)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
