"""The one exceptions module of ODD Gym.

Every error the project raises on purpose derives from :class:`OddGymError`, so a user (or the
robot runtime's supervisor) can catch the whole family in one place.
"""

from __future__ import annotations

from typing import Any

#: Characters of a value a message shows (:func:`brief`).
BRIEF_MAX = 60


def brief(value: Any) -> str:
    """``repr(value)`` for a one-line message: on one line (an array's repr spans several), cut to
    :data:`BRIEF_MAX` characters."""
    try:
        text = " ".join(repr(value).split())
    except Exception:  # noqa: BLE001 - a repr that fails (an int of more than 4300 digits) is no reason to fail here
        text = f"<{type(value).__name__}>"
    return text if len(text) <= BRIEF_MAX else text[:BRIEF_MAX - 3] + "..."


class OddGymError(Exception):
    """Base class of every error raised on purpose by ODD Gym."""


class ConfigError(OddGymError, ValueError):
    """A configuration that cannot be read: an unknown or missing key, a value of the wrong type, out of its range
    or inconsistent with another (:mod:`odd_gym.loader`, the one loader of every config kind; each kind's own error
    derives from this one, so ``except ConfigError`` catches them all)."""


class InvalidParamsError(ConfigError):
    """Robot parameters that describe a robot that cannot be built or driven."""


class InvalidActionError(OddGymError, ValueError):
    """An action (or command) that contains NaN/inf or has the wrong shape."""


class PolicyMismatchError(OddGymError, ValueError):
    """A policy file whose metadata does not match the env or robot it is given."""


class ProtocolError(OddGymError, ValueError):
    """A malformed CAN frame: wrong length, unknown id, out-of-range field."""


class CalibrationError(ConfigError):
    """A sensor calibration file that cannot be read (:mod:`odd_gym.loader`), or a calibration outside what the
    hardware can read or the robot can stand on (``deploy.calibration``)."""
