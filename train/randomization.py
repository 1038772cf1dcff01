"""Training env factory: ``ODD-v0`` with domain randomisation, random pushes, action latency, a command
curriculum and an optional residual (acceleration-like) action parameterisation.

One :class:`TrainEnv` wraps an :class:`odd_gym.env.OddEnv` and, every ``resample_steps`` steps (at the next
reset), rebuilds it for a new randomised robot. The plant and sensor ranges are the benchmark's own
(:class:`odd_gym.randomization.Randomization`, drawn with :func:`odd_gym.randomization.sample`), optionally widened by
``widen`` (a range ``lo..hi`` of a scale becomes ``lo/widen .. hi*widen`` around 1; absolute ranges grow
around their centre). On top of the benchmark ranges: motor friction (x 0.7 .. 1.3), a slide friction scale, and
an action latency of 0 or 1 policy step (5 ms) drawn per robot. Rebuilding the MuJoCo model costs ~25 ms, so
consecutive episodes share one robot for ``resample_steps`` steps (the sensor-noise streams still differ per episode).

What the network's output does (direct wheel-speed targets, a residual step, a correction of the tuned cascade PID
in full / forward / loops form) is :class:`policies.action_map.ActionMap`, the one definition the exported policy
uses on the robot too; ``decimation`` k holds each decision for k env steps (the map still acts every step).

The env section of the training config is :class:`EnvSpec` (typed, read by :mod:`train.config`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.env import OddEnv
from odd_gym.params import RobotParams
from odd_gym.randomization import Randomization, sample
from policies.action_map import ActionMapSpec

PREV = layout.OBS_SLICES["prev_action"]


@dataclass(frozen=True)
class TrainRandomization:
    """What the training env randomises (see the module docstring)."""

    enabled: bool = True
    widen: float = 1.0
    """>= 1: widen the benchmark's ranges by this factor (1: exactly the benchmark's)."""
    resample_steps: int = 8000
    """a new randomised robot at the first reset after this many steps on the current one (a model rebuild
    costs ~25 ms, 300 env steps; early in training episodes are short, so counting episodes would rebuild often)."""
    motor_friction_scale: tuple[float, float] = (0.7, 1.3)
    slide_friction_scale: tuple[float, float] = (0.5, 1.5)
    action_latency_p: float = 0.5
    """probability that a robot applies actions one policy step late (5 ms)."""
    nominal_p: float = 0.1
    """probability that a robot is the nominal one with default sensor noise."""


@dataclass(frozen=True)
class Pushes:
    """Random horizontal pushes on the body, ``rate`` per second on average, impulse ``U(min, max_impulse)`` N s
    (scaled by the curriculum) in a random world direction over ``duration`` s."""

    enabled: bool = True
    rate: float = 0.3
    max_impulse: float = 20.0
    duration: float = 0.02
    min_impulse: float = 0.0
    """N s: impulses are drawn in [min_impulse, max_impulse] (both scaled by the curriculum)."""


@dataclass(frozen=True)
class ExtraReward:
    """Quadratic tracking penalties added to the env's reward during training (``odd_gym.config.RewardWeights``
    has only Gaussian kernels, whose gradient vanishes for errors beyond ~2 sigma: a policy that drifts at 1 m/s
    loses no more than one off by 0.5 m/s). ``- lin_sq |v_xy error|^2 - yaw_sq (phidot error)^2 - d_sq (ddot error)^2
- du_sq |u_t - u_{t-1}|^2``.
    """

    lin_sq: float = 0.0
    yaw_sq: float = 0.0
    d_sq: float = 0.0
    du_sq: float = 0.0
    """penalty on the squared step-to-step change of the network's output (summed over its outputs): without it
    the policy learns a 100 Hz limit cycle that holds the motor currents at their limit half of the time."""


@dataclass(frozen=True)
class Curriculum:
    """Command ranges and push impulses grow linearly from ``start`` x to 1 x over the first ``ramp`` fraction
    of training."""

    start: float = 0.3
    ramp: float = 0.5

    def scale(self, progress: float) -> float:
        if self.ramp <= 0:
            return 1.0
        return float(self.start + (1.0 - self.start) * min(1.0, max(0.0, progress) / self.ramp))


def widen_ranges(r: Randomization, widen: float) -> Randomization:
    """The benchmark's ranges widened by ``widen`` (>= 1); ``widen == 1`` returns them unchanged."""
    if widen <= 1.0:
        return r
    out = {}
    for f in dataclasses.fields(r):
        lo, hi = getattr(r, f.name)
        if f.name.endswith("_scale"):
            out[f.name] = (lo / widen, hi * widen)
        else:  # absolute: grow around the centre, stay >= 0
            c, h = 0.5 * (lo + hi), 0.5 * (hi - lo) * widen
            out[f.name] = (max(0.0, c - h), c + h)
    return Randomization(**out)


class TrainEnv(gym.Env):
    """``ODD-v0`` for training: see the module docstring. Observation and action spaces are ODD-v0's."""

    metadata = {"render_modes": []}

    def __init__(self, seed: int = 0, spec: EnvSpec | None = None, contact: str = "virtual") -> None:
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        self.spec = spec = spec if spec is not None else EnvSpec()
        self.base_config, self.rand, self.pushes = spec.config, spec.randomization, spec.pushes
        self.curriculum, self.extra, self.action = spec.curriculum, spec.extra_reward, spec.action
        n_act = spec.action.output_size
        self.max_episode_steps = spec.max_episode_steps
        """env steps (policy_dt each), not decisions."""
        self.decimation = spec.decimation
        self.contact = contact
        self.nominal = RobotParams.default()
        self.ranges = widen_ranges(Randomization(), self.rand.widen)
        self.rng = np.random.default_rng(seed)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(layout.OBS_SIZE,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.progress = 0.0
        self._episodes = 0
        self.env: Any = None
        self.latency = False
        self._build()

    # -- curriculum hook (called through VecEnv.env_method) --------------------------------------
    def set_progress(self, progress: float) -> None:
        self.progress = float(progress)

    def _config(self) -> EnvConfig:
        s = self.curriculum.scale(self.progress)
        c = self.base_config.commands
        cmds = dataclasses.replace(c, xdot_max=c.xdot_max * s, ydot_max=c.ydot_max * s,
                                   phidot_max=c.phidot_max * s, ddot_max=c.ddot_max * s)
        return self.base_config.replace(commands=cmds)

    def _build(self) -> None:
        r = self.rand
        if r.enabled and self.rng.random() >= r.nominal_p:
            params, noise, _ = sample(int(self.rng.integers(2**31)) + 1_000_000, self.ranges, self.nominal)
            mf = self.rng.uniform(*r.motor_friction_scale)
            sf = self.rng.uniform(*r.slide_friction_scale)
            params = params.replace(motor_coulomb_friction=params.motor_coulomb_friction * mf,
                                    motor_viscous_friction=params.motor_viscous_friction * mf,
                                    slide_friction=params.slide_friction * sf)
            self.latency = bool(self.rng.random() < r.action_latency_p)
        else:
            params, noise = self.nominal, None
            self.latency = False
        if self.env is not None:
            self.env.close()
        self._robot_steps = 0
        self.env = OddEnv(params=params, config=self._config(), contact=self.contact, sensor_noise=noise)
        # the PID base is built for the nominal robot, as the benchmark and the robot build it
        self.amap = self.action.build(self.nominal, self.env.dt)

    # -- Gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._episodes += 1
        if self._robot_steps >= self.rand.resample_steps:
            self._build()
        self.env.config = self._config()  # curriculum: the env reads config.commands when it samples
        obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)), options=options)
        info: dict = {}
        self._steps = 0
        self._pending = np.zeros(4)
        self._u_prev = np.zeros(self.action_space.shape[0])
        self._push_p = self.pushes.rate * self.env.dt if self.pushes.enabled else 0.0
        self.amap.reset()
        self._obs = obs
        return obs, info

    def step(self, u: np.ndarray):
        """One decision: the network output ``u`` is held for ``decimation`` env steps (the PID base, if any,
        still acts every env step); the reward is the mean over them, so its weights keep their per-step
        meaning."""
        u_now = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
        du = u_now - self._u_prev
        self._u_prev = u_now
        total, n, terminated, truncated = 0.0, 0, False, False
        while n < self.decimation:
            obs, reward, terminated, full = self._env_step(u_now)
            total += reward
            n += 1
            truncated = self._steps >= self.max_episode_steps and not terminated
            if terminated or truncated:
                break
        reward = total / n - self.extra.du_sq * float(du @ du)
        # A slim info: the vectorised env deep-copies every info dict each step (~20 % of the time).
        return obs, reward, terminated, truncated, {"fell": full["fell"]}

    def _env_step(self, u: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        a = self.amap(u, self._obs)
        if self._push_p and self.rng.random() < self._push_p:
            ang = self.rng.uniform(0, 2 * math.pi)
            push = self.pushes
            j = self.rng.uniform(push.min_impulse, push.max_impulse) * self.curriculum.scale(self.progress)
            self.env.push(np.array([j * math.cos(ang), j * math.sin(ang)]), self.pushes.duration)
        applied = self._pending if self.latency else a
        self._pending = a
        obs, reward, terminated, _, full = self.env.step(applied)
        x = self.extra
        if x.lin_sq or x.yaw_sq or x.d_sq:
            e = full["body_velocity"] - full["command"]
            reward -= x.lin_sq * (e[0] * e[0] + e[1] * e[1]) + x.yaw_sq * e[2] * e[2] + x.d_sq * e[3] * e[3]
        obs[PREV] = a  # what the policy commanded (the robot runtime records the same)
        self._obs = obs
        self._steps += 1
        self._robot_steps += 1
        return obs, reward, terminated, full

    def close(self) -> None:
        if self.env is not None:
            self.env.close()


@dataclass(frozen=True)
class EnvSpec:
    """The ``env`` section of the training config: everything :class:`TrainEnv` needs."""

    config: EnvConfig = field(default_factory=EnvConfig)
    """the task (:class:`odd_gym.config.EnvConfig`): rates, command ranges, reward weights, limits."""
    randomization: TrainRandomization = field(default_factory=TrainRandomization)
    pushes: Pushes = field(default_factory=Pushes)
    curriculum: Curriculum = field(default_factory=Curriculum)
    extra_reward: ExtraReward = field(default_factory=ExtraReward)
    action: ActionMapSpec = field(default_factory=ActionMapSpec)
    """network output -> wheel command (:mod:`policies.action_map`), exported with the policy."""
    max_episode_steps: int = 2000
    """env steps (policy_dt each): 10 s."""
    decimation: int = 1
    """k: the network decides every k env steps and its output is held (the action map acts every step)."""

    def __post_init__(self) -> None:
        if self.decimation < 1:
            raise ValueError(f"decimation must be >= 1, got {self.decimation!r}")
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps!r}")


def make_env_fn(spec: EnvSpec, seed: int):
    """A picklable factory of one :class:`TrainEnv` (for a vectorised env)."""

    def _thunk() -> TrainEnv:
        return TrainEnv(seed=seed, spec=spec)

    return _thunk
