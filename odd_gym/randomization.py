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

The built robot's imperfections (slides, centering, per-wheel geometry, roller bearings) have ranges too; they are
off (identity) in ``Randomization()``, so the benchmark's randomised robots stay those it always drew, and on in
:meth:`Randomization.extended` (sources in ``docs/parameters.md``, "Imperfections"):

==========================  ========================  =====================================================
quantity                    ``extended()``            field drawn
==========================  ========================  =====================================================
slide Coulomb friction      x 0.67 .. 1.67            ``slide_friction`` (both slides)
slide stiction              0 .. 1.5 N                ``slide_stiction`` (breakaway above Coulomb)
slide asymmetry             +- 0 .. 0.3               ``slide_asymmetry`` (random sign)
centering backlash          0 .. 1 mm                 ``centering_backlash``
wheel radius                +- 0 .. 0.4 mm per wheel  ``wheel_radius_offsets`` (independent, random signs)
roller angle                +- 0 .. 1 deg per wheel   ``roller_angles`` (added, independent, random signs)
roller bearing friction     x 0.5 .. 2 (log)          ``roller_friction``
==========================  ========================  =====================================================

Signed quantities (``+-``) draw a magnitude uniformly in (lo, hi) and a random sign; with lo = 0 that is uniform in
(-hi, hi). Draw order: the seven ranges above first, then these, so turning these on never changes the others.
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
    # --- the built robot's imperfections: off here, on in extended() ----------------------------------------
    slide_friction_scale: tuple[float, float] = (1.0, 1.0)
    slide_stiction: tuple[float, float] = (0.0, 0.0)
    slide_asymmetry: tuple[float, float] = (0.0, 0.0)
    """signed: magnitude in (lo, hi), random sign."""
    centering_backlash: tuple[float, float] = (0.0, 0.0)
    centering_stiffness: tuple[float, float] = (0.0, 0.0)
    """N/m, log-uniform; (0, 0) keeps the nominal (rigid beyond the play). Off in extended(): a built rack and
    pinion is stiffer than the 2.5 ms step integrates accurately (docs/model.md)."""
    wheel_radius_offset: tuple[float, float] = (0.0, 0.0)
    """m, signed, per wheel."""
    roller_angle_offset: tuple[float, float] = (0.0, 0.0)
    """rad, signed, per wheel."""
    roller_friction_scale: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"Randomization.{f.name} must be 0 <= lo <= hi, got {(lo, hi)}")
        for name in ("current_loop_tau_scale", "imu_noise_scale", "roller_friction_scale"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"Randomization.{name} is log-uniform: lo must be > 0")
        lo, hi = self.centering_stiffness
        if hi > 0 and lo <= 0:
            raise ValueError("Randomization.centering_stiffness is log-uniform: lo must be > 0 (or both 0: rigid)")
        if self.slide_asymmetry[1] >= 1:
            raise ValueError("Randomization.slide_asymmetry must stay below 1")

    @classmethod
    def extended(cls, **changes: tuple[float, float]) -> Randomization:
        """The benchmark's ranges plus the built robot's imperfections (module docstring; docs/parameters.md)."""
        kw = dict(slide_friction_scale=(0.67, 1.67), slide_stiction=(0.0, 1.5), slide_asymmetry=(0.0, 0.3),
                  centering_backlash=(0.0, 0.001),
                  wheel_radius_offset=(0.0, 4e-4), roller_angle_offset=(0.0, math.radians(1.0)),
                  roller_friction_scale=(0.5, 2.0))
        kw.update(changes)
        return cls(**kw)

    def imperfections(self) -> list[str]:
        """Names of the imperfection ranges that are on (differ from the identity)."""
        return [f.name for f in dataclasses.fields(self) if f.name in _IMPERFECTION_IDENTITY
                and getattr(self, f.name) != _IMPERFECTION_IDENTITY[f.name]]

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
        ] + [row for name, row in self._imperfection_rows() if name in self.imperfections()]

    def _imperfection_rows(self) -> list[tuple[str, tuple[str, str]]]:
        f = self
        return [
            ("slide_friction_scale", ("slide Coulomb friction",
                                      f"x {f.slide_friction_scale[0]:g} .. {f.slide_friction_scale[1]:g}")),
            ("slide_stiction", ("slide stiction", f"{f.slide_stiction[0]:g} .. {f.slide_stiction[1]:g} N")),
            ("slide_asymmetry", ("slide asymmetry", f"+- {f.slide_asymmetry[0]:g} .. {f.slide_asymmetry[1]:g}")),
            ("centering_backlash", ("centering backlash", f"{1e3 * f.centering_backlash[0]:g} .. "
                                    f"{1e3 * f.centering_backlash[1]:g} mm")),
            ("centering_stiffness", ("centering stiffness", f"{f.centering_stiffness[0]:.3g} .. "
                                     f"{f.centering_stiffness[1]:.3g} N/m (log)")),
            ("wheel_radius_offset", ("wheel radius (per wheel)", f"+- {1e3 * f.wheel_radius_offset[0]:g} .. "
                                     f"{1e3 * f.wheel_radius_offset[1]:g} mm")),
            ("roller_angle_offset", ("roller angle (per wheel)", f"+- {math.degrees(f.roller_angle_offset[0]):g} "
                                     f".. {math.degrees(f.roller_angle_offset[1]):g} deg")),
            ("roller_friction_scale", ("roller bearing friction", f"x {f.roller_friction_scale[0]:g} .. "
                                       f"{f.roller_friction_scale[1]:g} (log)")),
        ]


_IMU_FIELDS = ("tilt_std", "tilt_bias_std", "gyro_std", "gyro_bias_std", "accel_std", "accel_bias_std")
#: The imperfection ranges and their identity (off) values.
_IMPERFECTION_IDENTITY = {
    "slide_friction_scale": (1.0, 1.0), "slide_stiction": (0.0, 0.0), "slide_asymmetry": (0.0, 0.0),
    "centering_backlash": (0.0, 0.0), "centering_stiffness": (0.0, 0.0), "wheel_radius_offset": (0.0, 0.0),
    "roller_angle_offset": (0.0, 0.0), "roller_friction_scale": (1.0, 1.0),
}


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
    on = r.imperfections()
    if on:
        new_p = _draw_imperfections(new_p, r, on, rng, drawn)
    return new_p, new_n, drawn


def _draw_imperfections(p: RobotParams, r: Randomization, on: list[str], rng: np.random.Generator,
                        drawn: dict[str, float]) -> RobotParams:
    """The imperfections of ``r`` that are on, drawn in a fixed order after the other ranges (recorded in
    ``drawn``)."""

    def uni(lohi: tuple[float, float]) -> float:
        return float(rng.uniform(lohi[0], lohi[1]))

    def logu(lohi: tuple[float, float]) -> float:
        return float(math.exp(rng.uniform(math.log(lohi[0]), math.log(lohi[1]))))

    def signed(lohi: tuple[float, float]) -> float:
        mag = uni(lohi)
        return mag if rng.random() < 0.5 else -mag

    ch: dict = {}
    if "slide_friction_scale" in on:
        drawn["slide_friction_scale"] = k = uni(r.slide_friction_scale)
        ch["slide_friction"] = p.slide_friction * k
    if "slide_stiction" in on:
        drawn["slide_stiction"] = ch["slide_stiction"] = uni(r.slide_stiction)
    if "slide_asymmetry" in on:
        drawn["slide_asymmetry"] = ch["slide_asymmetry"] = signed(r.slide_asymmetry)
    if "centering_backlash" in on:
        drawn["centering_backlash"] = ch["centering_backlash"] = uni(r.centering_backlash)
    if "centering_stiffness" in on:
        drawn["centering_stiffness"] = ch["centering_stiffness"] = logu(r.centering_stiffness)
    if "wheel_radius_offset" in on:
        offs = [signed(r.wheel_radius_offset) for _ in range(4)]
        drawn.update({f"wheel_radius_offset{i + 1}": v for i, v in enumerate(offs)})
        ch["wheel_radius_offsets"] = tuple(a + b for a, b in zip(p.wheel_radius_offsets, offs, strict=True))
    if "roller_angle_offset" in on:
        offs = [signed(r.roller_angle_offset) for _ in range(4)]
        drawn.update({f"roller_angle_offset{i + 1}": v for i, v in enumerate(offs)})
        ch["roller_angles"] = tuple(a + b for a, b in zip(p.roller_angles, offs, strict=True))
    if "roller_friction_scale" in on:
        drawn["roller_friction_scale"] = k = logu(r.roller_friction_scale)
        ch["roller_friction"] = p.roller_friction * k
    return p.replace(**ch)
