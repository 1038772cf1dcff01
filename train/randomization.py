"""The training env's settings: domain randomisation, random pushes, action latency, a command curriculum, extra
reward terms and the action map -- the ``env`` section of the training config (:class:`EnvSpec`, typed, read by
:mod:`train.config`). The env that runs them is :class:`train.vec_train.TrainVecEnv` (all robots in one process).

The plant and sensor ranges are the benchmark's own (:class:`odd_gym.randomization.Randomization`, drawn with
:func:`odd_gym.randomization.sample`), optionally widened by ``widen`` (a range ``lo..hi`` of a scale becomes
``lo/widen .. hi*widen`` around 1; absolute ranges grow around their centre). On top of the benchmark ranges: motor
friction (x 0.7 .. 1.3), a slide friction scale, and an action latency of 0 or 1 policy step (5 ms) drawn per robot.
A new robot costs a model compile (~20 ms), so consecutive episodes share one robot for ``resample_steps`` steps (the
sensor-noise streams still differ per episode).

What the network's output does (direct wheel-speed targets, a residual step, a correction of the tuned cascade PID
in full / forward / loops form, the ``ik`` map) is :mod:`policies.action_map`, the one definition the exported policy
uses on the robot too; ``decimation`` k holds each decision for k env steps (the map still acts every step).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from odd_gym.config import EnvConfig
from odd_gym.randomization import Randomization
from policies.action_map import ActionMapSpec


@dataclass(frozen=True)
class TrainRandomization:
    """What the training env randomises (see the module docstring)."""

    enabled: bool = True
    widen: float = 1.0
    """>= 1: widen the benchmark's ranges by this factor (1: exactly the benchmark's)."""
    extended: bool = False
    """also draw the built robot's imperfections (:meth:`odd_gym.randomization.Randomization.extended`: slide
    friction, breakaway and asymmetry, centering play, wheel radii, roller angles and roller friction: the ranges
    system identification does not pin down, docs/deploy.md); their slide friction factor multiplies
    ``slide_friction_scale``'s."""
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
    """Training-only penalties added to the env's reward (the trainer's, not the task's; docs/reward.md):
    ``- lin_sq |v_xy error|^2 - yaw_sq (phidot error)^2 - d_sq (ddot error)^2 - lin_rel (relative planar error)^2
    - pos_sq x_int^2`` (:meth:`penalty`, per env step) ``- du_sq |u_t - u_{t-1}|^2`` (per decision). ODD-v1's
    Huber terms grow only linearly beyond 3 scales and v0's Gaussian kernels not at all beyond ~2 sigma, so a policy
    drifting at 1 m/s loses little more than one off by 0.5 m/s; the squared terms restore the gradient.
    """

    lin_sq: float = 0.0
    yaw_sq: float = 0.0
    d_sq: float = 0.0
    lin_rel: float = 0.0
    """``- lin_rel |v_xy error|^2 / (|v_xy command| + rel_floor)^2``: the planar speed error relative to the
    commanded speed, so that a drift while standing (command 0) costs as much as a 10x larger error at speed
    (ODD-v1's xdot scale of 0.25 m/s prices a 0.1 m/s standing drift at < 0.01 per step)."""
    rel_floor: float = 0.05
    """m/s: the commanded speed below which ``lin_rel`` counts the error against this floor."""
    rel_settle_s: float = 0.0
    """s: ``lin_rel`` counts only on robots neither pushed nor given a new command (nor reset) within the last
    ``rel_settle_s`` seconds, so that it prices a drift once settled and not the lean that catches a push or
    starts a speed change (0: always counts)."""
    rel_cap: float | None = None
    """the largest ``|v_xy error|^2 / (|v_xy command| + rel_floor)^2`` ``lin_rel`` counts per step: a ceiling, so
    that no error costs more than falling ends (None: no ceiling)."""
    pos_sq: float = 0.0
    """``- pos_sq x_int^2`` (1/m^2): the forward position drift, the action map's ``x_int`` input (the integral of
    the forward-speed error, m, +-1 m), which the PID's position loop holds near zero; a drift at a small speed
    grows it without bound where a speed term prices it at the speed's square. Needs ``x_int`` among
    ``env.action.inputs``."""
    du_sq: float = 0.0
    """penalty on the squared step-to-step change of the network's output (summed over its outputs): without it
    the policy learns a 100 Hz limit cycle that holds the motor currents at their limit half of the time."""

    def __post_init__(self) -> None:
        for name in ("lin_sq", "yaw_sq", "d_sq", "lin_rel", "pos_sq", "du_sq"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"extra_reward.{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.rel_floor) and self.rel_floor > 0):
            raise ValueError(f"extra_reward.rel_floor must be > 0 m/s, got {self.rel_floor}")
        if not (math.isfinite(self.rel_settle_s) and self.rel_settle_s >= 0):
            raise ValueError(f"extra_reward.rel_settle_s must be a finite number >= 0 s, got {self.rel_settle_s}")
        if self.rel_cap is not None and not (math.isfinite(self.rel_cap) and self.rel_cap > 0):
            raise ValueError(f"extra_reward.rel_cap must be a finite number > 0 or null, got {self.rel_cap}")

    @property
    def tracking(self) -> bool:
        """Whether any tracking term is on (:meth:`penalty` is 0 otherwise)."""
        return bool(self.lin_sq or self.yaw_sq or self.d_sq or self.lin_rel or self.pos_sq)

    def penalty(self, velocity: np.ndarray, command: np.ndarray, calm_s: np.ndarray | None = None,
                x_int: np.ndarray | None = None) -> np.ndarray:
        """The tracking terms' cost per robot (subtracted from the reward) from the true body velocity and the
        command, both (n, 4) [xdot_B, ydot_B, phidot_B, ddot] (m/s, rad/s); ``calm_s`` (n,): seconds since each
        robot was last pushed, given a new command or reset (``rel_settle_s``; None: all settled); ``x_int`` (n,):
        the action map's forward position drift (m; ``pos_sq``, required when it is on)."""
        e = velocity - command
        lin = e[:, 0] ** 2 + e[:, 1] ** 2
        out = self.lin_sq * lin + self.yaw_sq * e[:, 2] ** 2 + self.d_sq * e[:, 3] ** 2
        if self.lin_rel:
            rel = lin / (np.hypot(command[:, 0], command[:, 1]) + self.rel_floor) ** 2
            if self.rel_cap is not None:
                rel = np.minimum(rel, self.rel_cap)
            if self.rel_settle_s and calm_s is not None:
                rel = np.where(calm_s >= self.rel_settle_s, rel, 0.0)
            out = out + self.lin_rel * rel
        if self.pos_sq:
            if x_int is None:
                raise ValueError("extra_reward.pos_sq needs the action map's x_int")
            out = out + self.pos_sq * np.asarray(x_int) ** 2
        return out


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


@dataclass(frozen=True)
class EnvSpec:
    """The ``env`` section of the training config: everything :class:`train.vec_train.TrainVecEnv` needs."""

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
        if self.extra_reward.pos_sq and "x_int" not in self.action.inputs:
            raise ValueError("extra_reward.pos_sq prices the action map's x_int input: add x_int to "
                             f"env.action.inputs (now {list(self.action.inputs)})")
