"""Observation and action layout of ``ODD-v0``: named and versioned here once.

The env builds its observation with :func:`build_observation`; the robot runtime (``deploy/``) calls the
same function on what it decoded from the CAN bus, so a policy sees the same vector in both places.
Only what the real robot can measure is in it: the command, the IMU, the wheel encoders, the draw-wire
sensor and the previous action. Pure numpy.

Units: rad, rad/s, m/s^2, m, m/s; the previous action in its normalised form ([-1, 1]).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from odd_gym.errors import InvalidActionError

#: Bump when the observation changes meaning; policy files record it and loading checks it.
OBS_VERSION = "odd-obs-v1"


@dataclass(frozen=True)
class Field:
    """One named block of the observation vector."""

    name: str
    size: int
    unit: str
    doc: str


OBS_FIELDS: tuple[Field, ...] = (
    Field("command", 4, "m/s, m/s, rad/s, m/s", "commanded [xdot_B, ydot_B, phidot_B, ddot] in B"),
    Field("tilt", 2, "rad", "IMU [pitch, roll] (pitch > 0: top leans forward, +B_x)"),
    Field("gyro", 3, "rad/s", "IMU angular rate about [B_x, B_y, B_z]"),
    Field("accel", 3, "m/s^2", "IMU specific force along [B_x, B_y, B_z] (reads +g on z at rest)"),
    Field("wheel_speed", 4, "rad/s", "wheel rates 1..4 from the ESC rpm feedback, + rolls the robot forward"),
    Field("spacing", 1, "m", "draw-wire spacing d"),
    Field("spacing_rate", 1, "m/s", "rate of the draw-wire spacing (filtered difference)"),
    Field("prev_action", 4, "-", "previous normalised action, [-1, 1]"),
)

OBS_SLICES: dict[str, slice] = {}
_start = 0
for _f in OBS_FIELDS:
    OBS_SLICES[_f.name] = slice(_start, _start + _f.size)
    _start += _f.size
OBS_SIZE: int = _start
del _start, _f

#: One name per observation element, e.g. ``"wheel_speed[2]"``.
OBS_NAMES: tuple[str, ...] = tuple(
    f.name if f.size == 1 else f"{f.name}[{i}]" for f in OBS_FIELDS for i in range(f.size)
)

# ---------------------------------------------------------------------------------------------
# Actions
# ---------------------------------------------------------------------------------------------
ACTION_SIZE = 4
#: Action modes: "speed" -- normalised wheel-speed targets for the motor speed loop (the default);
#: "current" -- normalised C620 current commands (bypasses the speed loop).
ACTION_MODES = ("speed", "current")
#: rad/s at the wheel that a normalised speed action of 1.0 stands for (about the M3508 P19 no-load speed).
WHEEL_SPEED_SCALE = 50.0


def action_scale(mode: str, max_current: float) -> float:
    """Physical value of a normalised action of 1.0: rad/s (mode ``speed``) or A (mode ``current``)."""
    if mode == "speed":
        return WHEEL_SPEED_SCALE
    if mode == "current":
        return float(max_current)
    raise ValueError(f"unknown action mode {mode!r}; expected one of {ACTION_MODES}")


def check_action(action: np.ndarray) -> np.ndarray:
    """Validate a normalised action: shape (4,), finite. Returns it as float64 clipped to [-1, 1].

    Raises :class:`InvalidActionError` on NaN/inf or a wrong shape (out-of-range values are clipped).
    """
    a = np.array(action, dtype=np.float64)
    if a.shape != (ACTION_SIZE,):
        raise InvalidActionError(f"action must have shape ({ACTION_SIZE},), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidActionError(f"action contains NaN or inf: {a.tolist()}")
    np.minimum(a, 1.0, out=a)
    np.maximum(a, -1.0, out=a)
    return a


def build_observation(
    command: Sequence[float] | np.ndarray,
    tilt: Sequence[float] | np.ndarray,
    gyro: Sequence[float] | np.ndarray,
    accel: Sequence[float] | np.ndarray,
    wheel_speed: Sequence[float] | np.ndarray,
    spacing: float,
    spacing_rate: float,
    prev_action: Sequence[float] | np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Assemble the observation vector (float32, shape ``(OBS_SIZE,)``) from its named parts (lists or 1-D arrays:
    the robot runtime keeps its values in lists)."""
    obs = np.empty(OBS_SIZE, dtype=np.float32) if out is None else out
    obs[:] = [*command, *tilt, *gyro, *accel, *wheel_speed, spacing, spacing_rate, *prev_action]
    return obs


def split_observation(obs: np.ndarray) -> dict[str, np.ndarray]:
    """Named views into an observation vector (any leading batch shape)."""
    obs = np.asarray(obs)
    return {name: obs[..., s] for name, s in OBS_SLICES.items()}
