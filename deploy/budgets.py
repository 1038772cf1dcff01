"""Time budgets of the robot runtime, derived from the robot's fall dynamics (``docs/deploy.md``, "Budgets").

**Fall time constant.** At zero current the C620s hold no torque, but the gearbox friction
(``motor_coulomb_friction``, 0.13 N m per wheel) keeps the wheels turning with the body for small tilts, so the
robot falls as one rigid body rolling on its wheels. Linearised about upright (pitch ``theta``), with every
part ``i`` of mass ``m_i`` at height ``h_i`` above the wheel axle and pitch inertia ``I_i`` about its own centre
of mass, and the wheel's contact point (radius ``r``) as the instantaneous centre of rotation::

    I_c theta'' = (g sum_i m_i h_i) theta,     I_c = sum_i (I_i + m_i (r + h_i)^2)

so a tilt grows as ``exp(t / tau)`` with ``tau = sqrt(I_c / (g sum m_i h_i))``. From the parameters alone
(payload at ``payload_com_height`` with ``payload_inertia[1]``; the platform under it, at half that height; the
two groups at ``group_com_height``; the wheels and carriers on the axle with ``wheel_inertia``) the default robot
gives **tau = 0.223 s**. Independent routes (``tests/test_budgets.py``): the compiled MuJoCo model's pitch plant
(``eval.limits.pitch_plant``: ``sqrt((A r + C) / (m_b g l))`` = 0.225 s) and the simulated robot released at 1 mrad
with zero current (fitted growth 0.224 s; 1 mrad -> 0.5 rad in 1.5 s).

**Gap budget.** While a balance-critical source (an ESC, the IMU) is silent, or the loop itself stalls, the runtime
holds the last values: the controller acts on a frozen picture. An error that no controller corrects grows by
``exp(T / tau)`` over a gap of ``T``; allowing at most ``GAP_GROWTH`` = 1.25 (the error the controller sees after the
gap is at most 25 % larger than before it) gives ``T = tau ln 1.25`` = **50 ms**. The 100 ms all-source blackout of
the issue that found this left the robot at 0.017 rad, so the bound has margin.

Pure python: no MuJoCo, no numpy needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from odd_gym.params import GRAVITY, HOLD_PITCH, RobotParams, gravity_moment

G = 9.81
#: -: the largest growth of an uncorrected tilt error accepted over one gap (see the module docstring).
GAP_GROWTH = 1.25
#: -: the share of one wheel's mass on its non-rotating suspension carrier (the model puts 10 % there; on the
#: axle either way, so it only enters the rolling inertia, not the gravity torque).
_CARRIER_SHARE = 0.10


@dataclass(frozen=True)
class FallModel:
    """The zero-current fall of the robot as one rigid body rolling on its wheels (SI units)."""

    inertia_contact: float
    """kg m^2: pitch inertia about the wheels' contact line, ``I_c``."""
    gravity_moment: float
    """kg m: ``sum m_i h_i`` (heights above the wheel axle)."""

    @property
    def tau(self) -> float:
        """s: time constant of the tilt's exponential growth at zero current."""
        return math.sqrt(self.inertia_contact / (G * self.gravity_moment))

    def time_to(self, pitch: float, pitch0: float) -> float:
        """s: time from ``pitch0`` (rad, at rest) to ``pitch`` at zero current (linearised: cosh growth)."""
        return self.tau * math.acosh(max(1.0, pitch / pitch0))


def fall_model(params: RobotParams) -> FallModel:
    """The rigid-rolling fall model from the robot parameters (see the module docstring)."""
    p = params
    r = float(p.wheel_radius)
    parts = [  # (mass kg, height above the axle m, own pitch inertia kg m^2)
        (p.payload_mass, p.payload_com_height, p.payload_inertia[1]),
        (p.platform_mass, 0.5 * p.payload_com_height, 0.0),
        (2.0 * p.group_mass, p.group_com_height, 0.0),
        (4.0 * p.wheel_mass, 0.0, 4.0 * p.wheel_inertia),
    ]
    i_c = sum(i + m * (r + h) ** 2 for m, h, i in parts)
    moment = sum(m * h for m, h, _ in parts)
    return FallModel(inertia_contact=i_c, gravity_moment=moment)


def fall_time_constant(params: RobotParams) -> float:
    """s: ``fall_model(params).tau`` (0.223 s for the default robot)."""
    return fall_model(params).tau


def gap_budget(params: RobotParams, growth: float = GAP_GROWTH) -> float:
    """s: the longest hold of stale balance-critical data (or loop stall) tolerated: ``tau ln(growth)``."""
    if not growth > 1.0:
        raise ValueError(f"growth must be > 1, got {growth}")
    return fall_time_constant(params) * math.log(growth)


def friction_current(params: RobotParams) -> float:
    """A: the current at which a motor's torque equals the gearbox's Coulomb friction (``motor_coulomb_friction /
    torque_constant``, 0.43 A for the default robot): a current limit at or below it cannot turn a wheel even in the
    air (the lower bound of ``--current-limit``)."""
    return float(params.motor_coulomb_friction) / float(params.torque_constant)


def hold_current(params: RobotParams) -> float:
    """A: the current per motor that holds the robot at ``odd_gym.params.HOLD_PITCH`` (0.6 rad) of tilt: the gravity
    torque ``g sum m_i h_i sin(0.6)`` shared by four motors (7.0 A for the default robot). A limit below it balances
    only a robot close to upright: the wheels-off bring-up's low limits (docs/deploy.md) are below it on purpose."""
    return gravity_moment(params) * GRAVITY * math.sin(HOLD_PITCH) / (4.0 * float(params.torque_constant))


__all__ = ["FallModel", "fall_model", "fall_time_constant", "gap_budget", "GAP_GROWTH", "friction_current",
           "hold_current"]
