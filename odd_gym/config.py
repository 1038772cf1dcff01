"""Configuration of the ``ODD-v0`` task: rates, command ranges, reward weights, termination limits.

Everything a user may want to change about the *task* lives here (the *robot* is :class:`RobotParams`).
``EnvConfig.from_dict`` / ``EnvConfig.from_yaml`` read the same fields from a mapping / a YAML file with the one
strict loader (:mod:`odd_gym.loader`): unknown keys refused with a did-you-mean, every value type-checked, each
problem one :class:`~odd_gym.errors.ConfigError` line naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from odd_gym import loader
from odd_gym.errors import ConfigError  # the one config error (re-exported: ``from odd_gym.config import ConfigError``)

#: m/s, m/s, rad/s, m/s: the largest component of a command, scripted or drawn (about 20x the default robot's top
#: speed): beyond it a command is a unit mistake, not a task, and far beyond it no float32 observation holds it.
MAX_COMMAND = 100.0
#: s: the policy period lies in [MIN_POLICY_DT, MAX_POLICY_DT], the MuJoCo timestep in [MIN_PHYSICS_DT, MAX_PHYSICS_DT]
#: (a 10 kHz policy at most: the IMU's delay buffer holds imu_delay / policy_dt samples; 100 kHz physics at most).
MIN_POLICY_DT, MAX_POLICY_DT = 1e-4, 1.0
MIN_PHYSICS_DT, MAX_PHYSICS_DT = 1e-5, 0.01
#: The reward's weights lie within +-MAX_WEIGHT, its scales (and kernel widths) at or above MIN_SCALE: a reward of
#: such numbers stays finite (a scale of 5e-324 made it -inf).
MAX_WEIGHT, MIN_SCALE = 1e6, 1e-6


@dataclass(frozen=True)
class CommandRanges:
    """Per-episode command sampling. Each component is drawn uniformly in [-max, max] (units of the command
    vector [m/s, m/s, rad/s, m/s]) and set to zero with probability ``p_zero``; the command is redrawn
    every ``hold_min_s``..``hold_max_s`` seconds."""

    xdot_max: float = 0.8
    ydot_max: float = 0.5
    phidot_max: float = 1.5
    ddot_max: float = 0.12
    p_zero: float = 0.3
    p_stand: float = 0.1
    """probability that a whole command is zero (stand still)."""
    hold_min_s: float = 1.5
    hold_max_s: float = 4.0
    d_margin: float = 0.02
    """m: a spacing command is zeroed while d is within this margin of a slide end stop it moves towards."""

    def __post_init__(self) -> None:
        loader.check_fields(self, source="env config commands")
        if not (0 <= self.p_zero <= 1 and 0 <= self.p_stand <= 1):
            raise ConfigError(f"commands: p_zero and p_stand are probabilities in [0, 1], got {self.p_zero}, "
                              f"{self.p_stand}")
        if self.d_margin < 0:
            raise ConfigError(f"commands: d_margin must be >= 0, got {self.d_margin}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (each term is reported in ``info['reward_terms']``)."""

    track_lin: float = 1.0
    """exp(-|v_xy error|^2 / sigma_lin^2)"""
    track_yaw: float = 0.5
    """exp(-(phidot error)^2 / sigma_yaw^2)"""
    track_d: float = 0.5
    """exp(-(ddot error)^2 / sigma_d^2)"""
    alive: float = 0.5
    tilt: float = 2.0
    """penalty on pitch^2 (rad^2)"""
    effort: float = 0.05
    """penalty on mean (current / max_current)^2"""
    action_rate: float = 0.1
    """penalty on mean (action - previous action)^2"""
    sigma_lin: float = 0.25
    sigma_yaw: float = 0.5
    sigma_d: float = 0.05

    def __post_init__(self) -> None:
        loader.check_fields(self, source="env config reward")
        _bounded(self, "reward", ("sigma_lin", "sigma_yaw", "sigma_d"))


@dataclass(frozen=True)
class MeasuredReward:
    """``ODD-v1``'s reward: per policy step, what the benchmark measures (docs/reward.md; checked against the
    benchmark's ranking of controllers by ``python -m eval.reward_check``).

    ``r = alive - sum_c w_c H(e_c / s_c) - energy * P / power_ref - end_stop * m^2``, and ``-fall`` on the step that
    ends the episode (a fall or a slide at its end stop), where

    * ``e_c``: the error of the true body velocity component ``c`` of [xdot_B, ydot_B, phidot_B, ddot] against the
      command; ``s_c``: its scale, near the tuned PID's RMSE on command schedules with all four commands varying
      (``eval.varied``), so a controller's return moves with its RMSE where controllers differ;
    * ``H(x) = x^2 / (2 delta)`` for ``|x| < delta``, ``|x| - delta / 2`` beyond (Huber, slope 1 at ``delta``):
      quadratic as the RMSE is, linear for the transients of a command step that no controller avoids;
    * ``P``: battery power of the four motors from the motor model, ``sum_k (R i_k + K_e w_k) i_k`` (W; copper loss
      plus mechanical power, regeneration not counted: the benchmark's energy);
    * ``m = max(0, 1 - gap / end_stop_margin)``, ``gap`` the distance of d to the nearer slide end stop (m).
    """

    alive: float = 5.0
    """per step: above the mean cost of the other terms on the training distribution (the clone's is ~2.6 there:
    full command ranges, pushes, randomised robots), so that staying up always pays; a constant per step, it does
    not change how runs of equal length rank."""
    track_xdot: float = 0.25
    track_ydot: float = 0.25
    track_phidot: float = 0.25
    track_ddot: float = 0.25
    scale_xdot: float = 0.25
    """m/s"""
    scale_ydot: float = 0.04
    """m/s"""
    scale_phidot: float = 0.1
    """rad/s"""
    scale_ddot: float = 0.02
    """m/s"""
    huber_delta: float = 3.0
    """in units of the scale: quadratic within +-delta scales, linear beyond."""
    energy: float = 0.1
    power_ref: float = 20.0
    """W: the battery power that costs ``energy`` per step (the tuned PID draws ~5 W on varied commands)."""
    end_stop: float = 1.0
    end_stop_margin: float = 0.02
    """m: the slide end-stop term grows from 0 at this gap to 1 at the stop."""
    fall: float = 400.0
    """one-off cost of a fall or end stop (besides the alive bonus of the rest of the episode, which it forfeits)."""

    def __post_init__(self) -> None:
        loader.check_fields(self, source="env config measured")
        for name in ("scale_xdot", "scale_ydot", "scale_phidot", "scale_ddot", "huber_delta", "power_ref",
                     "end_stop_margin"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"reward: {name} must be > 0, got {getattr(self, name)}")
        for name in ("track_xdot", "track_ydot", "track_phidot", "track_ddot", "energy", "end_stop", "fall"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"reward: {name} must be >= 0 (a weight of a cost), got {getattr(self, name)}")
        _bounded(self, "measured", ("scale_xdot", "scale_ydot", "scale_phidot", "scale_ddot", "huber_delta",
                                    "power_ref", "end_stop_margin"))


def _bounded(section: Any, name: str, scales: tuple[str, ...]) -> None:
    """The reward section's weights within +-MAX_WEIGHT, its ``scales`` in [MIN_SCALE, MAX_WEIGHT]."""
    for f in dataclasses.fields(section):
        v = getattr(section, f.name)
        if f.name in scales and not MIN_SCALE <= v <= MAX_WEIGHT:
            raise ConfigError(f"{name}: {f.name} must lie in [{MIN_SCALE:g}, {MAX_WEIGHT:g}], got {v}")
        if abs(v) > MAX_WEIGHT:
            raise ConfigError(f"{name}: {f.name} must lie within +-{MAX_WEIGHT:g}, got {v}")


#: ``EnvConfig.reward_kind`` values: ``measured`` (:class:`MeasuredReward`, ODD-v1) or ``kernels``
#: (:class:`RewardWeights`, ODD-v0's exp-kernel reward).
REWARD_KINDS = ("measured", "kernels")


@dataclass(frozen=True)
class EnvConfig:
    """Task configuration of ``ODD-v0``."""

    policy_dt: float = 0.005
    """s: control period of the policy (200 Hz)."""
    physics_dt: float | None = None
    """s: MuJoCo timestep; None -> the contact model's default (2.5 ms virtual, 0.5 ms rollers).
    The motor speed loop runs at this rate."""
    commands: CommandRanges = field(default_factory=CommandRanges)
    reward: RewardWeights = field(default_factory=RewardWeights)
    """ODD-v0's reward (``reward_kind: kernels``)."""
    measured: MeasuredReward = field(default_factory=MeasuredReward)
    """ODD-v1's reward (``reward_kind: measured``, the default)."""
    reward_kind: str = "measured"
    max_pitch: float = 0.6
    """rad: the episode ends (a fall) when |pitch| exceeds this."""
    slide_stop_tol: float = 0.002
    """m: the episode ends when d comes within this of d_min or d_max (a slide hits its end stop)."""
    init_pitch_max: float = 0.05
    """rad: initial pitch drawn uniformly in [-max, max]."""
    init_d_random: bool = True
    """draw the initial spacing uniformly in [d_min + 2 margin, d_max - 2 margin] (else params.d_init)."""

    def __post_init__(self) -> None:
        loader.check_fields(self, source="env config")  # the types, as from a file (NaN, None, a string refused)
        if self.policy_dt <= 0:
            raise ConfigError(f"policy_dt must be > 0, got {self.policy_dt}")
        if self.physics_dt is not None and self.physics_dt <= 0:
            raise ConfigError(f"physics_dt must be > 0, got {self.physics_dt}")
        if not MIN_POLICY_DT <= self.policy_dt <= MAX_POLICY_DT:
            raise ConfigError(f"policy_dt must lie in [{MIN_POLICY_DT:g}, {MAX_POLICY_DT:g}] s, got {self.policy_dt}")
        if self.physics_dt is not None and not MIN_PHYSICS_DT <= self.physics_dt <= MAX_PHYSICS_DT:
            raise ConfigError(f"physics_dt must lie in [{MIN_PHYSICS_DT:g}, {MAX_PHYSICS_DT:g}] s, got "
                              f"{self.physics_dt}")
        if not 0 < self.max_pitch <= math.pi / 2:
            raise ConfigError(f"max_pitch must lie in (0, pi/2] rad, got {self.max_pitch}")
        if not 0 <= self.init_pitch_max < self.max_pitch:
            raise ConfigError(f"init_pitch_max must lie in [0, max_pitch = {self.max_pitch}) rad (else every "
                              f"episode starts as a fall), got {self.init_pitch_max}")
        if self.slide_stop_tol < 0:
            raise ConfigError(f"slide_stop_tol must be >= 0, got {self.slide_stop_tol}")
        if self.reward_kind not in REWARD_KINDS:
            raise ConfigError(f"reward_kind must be one of {REWARD_KINDS}, got {self.reward_kind!r}")
        if self.reward_kind == "measured" and self.reward != RewardWeights():
            raise ConfigError("reward: ODD-v0's exp-kernel weights do nothing with reward_kind 'measured' (ODD-v1's "
                              "weights are 'measured:'); set reward_kind: kernels to use them")
        c = self.commands
        if not 0 < c.hold_min_s <= c.hold_max_s:
            raise ConfigError("commands: need 0 < hold_min_s <= hold_max_s")
        if min(c.xdot_max, c.ydot_max, c.phidot_max, c.ddot_max) < 0:
            raise ConfigError("commands: ranges must be >= 0")
        if max(c.xdot_max, c.ydot_max, c.phidot_max, c.ddot_max) > MAX_COMMAND:
            raise ConfigError(f"commands: ranges must be <= {MAX_COMMAND:g} (m/s, rad/s; MAX_COMMAND)")

    @classmethod
    def v0(cls, **changes: Any) -> EnvConfig:
        """ODD-v0's task: the exp-kernel reward (:class:`RewardWeights`)."""
        return cls(reward_kind="kernels", **changes)

    def replace(self, **changes: Any) -> EnvConfig:
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "") -> EnvConfig:
        """Build from a mapping of the fields that differ from the defaults (:func:`odd_gym.loader.build`: unknown
        keys, wrong types and values out of range refused, one :class:`ConfigError` line; ``source`` starts it). A
        mapping written before ODD-v1 (``reward`` given, no ``reward_kind``) reads as ``reward_kind: kernels``."""
        if isinstance(data, dict) and "reward" in data and "reward_kind" not in data:
            # written before ODD-v1 (a run folder's config, a shipped policy's provenance): the kernels were the reward
            data = {**data, "reward_kind": "kernels"}
        return loader.build(cls, data, source=source)

    @classmethod
    def from_yaml(cls, path: str | Path) -> EnvConfig:
        """Read the fields from a YAML file (:mod:`odd_gym.yamlio`: duplicate keys and non-text refused, one line);
        an empty file is refused too (name at least one field, or use ``EnvConfig()``)."""
        what = "env config file"
        data = loader.read_mapping(path, what, empty=": name the fields that differ from the defaults")
        return cls.from_dict(data, source=f"{what} {path}")

    def to_dict(self) -> dict[str, Any]:
        """Plain data of every field (nested sections as dicts): :meth:`from_dict` reads it back to this config."""
        result: dict[str, Any] = loader.to_plain(self)
        return result
