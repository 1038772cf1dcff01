"""Push recovery: the largest horizontal impulse on the body the robot survives while standing still.

Protocol (per policy and direction +x, -x, +y, -y in the world frame, which is B's frame at yaw 0):

1. reset with seed ``seed`` (zero command, d = ``d_init``, yaw 0, pitch 0) and stand ``settle_s`` (1.5 s);
2. ``env.push(impulse, duration_s)`` -- a constant force over 20 ms on the platform's centre of mass;
3. keep standing ``observe_s`` (3 s); the push is survived if the episode did not terminate (no fall, no slide
   end stop).

The impulse rises in ``step`` (0.5 N s) increments from ``step`` up to ``max_impulse`` (20 N s) until the first
failure; then ``refine`` bisection steps between the last survived and the first failed impulse (3 steps:
0.0625 N s resolution). The result is the largest survived impulse before the first failure (0 if even the first
step fell; ``max_impulse`` if none fell, reported as a lower bound). Deterministic: every trial uses the same seed.

:func:`push_series` records one trial as a time series (pitch, body velocity, wheel currents) for the report's
push-recovery figure; :func:`common_impulses` picks, per direction, the largest impulse every policy survived, so
the policies are compared on the same push.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.runner import make_env, make_policy, nominal_params
from odd_gym.tasks.episode import run_episode
from odd_gym.tasks.scenarios import Scenario

DIRECTIONS: dict[str, tuple[float, float]] = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}


@dataclass(frozen=True)
class PushSpec:
    policy: str
    direction: str
    seed: int = 0
    step: float = 0.5
    max_impulse: float = 20.0
    refine: int = 3
    settle_s: float = 1.5
    observe_s: float = 3.0
    duration_s: float = 0.02
    contact: str = "virtual"
    robot: str | None = None
    """the simulated robot (``eval.runner.RunSpec.robot``); the policy is built for the default robot."""
    solver: str | None = None
    """contact-solver settings (``eval.runner.RunSpec.solver``)."""


@dataclass
class PushResult:
    policy: str
    direction: str
    survived: float
    """N s: largest impulse survived before the first failure."""
    failed: float
    """N s: smallest impulse that failed (inf when none did up to max_impulse)."""
    trials: list[tuple[float, bool]]


#: What :func:`push_series` logs per policy step (see :mod:`odd_gym.tasks.metrics` for the units).
SERIES_KEYS = ("t", "pitch", "velocity", "current")


def stand(spec: PushSpec, d0: float) -> Scenario:
    """The trial's schedule: zero command for ``settle_s`` then ``observe_s``, from spacing ``d0``, yaw 0."""
    return Scenario(name="push", title="push recovery", paper="", d0=d0,
                    segments=tuple((s, (0.0, 0.0, 0.0, 0.0)) for s in (spec.settle_s, spec.observe_s) if s > 0))


def trial_log(env, policy, impulse: np.ndarray, spec: PushSpec) -> tuple[bool, dict[str, np.ndarray]]:
    """One push trial (:func:`run_episode` on :func:`stand` with the push after the settle): whether the robot
    survived, and the episode's log."""
    n_settle = int(round(spec.settle_s / env.dt))
    survived = True

    def on_step(k: int, _obs: np.ndarray, _info: dict, terminated: bool) -> None:
        nonlocal survived
        if k == n_settle:
            env.push(impulse, spec.duration_s)
        survived = survived and not terminated

    log = run_episode(env, policy, stand(spec, env.params.d_init), spec.seed, on_step)
    return survived, log


def trial(env, policy, impulse: np.ndarray, spec: PushSpec) -> bool:
    """One push trial; True if the robot survived."""
    return trial_log(env, policy, impulse, spec)[0]


def push_series(spec: PushSpec, impulse: float) -> dict[str, np.ndarray]:
    """One trial of ``spec.policy`` pushed with ``impulse`` (N s) along ``spec.direction``, as arrays of
    :data:`SERIES_KEYS` (t in s from the push, pitch rad, velocity (n, 4) in B, current (n, 4) A; one row per policy
    step) plus ``survived``, ``impulse``, ``policy`` and ``direction``."""
    env = make_env(None, None, spec.contact, spec.solver)
    try:
        policy = make_policy(spec.policy, env.dt)
        ok, log = trial_log(env, policy, float(impulse) * np.asarray(DIRECTIONS[spec.direction]), spec)
    finally:
        env.close()
    out: dict = {"t": log["t"][1:] - spec.settle_s, "pitch": log["pitch"][1:], "velocity": log["velocity"][1:],
                 "current": log["current"][1:]}
    out.update(survived=bool(ok), impulse=float(impulse), policy=spec.policy, direction=spec.direction)
    return out


def common_impulses(results: list[PushResult]) -> dict[str, float]:
    """Per direction: the largest impulse (N s) every policy survived (0 where one survived none)."""
    out: dict[str, float] = {}
    for r in results:
        out[r.direction] = min(out.get(r.direction, np.inf), r.survived)
    return out


def run_push(spec: PushSpec) -> PushResult:
    """Rising impulses then bisection in one direction (see the module docstring)."""
    env = make_env(None if spec.robot is None else nominal_params(spec.robot), None, spec.contact, spec.solver)
    policy = make_policy(spec.policy, env.dt)
    u = np.asarray(DIRECTIONS[spec.direction])
    trials: list[tuple[float, bool]] = []

    def ok(j: float) -> bool:
        res = trial(env, policy, j * u, spec)
        trials.append((float(j), bool(res)))
        return res

    try:
        good, bad = 0.0, float("inf")
        n = int(np.floor(spec.max_impulse / spec.step + 1e-9))
        for k in range(1, n + 1):
            j = k * spec.step
            if ok(j):
                good = j
            else:
                bad = j
                break
        if np.isfinite(bad):
            for _ in range(spec.refine):
                mid = 0.5 * (good + bad)
                if ok(mid):
                    good = mid
                else:
                    bad = mid
    finally:
        env.close()
    return PushResult(policy=spec.policy, direction=spec.direction, survived=good, failed=bad, trials=trials)


def summarize(results: list[PushResult]) -> dict[str, dict[str, float]]:
    """Per policy: {direction: survived N s, ..., "min": overall min, "capped": 1.0 if some direction never fell}."""
    out: dict[str, dict[str, float]] = {}
    for r in results:
        row = out.setdefault(r.policy, {})
        row[r.direction] = r.survived
        row["capped"] = max(row.get("capped", 0.0), 0.0 if np.isfinite(r.failed) else 1.0)
    for row in out.values():
        row["min"] = min(v for k, v in row.items() if k in DIRECTIONS)
    return out
