"""Virtual Mecanum contact: exact ideal-rolling kinematics at the cost of one light body per wheel.

A Mecanum wheel with ground-roller angle ``a`` (from B_x to the roller axis ``u = (cos a, sin a, 0)``) can
only be driven along ``u``: its contact point may slip freely along ``m = (-sin a, cos a, 0)`` (the roller
rolls), so ideal rolling is the single constraint ``(v_hub - r theta_dot B_x) . u = 0``, i.e.
``r theta_dot = v_x + tan(a) v_y``. That is an omni-wheel of radius ``r`` rolling about ``m``, spun at
``cos(a) theta_dot``.

Each wheel therefore gets, on its (non-rotating) suspension carrier, a light body ``contact<i>`` on a hinge
``vroll<i>`` about ``m' = cos(b) m + sin(b) B_z`` (``m`` tilted up by a small ``b = AXIS_TILT``) carrying a
short capsule ``wheel<i>_contact`` of radius ``r`` along ``m'`` whose lower end sphere is centred on the hub:

* MuJoCo aligns the plane-capsule contact frame with the capsule axis (tangent 1 = the floor projection
  of ``m'``, i.e. ``m``; tangent 2 = ``u``), and the axis of a body spinning about that same axis does not
  move, so an explicit floor pair with friction ``[roller_friction, ground_friction]`` holds ``u`` and lets
  ``m`` slip;
* a plane-capsule test makes one contact per end sphere. A horizontal axis (b = 0) gives two coincident
  contacts per wheel, which doubles the solver's work; tilted by b only the lower end touches (the other
  is ``2 h sin b`` higher), so a wheel has one contact, right under the hub -- up to a body pitch of
  ``atan(tan b / |sin a|)`` (~7 deg) towards the wheel's ``-m`` side, past which the other end, ``2 h``
  (3 mm) along ``m'``, takes over (both touch in between).
  The tilt makes the contact frame follow the body pitch to first order (``tan b`` ~ 0.05 of the pitch),
  so b is kept small;
* spinning at ``w`` about ``m'`` moves the contact point by ``r w cos(b)`` along ``u``, so the joint equality
  ``roll<i>``: ``vroll<i> = cos(a) / cos(b) * wheel<i>`` gives ideal rolling ``r theta_dot = v_x + tan(a) v_y``
  and turns the motor torque on ``wheel<i>`` into the ground force ``tau / (r cos a)`` along ``u``.
  The small vertical part of the spin is a drilling rotation, which a condim-3 contact ignores.

Solver notes (MuJoCo 4.0.1, measured with the balancing test drive in tests/test_model.py):

* contact friction ``[mu_f, mu] = [roller_friction, ground_friction]`` (tangent 1 = free, tangent 2 = driven).
  MuJoCo sets the friction regulariser from the first coefficient: ``R1 = R0 / impratio`` and, elliptic,
  ``R2 = R1 (mu_f / mu)^2``; pyramidal, all rows ``2 (mu_f^2 / impratio) R0``. With ``impratio = 1`` the driven
  direction is ~3600x stiffer than the normal: elliptic cones blow up within a second, pyramidal ones stay
  stable but the wheels creep (2-4 % kinematic error). ``impratio ~ (mu_f / mu)^2`` gives the driven direction
  about the normal's impedance: ``IMPRATIO_SCALE * (mu_f / mu)^2`` (1.5x) is the measured sweet spot; 3.6x
  and more lets the wheels that momentarily touch with both capsule ends fight (forward error 2 %+),
  0.04x softens the drive (3 % creep under the slide friction).
* pyramidal cone: same accuracy as elliptic here and ~30 % cheaper per step (no cone Hessian).
* Newton solver, 1-2 iterations per step at 2.5 ms; Euler integrator (joint damping implicit).
* the impratio is global: the (isotropic) body-floor contacts after a fall get very soft friction. They
  only signal the fall.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from odd_gym.model._geometry import VIRTUAL_MASS_FRACTION, quat_z_to, roller_directions
from odd_gym.model.solver import SolverSettings, apply
from odd_gym.params import RobotParams

WANTS_ROLLER_MESH = True

#: Tilt b of the contact capsule's (and its hinge's) axis above the floor plane, rad.
AXIS_TILT = math.radians(5.0)
#: Half-length h of the contact capsule, m: the idle end sphere is 2 h sin(b) = 0.26 mm above the floor
#: (the static penetration is ~0.1 mm).
CAPSULE_HALF_LENGTH = 0.0015

CONTACT_SOLREF = (0.01, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)


def add_wheel_contact(spec: mujoco.MjSpec, carrier: mujoco.MjsBody, hub: mujoco.MjsBody, params: RobotParams,
                      k: int) -> tuple[float, float]:
    """Add wheel ``k``'s (0-based) contact body; return (its mass, its share of the axle inertia)."""
    i = k + 1
    r = params.wheel_radii[k]
    a = params.roller_angles[k]
    _, m_dir = roller_directions(a)
    axis = math.cos(AXIS_TILT) * m_dir + math.sin(AXIS_TILT) * np.array([0.0, 0.0, 1.0])
    mass = VIRTUAL_MASS_FRACTION * params.wheel_mass
    i_roll = 0.5 * mass * r * r  # about m
    body = carrier.add_body(name=f"contact{i}")
    body.add_joint(name=f"vroll{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis.tolist())
    body.explicitinertial = True
    body.mass = mass
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = [i_roll, i_roll, i_roll]  # isotropic: the spin axis m' is not a body axis
    h = CAPSULE_HALF_LENGTH
    body.add_geom(name=f"wheel{i}_contact", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, h, 0],
                  pos=(h * axis).tolist(), quat=quat_z_to(axis).tolist(), contype=0, conaffinity=0, group=3, mass=0.0,
                  rgba=[0.2, 0.9, 0.9, 0.3])
    spec.add_pair(name=f"wheel{i}_floor", geomname1="floor", geomname2=f"wheel{i}_contact", condim=3,
                  friction=[params.roller_friction, params.ground_friction, 0.0, 0.0, 0.0],
                  solref=list(CONTACT_SOLREF), solimp=list(CONTACT_SOLIMP))
    c = math.cos(a) / math.cos(AXIS_TILT)
    spec.add_equality(name=f"roll{i}", type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                      name1=f"vroll{i}", name2=f"wheel{i}", data=[0.0, c, 0.0, 0.0, 0.0] + [0.0] * 7,
                      solref=[0.005, 1.0], solimp=[0.95, 0.99, 0.001, 0.5, 2.0])
    # the contact body spins at c * theta_dot: it adds i_roll c^2 to the wheel's axle inertia
    return mass, i_roll * c * c


IMPRATIO_SCALE = 1.5
"""The v0 settings' factor on ``(mu_f / mu)^2`` (:data:`odd_gym.model.solver.SOLVERS`)."""


def configure_options(spec: mujoco.MjSpec, params: RobotParams, dt: float, settings: SolverSettings) -> None:
    """``settings.impratio`` is a factor on ``(roller_friction / ground_friction)^2`` (clipped to [1e-6, 1])."""
    ratio = params.roller_friction / params.ground_friction
    apply(spec, settings, float(np.clip(settings.impratio * ratio * ratio, 1e-6, 1.0)))
