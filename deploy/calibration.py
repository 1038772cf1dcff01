"""Calibration of the real robot's sensors, saved to a JSON file the runtime loads at start-up.

What is calibrated (``python -m deploy --calibrate FILE``, robot upright on its stand, wheels off the ground,
motors unpowered or disarmed; see ``docs/deploy.md``):

* **IMU zero** -- pitch/roll offset (rad) and gyro bias (rad/s) averaged over the calibration window while
  the robot is held still in its reference (upright) pose. Subtracted from every IMU frame.
* **Draw-wire zero** -- the draw-wire reading at a known spacing ``d_ref`` (m, measured with a ruler):
  ``d = raw - draw_wire_zero + d_ref`` is stored as one offset (``d = raw + draw_wire_offset``).
* **Encoder offsets** -- the rotor angle counts of each ESC at the reference pose (the wheel angle the runtime
  tracks is measured from there); not part of the observation, logged for diagnosis.
* **ESC signs** -- +1/-1 per ESC: -1 for a motor mounted mirror-wise: the runtime flips both its feedback and its
  current command, so that a positive current and a positive
  reported rpm both roll the robot forward (``odd_gym.conventions``). The simulated robot needs all +1.

Plain: the standard library, numpy and :mod:`odd_gym.loader` (which reads the file with the refusals of every config
kind); the file also records the robot parameters' digest so a calibration of another robot
configuration is refused.

**Plausibility bounds** (:meth:`Calibration.check`; ``docs/deploy.md``, "Refusals"): a calibration that passes the
type checks but that no working sensor on this robot reads is refused when it is loaded and before it is saved, with
:class:`~odd_gym.errors.CalibrationError`:

* ``tilt_offset``: |pitch|, |roll| offset <= the arming tilt (``Limits.arm_max_pitch``, 0.1 rad). The offset is
  what the IMU reads while the robot is held upright; more than the runtime accepts for arming means the robot was
  not upright during the calibration, or the IMU is mounted askew (fix the mount, do not calibrate it away).
* ``gyro_bias``: each rate <= :data:`MAX_GYRO_BIAS` (20 deg/s): the largest raw zero-rate offset of the MEMS IMUs
  the STM32 board may carry (MPU-6050 +-20 deg/s, BMI055 +-1 deg/s; ``docs/hardware.md``, "IMU"). More means the
  robot turned during the calibration window or the IMU is broken.
* ``draw_wire_offset``: |offset| <= the slides' travel ``d_max - d_min`` (0.3 m): a zero error larger than the whole
  range of d is a wrong ``--d-ref`` or another sensor, not an offset (``--d-ref`` itself must lie in
  ``[d_min, d_max]``; the CLI refuses it before collecting readings).
* ``encoder_offsets``: 0 .. ``deploy.protocol.ANGLE_MAX_COUNTS`` (8191), the C620's rotor-angle range.
* ``esc_signs``: +1 or -1 each (``__post_init__``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from deploy.protocol import ANGLE_MAX_COUNTS
from odd_gym import loader
from odd_gym.errors import CalibrationError, PolicyMismatchError

if TYPE_CHECKING:
    from odd_gym.params import RobotParams

CALIBRATION_VERSION = "odd-calib-v1"
#: rad/s: the largest gyro bias a calibration may hold: 20 deg/s, the largest raw zero-rate offset of the MEMS IMUs
#: the STM32 board may carry (MPU-6050 +-20 deg/s; docs/hardware.md, "IMU"; see the module docstring).
MAX_GYRO_BIAS = math.radians(20.0)
#: The keys a calibration file must name although they have defaults (the defaults are for the simulated robot; a
#: file without them was not written by ``--calibrate``).
_REQUIRED = ("tilt_offset", "gyro_bias", "draw_wire_offset", "encoder_offsets", "esc_signs")


def max_tilt_offset() -> float:
    """rad: the largest IMU tilt offset a calibration may hold: the arming tilt ``Limits.arm_max_pitch``."""
    from deploy.supervisor import Limits  # noqa: PLC0415 (a cycle: deploy.supervisor -> deploy.state -> here)

    return float(Limits().arm_max_pitch)


@dataclass
class Calibration:
    """Offsets applied by :class:`deploy.state.RobotState` to the decoded frames."""

    tilt_offset: tuple[float, float] = (0.0, 0.0)
    """rad: subtracted from the IMU [pitch, roll]."""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """rad/s: subtracted from the IMU rates."""
    draw_wire_offset: float = 0.0
    """m: added to the draw-wire reading."""
    encoder_offsets: tuple[int, int, int, int] = (0, 0, 0, 0)
    """counts: rotor angle of each ESC at the reference pose."""
    esc_signs: tuple[int, int, int, int] = (1, 1, 1, 1)
    """+1 / -1 per ESC (wheel) 1..4: -1 for a mirror-mounted motor."""
    params_digest: str = ""
    """RobotParams.digest() of the robot it was taken on ("" = any)."""
    version: str = CALIBRATION_VERSION
    notes: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.esc_signs) != 4 or any(isinstance(s, bool) or s not in (1, -1) for s in self.esc_signs):
            raise ValueError(f"esc_signs must be four values, each +1 or -1, got {self.esc_signs}")
        s1, s2, s3, s4 = (int(s) for s in self.esc_signs)
        self.esc_signs = (s1, s2, s3, s4)

    def problems(self, params: RobotParams | None = None) -> list[str]:
        """What is implausible about this calibration (the module docstring's bounds; the draw-wire bound needs
        ``params``): one phrase per value out of bounds, [] if none."""
        out = []
        tilt_max = max_tilt_offset()
        for name, v in zip(("pitch", "roll"), self.tilt_offset, strict=True):
            if not abs(v) <= tilt_max:
                out.append(f"tilt_offset {name} {v:+.4f} rad exceeds the arming tilt {tilt_max} rad (the robot was "
                           "not upright during the calibration, or the IMU is mounted askew)")
        for axis, v in zip("xyz", self.gyro_bias, strict=True):
            if not abs(v) <= MAX_GYRO_BIAS:
                out.append(f"gyro_bias {axis} {v:+.4f} rad/s exceeds {MAX_GYRO_BIAS:.3f} rad/s (20 deg/s, the largest "
                           "MEMS zero-rate offset: the robot moved during the calibration, or the IMU is broken)")
        if params is not None:
            travel = float(params.d_max) - float(params.d_min)
            if not abs(self.draw_wire_offset) <= travel:
                out.append(f"draw_wire_offset {self.draw_wire_offset:+.4f} m exceeds the slides' travel d_max - d_min "
                           f"= {travel:.3f} m (a wrong --d-ref, or another sensor)")
        bad = [c for c in self.encoder_offsets if not 0 <= c <= ANGLE_MAX_COUNTS]
        if bad:
            out.append(f"encoder_offsets {list(self.encoder_offsets)} outside the C620's rotor-angle range "
                       f"0..{ANGLE_MAX_COUNTS}")
        return out

    def check(self, params: RobotParams | None = None, source: str = "calibration") -> None:
        """Raise :class:`CalibrationError` (one line) when :meth:`problems` finds any."""
        found = self.problems(params)
        if found:
            raise CalibrationError(f"{source}: implausible: {'; '.join(found)} "
                                   "(docs/deploy.md, \"Refusals\"; recalibrate)")

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path, params_digest: str | None = None,
             params: RobotParams | None = None) -> Calibration:
        """Read a calibration file with the one strict loader (:mod:`odd_gym.loader`). Raises
        :class:`CalibrationError` (a :class:`~odd_gym.errors.ConfigError`, so a ``ValueError``; one line: the file
        and what is wrong) for a file that is unreadable or not a JSON object, another calibration version, a missing
        or unknown key, a value of the wrong kind, an ESC sign other than +1 / -1, a value out of the plausibility
        bounds (the draw-wire bound with ``params``); :class:`PolicyMismatchError` for a calibration of another robot
        configuration."""
        source = f"calibration file {path}"
        data = loader.read_mapping(path, "calibration file", syntax="json", error=CalibrationError,
                                   empty=f" (recalibrate: python -m deploy --calibrate {path})")
        if data.get("version") != CALIBRATION_VERSION:
            raise CalibrationError(f"{source}: calibration version {data.get('version')!r}, expected "
                                   f"{CALIBRATION_VERSION!r} (recalibrate: python -m deploy --calibrate {path})")
        cal = loader.build(cls, data, source=source, required=_REQUIRED,
                           missing_hint=f" (recalibrate: python -m deploy --calibrate {path})", error=CalibrationError)
        if params_digest is not None and cal.params_digest and cal.params_digest != params_digest:
            raise PolicyMismatchError(
                f"{path}: calibration was taken on robot configuration {cal.params_digest[:12]}, "
                f"this runtime runs {params_digest[:12]}: recalibrate (python -m deploy --calibrate {path})"
            )
        cal.check(params, source)
        return cal


def parse_esc_signs(text: str) -> tuple[int, int, int, int]:
    """"1,-1,1,-1" -> (1, -1, 1, -1); ValueError unless exactly four values, each +1 or -1 (1.5 is refused, not
    truncated)."""
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise ValueError(f"need four values +1 / -1, got {text!r}") from None
    if len(vals) != 4 or any(v not in (1.0, -1.0) for v in vals):
        raise ValueError(f"need four values, each +1 or -1, got {text!r}")
    s1, s2, s3, s4 = (int(v) for v in vals)
    return (s1, s2, s3, s4)


def compute_calibration(samples: dict, d_ref: float | None, params_digest: str,
                        esc_signs: tuple[int, int, int, int] = (1, 1, 1, 1),
                        params: RobotParams | None = None) -> Calibration:
    """Calibration from raw (uncalibrated) readings collected by the runtime in dry-run mode.

    ``samples``: ``{"tilt": [[pitch, roll], ...], "gyro": [[x, y, z], ...], "d": [d, ...],
    "angles": [[c1, c2, c3, c4], ...]}``. ``d_ref``: the true spacing (m) during the window, or None to
    leave the draw-wire uncorrected. Raises :class:`CalibrationError` for readings out of the plausibility bounds
    (the module docstring; the draw-wire bound with ``params``): nothing implausible is ever saved.
    """
    def mean(key: str, n: int):
        a = np.asarray(samples.get(key, []), dtype=float)
        if a.size == 0:
            raise ValueError(f"calibration: no {key} readings received (is the STM32 / ESC on the bus?)")
        return a.reshape(-1, n).mean(axis=0)

    tilt = mean("tilt", 2)
    gyro = mean("gyro", 3)
    d_off = 0.0
    if d_ref is not None:
        d_off = float(d_ref - mean("d", 1)[0])
    angles = np.asarray(samples.get("angles", []), dtype=int)
    c1, c2, c3, c4 = (int(c) for c in angles[-1]) if angles.size else (0, 0, 0, 0)
    cal = Calibration(
        tilt_offset=(float(tilt[0]), float(tilt[1])),
        gyro_bias=(float(gyro[0]), float(gyro[1]), float(gyro[2])),
        draw_wire_offset=d_off,
        encoder_offsets=(c1, c2, c3, c4),
        esc_signs=esc_signs,
        params_digest=params_digest,
        notes={"n_imu": int(len(samples.get("tilt", []))), "n_d": int(len(samples.get("d", []))),
               "gyro_std": [float(x) for x in np.asarray(samples["gyro"], float).std(axis=0)]},
    )
    cal.check(params, "calibration readings")
    return cal
