"""Training env factory: ``ODD-v0`` with domain randomisation, random pushes, action latency, a command
curriculum and an optional residual (acceleration-like) action parameterisation.

One :class:`TrainEnv` wraps an :class:`odd_gym.env.OddEnv` and, every ``resample_steps`` steps (at the next
reset), rebuilds it for a new randomised robot. The plant and sensor ranges are the benchmark's own
(:class:`odd_gym.randomization.Randomization`, drawn with :func:`odd_gym.randomization.sample`), optionally widened by
``widen`` (a range ``lo..hi`` of a scale becomes ``lo/widen .. hi*widen`` around 1; absolute ranges grow
around their centre). On top of the benchmark ranges: motor friction (x 0.7 .. 1.3), a slide friction scale, and
an action latency of 0 or 1 policy step (5 ms) drawn per robot. Rebuilding the MuJoCo model costs ~25 ms, so
consecutive episodes share one robot for ``resample_steps`` steps (the sensor-noise streams still differ per episode).

PID base (``base: pid``): the network's output is a correction on top of the tuned cascade PID
(:class:`policies.pid.CascadePid`, built for the nominal robot as the benchmark builds it),
``a = clip(pid(obs) + residual_scale * u, -1, 1)``; the PID runs beside the exported graph on the robot too
(:mod:`policies.learned`), so the policy starts from the PID's performance and learns what the PID misses.
With ``correction: forward`` the network has one output, a common-mode wheel-speed correction (the same on all
four wheels: forward speed, the balancing axis; the mean of the four wheel rates carries no lateral, yaw or
spacing motion for mirror-symmetric rollers), and leaves ydot, phidot and ddot to the PID.
With ``correction: loops`` the network has three outputs, scaled by ``loop_scale`` to [rad, m/s, m/s] and added
*inside* the PID (:data:`policies.pid.CORRECTION_NAMES`): to the balance loop's pitch reference, to ydot_B and to
the spacing rate before the kinematic mix. The PID's pitch PD stays in the loop, so the network reshapes how hard
the robot leans (the speed transients) and how the groups react to a squeeze, while the PID keeps it upright and
its integrators remove steady offsets.

Residual action (``residual_scale`` > 0, no base): the network's output ``u`` in [-1, 1] is a *change* of the normalised
wheel-speed target, ``a = clip(a_prev + residual_scale * u, -1, 1)``, where ``a_prev`` is the previous action the
observation carries (``layout.OBS_SLICES["prev_action"]``). The wheel speed loop then acts like an acceleration
command, which is what balancing needs. The exported policy (``train/export.py``) bakes the same formula into the
ONNX graph, so on the robot the policy is still obs -> normalised wheel-speed targets.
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
from odd_gym.params import RobotParams
from odd_gym.randomization import Randomization, sample
from policies.pid import CORRECTION_WASHOUT_S

PREV = layout.OBS_SLICES["prev_action"]
CORRECTIONS = ("full", "forward", "loops")
#: default scales of the ``loops`` correction's outputs: rad of pitch reference, m/s of ydot_B, m/s of ddot.
LOOP_SCALE = (0.15, 0.3, 0.3)


class ActionMap:
    """Network output ``u`` (in [-1, 1]^n) -> normalised ODD-v0 action; one object for the training env and the
    training-curve metric, and the formula the exported graph + :mod:`policies.learned` reproduce on the robot."""

    def __init__(self, params: RobotParams, dt: float, base: str | None = None, correction: str = "full",
                 residual_scale: float = 0.0, loop_scale: tuple[float, ...] = LOOP_SCALE,
                 washout_s: float = CORRECTION_WASHOUT_S) -> None:
        if base not in (None, "pid"):
            raise ValueError(f"base must be None or 'pid', got {base!r}")
        if correction not in CORRECTIONS or (correction != "full" and base != "pid"):
            raise ValueError(f"correction must be one of {CORRECTIONS} ('forward' and 'loops' need base: pid)")
        self.base, self.correction = base, correction
        self.residual_scale = float(residual_scale)
        self.loop_scale = np.asarray(loop_scale, dtype=np.float64)
        if correction == "loops" and self.loop_scale.shape != (3,):
            raise ValueError(f"loop_scale needs 3 values (rad, m/s, m/s), got {loop_scale!r}")
        self.size = {"full": layout.ACTION_SIZE, "forward": 1, "loops": 3}[correction]
        self.pid = None
        if base == "pid":
            from policies.pid import CascadePid

            self.pid = CascadePid(params, dt, correction_washout_s=washout_s)

    def reset(self) -> None:
        if self.pid is not None:
            self.pid.reset()

    def __call__(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
        if self.correction == "loops":
            return self.pid.act(obs, correction=self.loop_scale * u)
        return compose(u, obs[PREV], self.residual_scale, self.pid.act(obs) if self.pid is not None else None)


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

    def __init__(self, seed: int = 0, config: EnvConfig | None = None,
                 randomization: TrainRandomization | None = None, pushes: Pushes | None = None,
                 curriculum: Curriculum | None = None, residual_scale: float = 0.0, max_episode_steps: int = 2000,
                 contact: str = "virtual", extra_reward: ExtraReward | None = None, base: str | None = None,
                 correction: str = "full", loop_scale: tuple[float, ...] = LOOP_SCALE, decimation: int = 1,
                 washout_s: float = CORRECTION_WASHOUT_S) -> None:
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        self.base_config = config if config is not None else EnvConfig()
        self.rand = randomization if randomization is not None else TrainRandomization()
        self.pushes = pushes if pushes is not None else Pushes()
        self.curriculum = curriculum if curriculum is not None else Curriculum()
        self.residual_scale = float(residual_scale)
        self.extra = extra_reward if extra_reward is not None else ExtraReward()
        self.base, self.correction, self.loop_scale, self.washout_s = base, correction, tuple(loop_scale), washout_s
        n_act = ActionMap(RobotParams.default(), 0.005, base, correction, residual_scale, loop_scale,
                          washout_s).size  # also validates the combination before any model is built
        self.max_episode_steps = int(max_episode_steps)
        """env steps (policy_dt each), not decisions."""
        if int(decimation) < 1:
            raise ValueError(f"decimation must be >= 1, got {decimation!r}")
        self.decimation = int(decimation)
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
        from odd_gym.env import OddEnv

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
        self.amap = ActionMap(self.nominal, self.env.dt, self.base, self.correction, self.residual_scale,
                              self.loop_scale, self.washout_s)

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


def compose(u: np.ndarray, prev_action: np.ndarray, residual_scale: float, base_action: np.ndarray | None = None):
    """Network output ``u`` -> normalised wheel-speed target: ``clip(base + s u)`` with a base policy,
    ``clip(prev + s u)`` for the residual parameterisation (s > 0), else ``clip(u)``."""
    u = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
    if u.shape == (1,):  # a forward (common-mode) correction
        u = np.repeat(u, 4)
    if base_action is not None:
        return np.clip(base_action + residual_scale * u, -1.0, 1.0)
    if residual_scale > 0:
        return np.clip(prev_action + residual_scale * u, -1.0, 1.0)
    return u


@dataclass(frozen=True)
class EnvSpec:
    """Everything :func:`make_env_fn` needs; built from the YAML config's ``env`` section."""

    config: dict = field(default_factory=dict)
    randomization: dict = field(default_factory=dict)
    pushes: dict = field(default_factory=dict)
    curriculum: dict = field(default_factory=dict)
    residual_scale: float = 0.0
    max_episode_steps: int = 2000
    extra_reward: dict = field(default_factory=dict)
    base: str | None = None
    correction: str = "full"
    loop_scale: tuple[float, ...] = LOOP_SCALE
    decimation: int = 1
    washout_s: float = CORRECTION_WASHOUT_S

    @classmethod
    def from_config(cls, env: dict[str, Any]) -> EnvSpec:
        """From the YAML config's ``env`` section; a missing key takes the field's default (one place for them)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(env) - names
        if unknown:
            raise ValueError(f"unknown env config keys {sorted(unknown)}; known: {sorted(names)}")
        kw = dict(env)
        if "loop_scale" in kw:
            kw["loop_scale"] = tuple(kw["loop_scale"])
        return cls(**kw)

    def action_map(self, params: RobotParams, dt: float) -> ActionMap:
        """The network-output -> action map these settings train with."""
        return ActionMap(params, dt, self.base, self.correction, self.residual_scale, self.loop_scale,
                         self.washout_s)


def make_env_fn(spec: EnvSpec, seed: int):
    """A picklable factory for a (Subproc|Dummy)VecEnv."""

    def _thunk():
        def tup(d):
            return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

        return TrainEnv(seed=seed, config=EnvConfig.from_dict(spec.config),
                        randomization=TrainRandomization(**tup(spec.randomization)),
                        pushes=Pushes(**spec.pushes), curriculum=Curriculum(**spec.curriculum),
                        residual_scale=spec.residual_scale, max_episode_steps=spec.max_episode_steps,
                        extra_reward=ExtraReward(**spec.extra_reward), base=spec.base,
                        correction=spec.correction, loop_scale=tuple(spec.loop_scale), decimation=spec.decimation,
                        washout_s=spec.washout_s)

    return _thunk
