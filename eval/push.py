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

:func:`search_program` runs the search as a program of the batched runner
(:func:`odd_gym.tasks.episode.run_batched`, each trial :func:`trial_episode` on its own robot): the rising impulses
``wave`` at a time on as many robots, the bisection one at a time. The result counts the rising trials in order up
to the first failure (those after it in its wave are dropped), so it is the one-trial-at-a-time search's to the
last bit (tests/test_benchmark.py keeps that search as the oracle).

:func:`series_program` records one trial as a time series (pitch, body velocity, wheel currents) for the report's
push-recovery figure; :func:`common_impulses` picks, per direction, the largest impulse every policy survived, so
the policies are compared on the same push.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.runner import policy_key
from odd_gym.params import RobotParams
from odd_gym.tasks.episode import Episode, Program, nominal_params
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
    latency: int = 0
    """the command path's delay in control periods (``eval.runner.RunSpec.latency``)."""


@dataclass
class PushResult:
    policy: str
    direction: str
    survived: float
    """N s: largest impulse survived before the first failure."""
    failed: float
    """N s: smallest impulse that failed (inf when none did up to max_impulse)."""
    trials: list[tuple[float, bool]]


#: What :func:`series_program` logs per policy step (see :mod:`odd_gym.tasks.metrics` for the units).
SERIES_KEYS = ("t", "pitch", "velocity", "current")


def stand(spec: PushSpec, d0: float) -> Scenario:
    """The trial's schedule: zero command for ``settle_s`` then ``observe_s``, from spacing ``d0``, yaw 0."""
    return Scenario(name="push", title="push recovery", paper="", d0=d0,
                    segments=tuple((s, (0.0, 0.0, 0.0, 0.0)) for s in (spec.settle_s, spec.observe_s) if s > 0))


def _series(spec: PushSpec, impulse: float, ok: bool, log: dict[str, np.ndarray]) -> dict:
    out: dict = {"t": log["t"][1:] - spec.settle_s, "pitch": log["pitch"][1:], "velocity": log["velocity"][1:],
                 "current": log["current"][1:]}
    out.update(survived=bool(ok), impulse=float(impulse), policy=spec.policy, direction=spec.direction)
    return out


def trial_episode(spec: PushSpec, impulse: float, dt: float, params=None) -> Episode:
    """One trial, pushed with ``impulse`` (N s) along ``spec.direction``, as an
    :class:`~odd_gym.tasks.episode.Episode` (control period ``dt`` s) on robot ``params`` (None: the default):
    :func:`stand` from the robot's ``d_init``, the push after the settle. Survived: its log's ``terminated`` is
    False."""
    p = params if params is not None else RobotParams.default()
    j = float(impulse) * np.asarray(DIRECTIONS[spec.direction])
    return Episode(policy_key(spec.policy, spec.latency), stand(spec, p.d_init), spec.seed, p,
                   push=(int(round(spec.settle_s / dt)), tuple(j.tolist()), spec.duration_s))


def search_program(spec: PushSpec, dt: float, wave: int = 4) -> Program:
    """The search of the module docstring in ``spec.direction`` on ``spec.robot`` (policy built for the default
    robot), as a program for the batched runner (``dt``: the control period, s); returns its :class:`PushResult`."""
    params = nominal_params(spec.robot)
    trials: list[tuple[float, bool]] = []
    good, bad = 0.0, float("inf")
    n = int(np.floor(spec.max_impulse / spec.step + 1e-9))
    k = 1
    while k <= n and not np.isfinite(bad):
        ks = list(range(k, min(k + wave, n + 1)))
        logs = yield [trial_episode(spec, i * spec.step, dt, params) for i in ks]
        for i, log in zip(ks, logs, strict=True):
            j = i * spec.step
            ok = not bool(log["terminated"])
            trials.append((float(j), ok))
            if ok:
                good = j
            else:
                bad = j
                break
        k += wave
    if np.isfinite(bad):
        for _ in range(spec.refine):
            mid = 0.5 * (good + bad)
            ok = not bool((yield [trial_episode(spec, mid, dt, params)])[0]["terminated"])
            trials.append((float(mid), ok))
            if ok:
                good = mid
            else:
                bad = mid
    return PushResult(policy=spec.policy, direction=spec.direction, survived=good, failed=bad, trials=trials)


def series_program(spec: PushSpec, impulse: float, dt: float) -> Program:
    """One trial of ``spec.policy`` pushed with ``impulse`` (N s) along ``spec.direction`` on the default robot, as
    a program for the batched runner; returns arrays of :data:`SERIES_KEYS` (t in s from the push, pitch rad,
    velocity (n, 4) in B, current (n, 4) A; one row per policy step) plus ``survived``, ``impulse``, ``policy`` and
    ``direction``."""
    log = (yield [trial_episode(spec, impulse, dt)])[0]
    return _series(spec, impulse, not bool(log["terminated"]), log)


def common_impulses(results: list[PushResult]) -> dict[str, float]:
    """Per direction: the largest impulse (N s) every policy survived (0 where one survived none)."""
    out: dict[str, float] = {}
    for r in results:
        out[r.direction] = min(out.get(r.direction, np.inf), r.survived)
    return out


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
