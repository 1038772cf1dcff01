"""Run a policy through a scenario (:func:`run_episode`) on an env for a given robot (:func:`make_env`), and map a
function over many jobs on a process pool (:func:`parallel_map`). The task layer's runner: eval, training and the
runtime benchmark all use it; it takes policy *objects* (anything with ``reset()`` and ``act(obs)``), so it needs no
policy code.

Determinism: an episode depends only on (policy, scenario, seed, robot, contact). The env is reset with the seed and
a fixed initial state (the scenario's d and yaw, zero pitch). Ground truth for the metrics comes from the env's
``info``; the log's fields are :data:`LOG_KEYS` (:mod:`odd_gym.tasks.metrics` reads them). A caller that needs more
of an episode than the log (a push at a given step, a rendered frame, the plant's state) passes a per-step hook
(:data:`StepHook`) rather than writing a loop of its own.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

import odd_gym
from odd_gym.params import RobotParams
from odd_gym.tasks.scenarios import Scenario

#: ``on_step(k, obs, info, terminated)``: called by :func:`run_episode` after the reset (k = 0) and after every step k,
#: with the observation the policy acts on next, the env's ``info`` and whether the step ended the episode.
StepHook = Callable[[int, np.ndarray, dict, bool], None]

LOG_KEYS = ("t", "command", "velocity", "d", "pitch", "B", "L", "R", "current", "wheel_speed", "reward")


def nominal_params(robot: str | None = None):
    """The default robot, or ``robot`` (a profile name or YAML path, :meth:`RobotParams.load`)."""
    return RobotParams.default() if robot is None else RobotParams.load(robot)


def make_env(params=None, noise=None, contact: str = "virtual", solver=None):
    """An ``OddEnv`` (no time limit) for the given robot, sensor noise, contact model and contact-solver settings
    (None: the default, :mod:`odd_gym.model.solver`)."""
    odd_gym.use_headless_gl()
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo loads after use_headless_gl(): it reads MUJOCO_GL once)

    return OddEnv(params=params, contact=contact, sensor_noise=noise, solver=solver)


def run_episode(env, policy, scenario: Scenario, seed: int, on_step: StepHook | None = None) -> dict[str, np.ndarray]:
    """Run ``policy`` through ``scenario`` on ``env``; return the log (see :mod:`odd_gym.tasks.metrics`).

    Stops early when the env terminates (fall, slide end stop or an unstable simulation). ``log["reward"][k]`` is
    the env's reward of step ``k`` (0 at the reset), so ``log["reward"].sum()`` is the episode's return.
    ``on_step`` (:data:`StepHook`) sees the episode as it runs; what it does to the env (a push) acts from the next
    step on."""
    cmds = scenario.step_commands(env.dt)
    obs, info = env.reset(seed=int(seed), options={"command": cmds[0], "d": scenario.d0, "yaw": scenario.yaw0,
                                                   "pitch": 0.0})
    policy.reset()
    n = len(cmds)
    log = {
        "t": np.zeros(n + 1), "command": np.zeros((n + 1, 4)), "velocity": np.zeros((n + 1, 4)),
        "d": np.zeros(n + 1), "pitch": np.zeros(n + 1), "B": np.zeros((n + 1, 3)), "L": np.zeros((n + 1, 3)),
        "R": np.zeros((n + 1, 3)), "current": np.zeros((n + 1, 4)), "wheel_speed": np.zeros((n + 1, 4)),
        "reward": np.zeros(n + 1),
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
    if on_step is not None:
        on_step(0, obs, info, False)
    fell = end_stop = False
    last = cmds[0]
    k = 0
    for k in range(1, n + 1):
        c = cmds[k - 1]
        if not np.array_equal(c, last):
            env.set_command(c)
            last = c
        obs, reward, terminated, _, info = env.step(policy.act(obs))
        record(k, info)
        log["reward"][k] = reward
        if on_step is not None:
            on_step(k, obs, info, terminated)
        if terminated:
            fell, end_stop = bool(info["fell"]), bool(info["slide_end_stop"])
            break
    out = {key: v[: k + 1].copy() for key, v in log.items()}
    out["fell"] = np.array(fell)
    out["end_stop"] = np.array(end_stop)
    return out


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
