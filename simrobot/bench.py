"""The deployment goal figures (a benchmark that prints, not a timed test): ``python -m simrobot.bench``.

1. **Real-time runs** -- ``--runs`` (20) runs of the README's first command,
   ``python -m simrobot.run --policy pid --seconds 10 --log run.csv`` (real clock, the simulated robot in its own
   process), each as a fresh process: how many are clean (exit 0, the robot upright, no fault latched and no
   fallback: a DEGRADED standing robot is not clean), and the cycle period's deviation from 1 ms -- p99 per run and
   pooled over every cycle of every run (from the logs' ``t`` column), max, overruns. Targets: >= 19 of 20 clean;
   p99 <= 0.2 ms. The load average before and after each run is printed: the dev VM's 2 cores are
   shared with other engineers, whose jobs contaminate the figures (rerun when it is quieter).
2. **Policy inference** -- ``policy.act(obs)`` on observations logged from a CAN-loop run: p50 / p99 / max (us).
3. **CAN loop vs env** -- the standing and square scenarios (``odd_gym.tasks.scenarios.STAND`` / ``SQUARE``) run by
   the same policy through the CAN loop (virtual time) and in ``ODD-v0``; the metrics of
   ``odd_gym.tasks.metrics.evaluate``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import policies
from deploy.rt import realtime_setup
from deploy.runtime import RealClock, RobotLike, RuntimeConfig
from odd_gym.params import RobotParams
from odd_gym.tasks.episode import make_env, run_episode
from odd_gym.tasks.metrics import evaluate
from odd_gym.tasks.scenarios import SQUARE, STAND
from simrobot.harness import run_virtual
from simrobot.robot import scenario_command

METRICS = ("pitch_rms", "rmse_xdot", "rmse_ydot", "path_err_mean", "closure_err", "peak_current")
README_COMMAND = ["--policy", "pid", "--seconds", "10"]


def inference(policy_name: str = "pid", n: int = 20000) -> dict:
    p = RobotParams.default()
    res, rt, robot, _ = run_virtual(1.0, policy=policy_name, config=RuntimeConfig(console=False))
    obs = rt.obs.copy()
    pol = policies.make(policy_name, RobotLike(p, 0.005))
    times = np.empty(n)
    perf = time.perf_counter
    for k in range(n):
        t0 = perf()
        pol.act(obs)
        times[k] = perf() - t0
    us = times * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())}


def one_run(workdir: Path, k: int, seconds: float = 10.0, extra: list[str] | None = None) -> dict:
    """One run of the README's command as its own process; its JSON summary plus the cycle periods from its log."""
    log, summ = workdir / f"run{k}.csv", workdir / f"run{k}.json"
    args = [sys.executable, "-m", "simrobot.run", *README_COMMAND[:-1], repr(float(seconds)), "--log", str(log),
            "--summary", str(summ), "--quiet", *(extra or [])]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True, timeout=seconds + 120,
                       cwd=Path(__file__).resolve().parents[1])
    out = {"exit": r.returncode, "wall_s": time.perf_counter() - t0, "load_before": load0,
           "load_after": os.getloadavg()[0], "stderr": r.stderr.strip()[-300:]}
    if summ.exists():
        out.update(json.loads(summ.read_text()))
    if log.exists():
        cols = log.open().readline().strip().split(",")
        use = [cols.index(c) for c in ("t", "late_us", "compute_us")]
        a = np.loadtxt(log, delimiter=",", skiprows=1, usecols=use, ndmin=2)
        t = a[:, 0]
        out["periods"] = np.diff(t) if t.size > 2 else np.empty(0)
        out["late_us"], out["compute_us"] = a[:, 1], a[:, 2]
        log.unlink()
        ev = log.with_name(log.stem + ".events.csv")
        if ev.exists():
            ev.unlink()
    return out


def realtime_runs(n: int = 20, seconds: float = 10.0, extra: list[str] | None = None, verbose: bool = True) -> dict:
    """``n`` runs of the README's command; the counts and the period figures (see the module docstring)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="odd-bench-") as d:
        for k in range(n):
            r = one_run(Path(d), k, seconds, extra)
            sim = r.get("sim", {})
            r["upright"] = bool(sim.get("released")) and not sim.get("fell", True)
            r["upright_no_fault"] = r["upright"] and r.get("fault") == "none"
            # clean: what the README promises -- exit 0, upright, no fault and no fallback (a DEGRADED standing
            # robot is not clean)
            r["clean"] = r["exit"] == 0 and r["upright_no_fault"] and r.get("degraded") in ("none", None)
            rows.append(r)
            if verbose:
                print(f"  run {k + 1:2d}: exit {r['exit']} {r.get('state', '?'):8s} fault {r.get('fault', '?'):12s} "
                      f"degraded {r.get('degraded', '?'):10s} upright {'yes' if r['upright'] else 'NO '} "
                      f"max|pitch| {sim.get('max_pitch', float('nan')):.4f} p99 "
                      f"{r.get('period_p99_dev_ms', float('nan')):.3f} ms max "
                      f"{r.get('period_max_dev_ms', float('nan')):6.2f} ms overruns {r.get('overruns', '?'):>3} "
                      f"gaps {sum((r.get('gaps') or {}).values()):>3} FIFO {r.get('fifo')} load "
                      f"{r['load_before']:.2f}->{r['load_after']:.2f}"
                      + (f" [{r['stderr']}]" if r["exit"] == 2 else ""), flush=True)
                if not r["clean"] or r.get("degraded") not in ("none", None):
                    notes = [f"{t:.3f} s {e}" for t, e in r.get("events", []) if not e.startswith("GAP")]
                    print(f"          events: {'; '.join(notes[:8]) or '-'}; stderr: {r['stderr'][-200:] or '-'}")
    periods = np.concatenate([r["periods"] for r in rows if "periods" in r] or [np.empty(0)])
    dev = np.abs(periods - 1e-3) * 1e3
    p99s = [r["period_p99_dev_ms"] for r in rows if "period_p99_dev_ms" in r]
    late = np.concatenate([r["late_us"] for r in rows if "late_us" in r] or [np.empty(0)])
    comp = np.concatenate([r["compute_us"] for r in rows if "compute_us" in r] or [np.empty(0)])
    sims = [r.get("sim", {}) for r in rows]
    return {"runs": n, "clean": sum(r["clean"] for r in rows),
            "upright_no_fault": sum(r["upright_no_fault"] for r in rows),
            "faults": [r.get("fault") for r in rows if r.get("fault") not in ("none", None)],
            "degraded": [r.get("degraded") for r in rows if r.get("degraded") not in ("none", None)],
            "pooled_p99_ms": float(np.percentile(dev, 99)) if dev.size else float("nan"),
            "pooled_p999_ms": float(np.percentile(dev, 99.9)) if dev.size else float("nan"),
            "max_ms": float(dev.max()) if dev.size else float("nan"),
            "median_run_p99_ms": float(np.median(p99s)) if p99s else float("nan"),
            "worst_run_p99_ms": float(max(p99s)) if p99s else float("nan"),
            "overruns": int(sum(r.get("overruns", 0) for r in rows)),
            # where the cycles go: the runtime's wake-up lateness (the scheduler / the VM) against its own compute
            # (policy, supervisor, codec, log writer), and the simulated robot's slots that started late
            "late_p99_us": float(np.percentile(late, 99)) if late.size else float("nan"),
            "late_p999_us": float(np.percentile(late, 99.9)) if late.size else float("nan"),
            "compute_p99_us": float(np.percentile(comp, 99)) if comp.size else float("nan"),
            "compute_p999_us": float(np.percentile(comp, 99.9)) if comp.size else float("nan"),
            "sim_late_slots": int(sum(s.get("late_slots", 0) for s in sims)),
            "sim_slots": int(sum(s.get("slots", 0) for s in sims)),
            "fifo_runs": sum(bool(r.get("fifo")) for r in rows),
            "load_mean": float(np.mean([0.5 * (r["load_before"] + r["load_after"]) for r in rows])),
            "policy_cpu_p99_us": float(np.median([r["policy_cpu_us"]["p99"] for r in rows if r.get("policy_cpu_us")]
                                                 or [float("nan")]))}


def idle_loop(seconds: float = 10.0, cpu: int | None = None) -> dict:
    """An empty 1 kHz loop of :class:`deploy.runtime.RealClock` after :func:`deploy.rt.realtime_setup` (the
    runtime's set-up; ``$ODD_RT_PMQOS=0`` to run it without the wake-up latency hold): the machine's own floor under
    the loop's timing, with no runtime, robot or log. Periods' |deviation from 1 ms|: p99, p99.9, max, the share
    over 0.5 ms; the set-up's refusals as notes."""
    notes = realtime_setup(80, cpu)
    clock = RealClock()
    n = max(2, int(seconds * 1000))
    t = np.empty(n)
    gc.collect()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for k in range(n):
            clock.sleep_until(t0 + k * 1e-3)
            t[k] = time.perf_counter()
    finally:
        gc.enable()
    dev = np.abs(np.diff(t) - 1e-3) * 1e3
    return {"p99_ms": float(np.percentile(dev, 99)), "p999_ms": float(np.percentile(dev, 99.9)),
            "max_ms": float(dev.max()), "over_0.5ms": float(np.mean(dev > 0.5)), "notes": notes}


def scenario_comparison(policy_name: str = "pid", seed: int = 0) -> dict:
    p = RobotParams.default()
    out = {}
    for sc in (STAND, SQUARE):
        env = make_env(p)
        env_log = run_episode(env, policies.make(policy_name, RobotLike(p, env.dt)), sc, seed)
        m_env = evaluate(env_log, sc, env.dt, p.phase_resistance, p.back_emf_constant)
        env.close()
        res, rt, robot, _ = run_virtual(sc.duration + 0.5, policy=policy_name, script=scenario_command(sc), seed=seed,
                                        config=RuntimeConfig(console=False))
        log = robot.log()
        n = int(sum(sc.step_counts(0.005))) + 1
        log = {k: (v[:n] if getattr(v, "ndim", 0) else v) for k, v in log.items()}
        m_can = evaluate(log, sc, 0.005, p.phase_resistance, p.back_emf_constant)
        out[sc.name] = {"env": {k: m_env[k] for k in METRICS}, "can": {k: m_can[k] for k in METRICS},
                        "can_fault": res.fault_name, "can_degraded": res.degraded_name}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="pid", help="for the inference and scenario figures")
    ap.add_argument("--runs", type=int, default=20, help="real-time runs of the README's command")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each real-time run")
    ap.add_argument("--only-realtime", action="store_true", help="skip the inference and scenario figures")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--extra", default="", help="more CLI arguments for each run, e.g. '--no-realtime'")
    ap.add_argument("--idle-loop", action="store_true",
                    help="only an empty 1 kHz loop with the runtime's real-time set-up: the machine's own floor")
    a = ap.parse_args(argv)
    if a.idle_loop:
        if not (math.isfinite(a.seconds) and 0 < a.seconds <= 3600):
            ap.error(f"--seconds must be in (0, 3600], got {a.seconds}")
        r = idle_loop(a.seconds)
        print(f"empty 1 kHz loop, {a.seconds:g} s, load {os.getloadavg()[0]:.2f}: period |dev from 1 ms| p99 "
              f"{r['p99_ms']:.3f} ms, p99.9 {r['p999_ms']:.3f} ms, max {r['max_ms']:.2f} ms, "
              f"{100 * r['over_0.5ms']:.2f} % over 0.5 ms" + (f"; {'; '.join(r['notes'])}" if r["notes"] else ""))
        return 0
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.2f} (shared with other engineers' jobs), {time.strftime('%Y-%m-%d %H:%M')}")
    if not a.only_realtime:
        inf = inference(a.policy)
        print(f"policy {a.policy!r} inference: p50 {inf['p50_us']:.1f} us, p99 {inf['p99_us']:.1f} us, "
              f"max {inf['max_us']:.1f} us (goal p99 <= 50 us)")
        for name, r in scenario_comparison(a.policy).items():
            print(f"scenario {name} (CAN-loop fault: {r['can_fault']}, fallback: {r['can_degraded']}):")
            for k in METRICS:
                e, c = r["env"][k], r["can"][k]
                rel = (c - e) / e * 100 if e else float("nan")
                print(f"  {k:14s} env {e:9.4f}   CAN loop {c:9.4f}   {rel:+6.1f} %")
    if not a.skip_realtime and a.runs > 0:
        print(f"real time: {a.runs} runs of python -m simrobot.run {' '.join(README_COMMAND[:-1])} {a.seconds:g} "
              f"--log run.csv {a.extra}".rstrip())
        r = realtime_runs(a.runs, a.seconds, a.extra.split() if a.extra else None)
        print(f"clean (exit 0, upright, no fault, no fallback): {r['clean']} / {r['runs']} (target >= 19 / 20); "
              f"upright with no fault latched: {r['upright_no_fault']}; faults {r['faults'] or 'none'}; "
              f"fallbacks {r['degraded'] or 'none'}")
        print(f"cycle period |dev from 1 ms|: pooled p99 {r['pooled_p99_ms']:.3f} ms (target <= 0.2 ms), p99.9 "
              f"{r['pooled_p999_ms']:.3f} ms, max {r['max_ms']:.2f} ms; per run p99 median "
              f"{r['median_run_p99_ms']:.3f} ms, worst {r['worst_run_p99_ms']:.3f} ms; overruns {r['overruns']}; "
              f"SCHED_FIFO in {r['fifo_runs']} runs; policy CPU p99 {r['policy_cpu_p99_us']:.0f} us; "
              f"mean load {r['load_mean']:.2f}")
        print(f"where the cycles go: runtime wake-up late p99 {r['late_p99_us']:.0f} us, p99.9 "
              f"{r['late_p999_us']:.0f} us; its compute (policy, supervisor, codec, log) p99 "
              f"{r['compute_p99_us']:.0f} us, p99.9 {r['compute_p999_us']:.0f} us; simulated robot: "
              f"{r['sim_late_slots']} of {r['sim_slots']} slots late")
    print(f"load at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
