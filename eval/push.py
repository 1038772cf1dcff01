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


def trial(env, policy, impulse: np.ndarray, spec: PushSpec, log: dict[str, list] | None = None) -> bool:
    """One push trial; True if the robot survived. ``log``: lists of :data:`SERIES_KEYS` to append each step to
    (time counted from the push)."""
    p = env.params
    obs, _ = env.reset(seed=spec.seed, options={"command": np.zeros(4), "d": p.d_init, "yaw": 0.0, "pitch": 0.0})
    policy.reset()
    n_settle = int(round(spec.settle_s / env.dt))
    n_obs = int(round(spec.observe_s / env.dt))
    for k in range(n_settle + n_obs):
        if k == n_settle:
            env.push(impulse, spec.duration_s)
        obs, _, terminated, _, info = env.step(policy.act(obs))
        if log is not None:
            log["t"].append(info["time"] - spec.settle_s)
            log["pitch"].append(info["pitch"])
            log["velocity"].append(np.array(info["body_velocity"]))
            log["current"].append(np.array(info["wheel_currents"]))
        if terminated:
            return False
    return True


def push_series(spec: PushSpec, impulse: float) -> dict[str, np.ndarray]:
    """One trial of ``spec.policy`` pushed with ``impulse`` (N s) along ``spec.direction``, as arrays of
    :data:`SERIES_KEYS` (t in s from the push, pitch rad, velocity (n, 4) in B, current (n, 4) A) plus
    ``survived``, ``impulse``, ``policy`` and ``direction``."""
    from eval.runner import make_env, make_policy

    env = make_env(None, None, spec.contact, spec.solver)
    try:
        policy = make_policy(spec.policy, env.dt)
        log: dict[str, list] = {k: [] for k in SERIES_KEYS}
        ok = trial(env, policy, float(impulse) * np.asarray(DIRECTIONS[spec.direction]), spec, log)
    finally:
        env.close()
    out: dict = {k: np.asarray(v, dtype=float) for k, v in log.items()}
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
    from eval.runner import make_env, make_policy, nominal_params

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
