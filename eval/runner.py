"""Run named policies on scenarios: one job -> metrics (:func:`run_spec`), many jobs on a process pool
(:func:`run_many`), many jobs on the batched plant (:func:`run_jobs`: each worker process runs its share of the
jobs together on one :class:`odd_gym.vector_env.OddVectorEnv`, the same results as :func:`run_spec`'s); one episode
-> a log is the task layer's :func:`odd_gym.tasks.episode.run_episode`, many at once its
:func:`~odd_gym.tasks.episode.run_batched`.

Determinism: a run depends only on (policy, scenario, seed, randomisation, contact). The env is reset with the
seed and a fixed initial state (the scenario's d and yaw, zero pitch); the randomised robot is drawn from the seed
(:func:`odd_gym.randomization.sample`), so every policy meets the same robots and the same sensor-noise streams. The
pool only changes where a job runs, never its result, and results come back in job order.

The policy is built for the *nominal* robot (``policies.make(name, nominal)``): it sees only the observation and
is not told the randomised parameters. Ground truth for the metrics comes from the env's ``info``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
from collections.abc import Callable, Hashable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

import policies
from odd_gym.randomization import Randomization, sample
from odd_gym.tasks import metrics
from odd_gym.tasks.episode import (
    LOG_KEYS,
    Episode,
    Program,
    _init_worker,
    make_env,
    nominal_params,
    parallel_map,
    run_batched,
    run_episode,
)
from odd_gym.tasks.scenarios import Scenario
from policies.latency import DelayedActions

__all__ = ["LOG_KEYS", "RunResult", "RunSpec", "make_env", "make_policy", "parallel_map", "run_episode", "run_jobs",
           "run_many", "run_program", "run_spec"]

#: Robots per worker's vector env in :func:`run_jobs`: more share the per-step overhead (and a batched policy's
#: call) wider, at the cost of a longer tail of idle robots at the end; on the benchmark's ``--quick`` share of 24
#: jobs per worker 32 took 0.76x the CPU time of 8 and 0.93x that of 16 (2026-12-21).
DEFAULT_SLOTS = 32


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
    solver: str | None = None
    """contact-solver settings, a physics version of :mod:`odd_gym.model.solver` (None: the default, ``"v1"``)."""
    latency: int = 0
    """control periods the robot's command path delays each action by (:class:`policies.latency.DelayedActions`)."""


@dataclass
class RunResult:
    policy: str
    scenario: str
    seed: int
    randomized: bool
    metrics: dict[str, Any]
    drawn: dict[str, float] = field(default_factory=dict)
    log: dict[str, np.ndarray] | None = None


def make_policy(name: str, dt: float, params=None, latency: int = 0):
    """``policies.make(name)`` for the nominal robot (or ``params``) at control period ``dt``; ``latency`` > 0: behind
    a command path that delays its actions by that many control periods (:class:`policies.latency.DelayedActions`)."""
    pol = policies.make(name, SimpleNamespace(params=params if params is not None else nominal_params(), dt=dt))
    return DelayedActions(pol, latency) if latency else pol


def policy_key(policy: str, latency: int = 0) -> Hashable:
    """What an :class:`~odd_gym.tasks.episode.Episode` names its policy by: the name, or (name, latency)."""
    return (policy, int(latency)) if latency else policy


def _build(key: Hashable, dt: float):
    name, latency = key if isinstance(key, tuple) else (key, 0)
    return make_policy(str(name), dt, latency=latency)


def check_policies(ap: argparse.ArgumentParser, names: Sequence[str], dt: float = 0.005) -> None:
    """Build each of ``names`` once in this process, so a bad name or file is ``ap.error``'s one line (exit 2)
    before any worker starts."""
    for name in names:
        try:
            make_policy(name, dt)
        except (ValueError, OSError) as exc:
            ap.error(f"--policies: {exc}")


def _robot_of(spec: RunSpec) -> tuple[Any, Any, dict[str, float]]:
    """(params, sensor noise or None for the default, drawn randomisation) of ``spec``'s robot."""
    nominal = nominal_params(spec.robot)
    if spec.randomization is None:
        return nominal, None, {}
    return sample(spec.seed, spec.randomization, nominal)


def _result(spec: RunSpec, params: Any, drawn: dict[str, float], log: dict[str, np.ndarray], dt: float) -> RunResult:
    m = metrics.evaluate(log, spec.scenario, dt, params.phase_resistance, params.back_emf_constant)
    return RunResult(policy=spec.policy, scenario=spec.scenario.name, seed=spec.seed,
                     randomized=spec.randomization is not None, metrics=m, drawn=drawn,
                     log=log if spec.keep_log else None)


def run_spec(spec: RunSpec) -> RunResult:
    """Build the env and policy for ``spec``, run it, compute its metrics."""
    params, noise, drawn = _robot_of(spec)
    env = make_env(params, noise, spec.contact, spec.solver)
    try:
        policy = make_policy(spec.policy, env.dt, latency=spec.latency)
        log = run_episode(env, policy, spec.scenario, spec.seed)
    finally:
        env.close()
    return _result(spec, params, drawn, log, env.dt)


def run_program(spec: RunSpec, dt: float) -> Program:
    """``spec`` as a :data:`~odd_gym.tasks.episode.Program` for the batched runner (control period ``dt`` s): one
    episode on the robot :func:`run_spec` builds; its result is :func:`run_spec`'s."""
    params, noise, drawn = _robot_of(spec)
    logs = yield [Episode(policy_key(spec.policy, spec.latency), spec.scenario, spec.seed, params, noise)]
    return _result(spec, params, drawn, logs[0], dt)


def run_many(specs: Iterable[RunSpec], workers: int = 2, progress: Any = None) -> list[RunResult]:
    """Run every spec (see :func:`parallel_map`); results in the order of ``specs``."""
    return parallel_map(run_spec, specs, workers=workers, progress=progress)


#: ``to_program(job, dt)``: a job (a picklable description: a :class:`RunSpec`, a push search, ...) as the program
#: the batched runner runs (control period ``dt`` s); a module-level function, so that workers can receive it.
ToProgram = Callable[[Any, float], Program]

_progress_queue: Any = None  # a worker's queue for progress (set by _init_batch_worker)


class _QueueProgress:
    """``update(n)`` into the parent's queue: a worker's progress for the parent's bar."""

    def update(self, n: int = 1) -> None:
        _progress_queue.put(n)


def _init_batch_worker(q: Any) -> None:
    global _progress_queue
    _init_worker()
    _progress_queue = q


def _run_share(to_program: ToProgram, jobs: Sequence[Any], contact: str, solver: str | None, slots: int,
               progress: Any) -> list[Any]:
    """One worker's share: ``jobs`` together on a vector env of ``slots`` robots (one MuJoCo thread)."""
    from odd_gym.vector_env import OddVectorEnv  # noqa: PLC0415 (MuJoCo loads after use_headless_gl(): it reads MUJOCO_GL once)

    env = OddVectorEnv(slots, contact=contact, solver=solver, max_episode_steps=None, nthread=1)
    policies: Callable[[Hashable], Any] = lambda key: _build(key, env.dt)  # noqa: E731
    try:
        return run_batched(env, [to_program(j, env.dt) for j in jobs], policies, progress)
    finally:
        env.close()


def _worker_share(args: tuple[ToProgram, Sequence[Any], str, str | None, int]) -> list[Any]:
    return _run_share(*args, progress=_QueueProgress() if _progress_queue is not None else None)


def run_jobs(jobs: Sequence[Any], to_program: ToProgram, contact: str = "virtual", solver: str | None = None,
             workers: int = 2, slots: int = DEFAULT_SLOTS, progress: Any = None) -> list[Any]:
    """The results of ``jobs`` (in order) run on the batched plant: job ``i`` goes to worker ``i % workers`` (so
    give the longest first: every worker gets its share of them), each worker runs its jobs together on one vector
    env of ``slots`` robots (:func:`odd_gym.tasks.episode.run_batched`). ``workers <= 1`` runs inline.
    ``progress``: a tqdm-like object, ``update(1)`` per finished job. Where a job runs never changes its result."""
    jobs = list(jobs)
    workers = max(1, min(int(workers), len(jobs)))
    if not jobs:
        return []
    shares = [jobs[w::workers] for w in range(workers)]
    if workers == 1:
        return _run_share(to_program, jobs, contact, solver, max(1, int(slots)), progress)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    out: list[Any] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_batch_worker,
                             initargs=(q,)) as pool:
        futures = {pool.submit(_worker_share, (to_program, share, contact, solver, max(1, int(slots)))): w
                   for w, share in enumerate(shares)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(q, progress)
            for fut in done:
                w = futures[fut]
                out[w::workers] = fut.result()
        _drain(q, progress)
    return out


def _drain(q: Any, progress: Any) -> None:
    """Pass the workers' progress counts on to ``progress``."""
    while True:
        try:
            n = q.get_nowait()
        except queue.Empty:
            return
        if progress is not None:
            progress.update(n)
