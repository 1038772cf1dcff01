"""Run policies on scenarios: one episode -> a log (:func:`run_episode`), one job -> metrics (:func:`run_spec`),
many jobs on a process pool (:func:`run_many`).

Determinism: a run depends only on (policy, scenario, seed, randomisation, contact). The env is reset with the
seed and a fixed initial state (the scenario's d and yaw, zero pitch); the randomised robot is drawn from the seed
(:func:`odd_gym.randomization.sample`), so every policy meets the same robots and the same sensor-noise streams. The
pool only changes where a job runs, never its result, and results come back in job order.

The policy is built for the *nominal* robot (``policies.make(name, nominal)``): it sees only the observation and
is not told the randomised parameters. Ground truth for the metrics comes from the env's ``info``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

import odd_gym
from eval import metrics
from eval.scenarios import Scenario
from odd_gym.randomization import Randomization, sample

LOG_KEYS = ("t", "command", "velocity", "d", "pitch", "B", "L", "R", "current", "wheel_speed")


@dataclass(frozen=True)
class RunSpec:
    """One job: ``policy`` (a name or path for :func:`policies.make`) on ``scenario`` with ``seed``.

    ``randomization`` None runs the nominal robot with the default sensor noise; otherwise the robot drawn for
    ``seed`` from those ranges. ``keep_log`` returns the full log (for plots) besides the metrics."""

    policy: str
    scenario: Scenario
    seed: int
    randomization: Randomization | None = None
    contact: str = "virtual"
    keep_log: bool = False
    robot: str | None = None
    """the simulated robot: a profile name or params YAML for :meth:`RobotParams.load` (None: the default robot);
    randomised robots are drawn around it. The policy is built for the default robot either way."""


@dataclass
class RunResult:
    policy: str
    scenario: str
    seed: int
    randomized: bool
    metrics: dict[str, Any]
    drawn: dict[str, float] = field(default_factory=dict)
    log: dict[str, np.ndarray] | None = None
    wall_s: float = 0.0


def _nominal_params(robot: str | None = None):
    """The default robot, or ``robot`` (a profile name or YAML path, :meth:`RobotParams.load`)."""
    from odd_gym.params import RobotParams

    return RobotParams.default() if robot is None else RobotParams.load(robot)


def make_env(params=None, noise=None, contact: str = "virtual"):
    """An ``OddEnv`` (no time limit) for the given robot, sensor noise and contact model."""
    odd_gym.use_headless_gl()
    from odd_gym.env import OddEnv

    return OddEnv(params=params, contact=contact, sensor_noise=noise)


def make_policy(name: str, dt: float, params=None):
    """``policies.make(name)`` for the nominal robot (or ``params``) at control period ``dt``."""
    import policies

    return policies.make(name, SimpleNamespace(params=params if params is not None else _nominal_params(), dt=dt))


def run_episode(env, policy, scenario: Scenario, seed: int) -> dict[str, np.ndarray]:
    """Run ``policy`` through ``scenario`` on ``env``; return the log (see :mod:`eval.metrics`).

    Stops early when the env terminates (fall or slide end stop)."""
    cmds = scenario.step_commands(env.dt)
    obs, info = env.reset(seed=int(seed), options={"command": cmds[0], "d": scenario.d0, "yaw": scenario.yaw0,
                                                   "pitch": 0.0})
    policy.reset()
    n = len(cmds)
    log = {
        "t": np.zeros(n + 1), "command": np.zeros((n + 1, 4)), "velocity": np.zeros((n + 1, 4)),
        "d": np.zeros(n + 1), "pitch": np.zeros(n + 1), "B": np.zeros((n + 1, 3)), "L": np.zeros((n + 1, 3)),
        "R": np.zeros((n + 1, 3)), "current": np.zeros((n + 1, 4)), "wheel_speed": np.zeros((n + 1, 4)),
    }

    def record(k: int, inf: dict) -> None:
        log["t"][k] = inf["time"]
        log["command"][k] = inf["command"]
        log["velocity"][k] = inf["body_velocity"]
        log["d"][k] = inf["d"]
        log["pitch"][k] = inf["pitch"]
        log["B"][k] = inf["position_B"]
        log["L"][k] = inf["position_L"]
        log["R"][k] = inf["position_R"]
        log["current"][k] = inf["wheel_currents"]
        log["wheel_speed"][k] = inf["wheel_speeds"]

    record(0, info)
    fell = end_stop = False
    last = cmds[0]
    k = 0
    for k in range(1, n + 1):
        c = cmds[k - 1]
        if not np.array_equal(c, last):
            env.set_command(c)
            last = c
        obs, _, terminated, _, info = env.step(policy.act(obs))
        record(k, info)
        if terminated:
            fell, end_stop = bool(info["fell"]), bool(info["slide_end_stop"])
            break
    out = {key: v[: k + 1].copy() for key, v in log.items()}
    out["fell"] = np.array(fell)
    out["end_stop"] = np.array(end_stop)
    return out


def run_spec(spec: RunSpec) -> RunResult:
    """Build the env and policy for ``spec``, run it, compute its metrics."""
    t0 = time.perf_counter()
    nominal = _nominal_params(spec.robot)
    if spec.randomization is None:
        params, noise, drawn = nominal, None, {}
    else:
        params, noise, drawn = sample(spec.seed, spec.randomization, nominal)
    env = make_env(params, noise, spec.contact)
    try:
        policy = make_policy(spec.policy, env.dt)
        log = run_episode(env, policy, spec.scenario, spec.seed)
    finally:
        env.close()
    m = metrics.evaluate(log, spec.scenario, env.dt, params.phase_resistance, params.back_emf_constant)
    return RunResult(policy=spec.policy, scenario=spec.scenario.name, seed=spec.seed,
                     randomized=spec.randomization is not None, metrics=m, drawn=drawn,
                     log=log if spec.keep_log else None, wall_s=time.perf_counter() - t0)


def _init_worker() -> None:
    odd_gym.use_headless_gl()
    # One thread per worker: the pool is the parallelism.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def parallel_map(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 2, progress: Any = None) -> list:
    """``[fn(x) for x in items]`` on a ``workers``-process pool (spawned; each worker builds its own envs), in
    order. ``progress``: a tqdm-like object with ``update(n)``, or None. ``workers <= 1`` runs inline."""
    items = list(items)
    out: list[Any] = [None] * len(items)
    if workers <= 1 or len(items) <= 1:
        for i, x in enumerate(items):
            out[i] = fn(x)
            if progress is not None:
                progress.update(1)
        return out
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker) as pool:
        futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
        for fut in as_completed(futures):
            out[futures[fut]] = fut.result()
            if progress is not None:
                progress.update(1)
    return out


def run_many(specs: Iterable[RunSpec], workers: int = 2, progress: Any = None) -> list[RunResult]:
    """Run every spec (see :func:`parallel_map`); results in the order of ``specs``."""
    return parallel_map(run_spec, specs, workers=workers, progress=progress)
