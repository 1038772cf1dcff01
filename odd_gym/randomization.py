"""Domain randomisation of the ODD robot: the ranges of the benchmark's robustness part, used by training too.

:class:`Randomization` holds the ranges; :func:`sample` draws one randomised robot (plant parameters and sensor
noise) from a seed. The draw depends only on the seed and the ranges, so seed ``s`` is the same robot for every
policy and every scenario (a paired comparison). The policy is never told: it is built for the nominal robot.

Ranges (uniform unless stated):

==========================  =====================================================================
payload mass                x 0.7 .. 1.3 of ``payload_mass`` (+-30 %)
payload CoM height          x 0.8 .. 1.2 of ``payload_com_height`` (+-20 %)
ground friction             0.6 .. 1.1 (``ground_friction``, absolute)
motor torque constant       x 0.9 .. 1.1 of ``torque_constant`` (+-10 %; back-EMF constant unchanged)
current-loop time constant  x 0.5 .. 2 of ``current_loop_tau`` (log-uniform)
IMU noise                   x 0.5 .. 2 of every IMU noise and bias std (tilt, gyro, accel; log-uniform)
IMU delay                   0 .. 10 ms (``imu_delay``, absolute; applied in whole 5 ms samples by the IMU model)
==========================  =====================================================================
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from odd_gym.params import RobotParams
from odd_gym.sensors import SensorNoise

#: Salt of the randomisation stream (kept apart from the env's own seed stream).
_SALT = 0x0DD0


@dataclass(frozen=True)
class Randomization:
    """Ranges of the randomised robot; see the module docstring. Scales multiply the nominal value."""

    payload_mass_scale: tuple[float, float] = (0.7, 1.3)
    payload_com_height_scale: tuple[float, float] = (0.8, 1.2)
    ground_friction: tuple[float, float] = (0.6, 1.1)
    torque_constant_scale: tuple[float, float] = (0.9, 1.1)
    current_loop_tau_scale: tuple[float, float] = (0.5, 2.0)
    imu_noise_scale: tuple[float, float] = (0.5, 2.0)
    imu_delay: tuple[float, float] = (0.0, 0.010)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"Randomization.{f.name} must be 0 <= lo <= hi, got {(lo, hi)}")
        for name in ("current_loop_tau_scale", "imu_noise_scale"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"Randomization.{name} is log-uniform: lo must be > 0")

    def table(self) -> list[tuple[str, str]]:
        """(quantity, range) rows for the report."""
        f = self
        return [
            ("payload mass", f"x {f.payload_mass_scale[0]:g} .. {f.payload_mass_scale[1]:g}"),
            ("payload CoM height", f"x {f.payload_com_height_scale[0]:g} .. {f.payload_com_height_scale[1]:g}"),
            ("ground friction", f"{f.ground_friction[0]:g} .. {f.ground_friction[1]:g}"),
            ("motor torque constant", f"x {f.torque_constant_scale[0]:g} .. {f.torque_constant_scale[1]:g}"),
            ("current-loop tau", f"x {f.current_loop_tau_scale[0]:g} .. {f.current_loop_tau_scale[1]:g} (log)"),
            ("IMU noise/bias std", f"x {f.imu_noise_scale[0]:g} .. {f.imu_noise_scale[1]:g} (log)"),
            ("IMU delay", f"{1e3 * f.imu_delay[0]:g} .. {1e3 * f.imu_delay[1]:g} ms"),
        ]


_IMU_FIELDS = ("tilt_std", "tilt_bias_std", "gyro_std", "gyro_bias_std", "accel_std", "accel_bias_std")


def sample(seed: int, ranges: Randomization | None = None, params: RobotParams | None = None,
           noise: SensorNoise | None = None) -> tuple[RobotParams, SensorNoise, dict[str, float]]:
    """One randomised robot for ``seed``: (params, sensor noise, the drawn factors/values)."""
    r = ranges if ranges is not None else Randomization()
    p = params if params is not None else RobotParams.default()
    nz = noise if noise is not None else SensorNoise()
    rng = np.random.default_rng([_SALT, int(seed)])

    def uni(lohi: tuple[float, float]) -> float:
        return float(rng.uniform(lohi[0], lohi[1]))

    def logu(lohi: tuple[float, float]) -> float:
        return float(math.exp(rng.uniform(math.log(lohi[0]), math.log(lohi[1]))))

    drawn = {
        "payload_mass_scale": uni(r.payload_mass_scale),
        "payload_com_height_scale": uni(r.payload_com_height_scale),
        "ground_friction": uni(r.ground_friction),
        "torque_constant_scale": uni(r.torque_constant_scale),
        "current_loop_tau_scale": logu(r.current_loop_tau_scale),
        "imu_noise_scale": logu(r.imu_noise_scale),
        "imu_delay": uni(r.imu_delay),
    }
    new_p = p.replace(
        payload_mass=p.payload_mass * drawn["payload_mass_scale"],
        payload_com_height=p.payload_com_height * drawn["payload_com_height_scale"],
        ground_friction=drawn["ground_friction"],
        torque_constant=p.torque_constant * drawn["torque_constant_scale"],
        current_loop_tau=p.current_loop_tau * drawn["current_loop_tau_scale"],
    )
    s = drawn["imu_noise_scale"]
    new_n = dataclasses.replace(nz, imu_delay=drawn["imu_delay"],
                                **{k: getattr(nz, k) * s for k in _IMU_FIELDS})
    return new_p, new_n, drawn
