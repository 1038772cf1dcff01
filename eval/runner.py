"""Run named policies on scenarios: one job -> metrics (:func:`run_spec`), many jobs on a process pool
(:func:`run_many`); one episode -> a log is the task layer's :func:`odd_gym.tasks.episode.run_episode`.

Determinism: a run depends only on (policy, scenario, seed, randomisation, contact). The env is reset with the
seed and a fixed initial state (the scenario's d and yaw, zero pitch); the randomised robot is drawn from the seed
(:func:`odd_gym.randomization.sample`), so every policy meets the same robots and the same sensor-noise streams. The
pool only changes where a job runs, never its result, and results come back in job order.

The policy is built for the *nominal* robot (``policies.make(name, nominal)``): it sees only the observation and
is not told the randomised parameters. Ground truth for the metrics comes from the env's ``info``.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

import policies
from odd_gym.randomization import Randomization, sample
from odd_gym.tasks import metrics
from odd_gym.tasks.episode import LOG_KEYS, make_env, nominal_params, parallel_map, run_episode
from odd_gym.tasks.scenarios import Scenario

__all__ = ["LOG_KEYS", "RunResult", "RunSpec", "make_env", "make_policy", "parallel_map", "run_episode", "run_many",
           "run_spec"]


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


def make_policy(name: str, dt: float, params=None):
    """``policies.make(name)`` for the nominal robot (or ``params``) at control period ``dt``."""
    return policies.make(name, SimpleNamespace(params=params if params is not None else nominal_params(), dt=dt))


def run_spec(spec: RunSpec) -> RunResult:
    """Build the env and policy for ``spec``, run it, compute its metrics."""
    t0 = time.perf_counter()
    nominal = nominal_params(spec.robot)
    if spec.randomization is None:
        params, noise, drawn = nominal, None, {}
    else:
        params, noise, drawn = sample(spec.seed, spec.randomization, nominal)
    env = make_env(params, noise, spec.contact, spec.solver)
    try:
        policy = make_policy(spec.policy, env.dt)
        log = run_episode(env, policy, spec.scenario, spec.seed)
    finally:
        env.close()
    m = metrics.evaluate(log, spec.scenario, env.dt, params.phase_resistance, params.back_emf_constant)
    return RunResult(policy=spec.policy, scenario=spec.scenario.name, seed=spec.seed,
                     randomized=spec.randomization is not None, metrics=m, drawn=drawn,
                     log=log if spec.keep_log else None, wall_s=time.perf_counter() - t0)


def run_many(specs: Iterable[RunSpec], workers: int = 2, progress: Any = None) -> list[RunResult]:
    """Run every spec (see :func:`parallel_map`); results in the order of ``specs``."""
    return parallel_map(run_spec, specs, workers=workers, progress=progress)
