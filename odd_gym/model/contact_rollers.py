"""Explicit-roller Mecanum contact (validation model): passive ellipsoid rollers on hinges around each hub.

Each wheel carries ``N_ROLLERS`` rollers ``roller<i>_<j>`` (bodies, hinges and geoms share the name), children
of the hub ``hub<i>``. Roller ``j`` sits at angle ``2 pi j / n`` about the axle; at the bottom of the wheel its
axis is ``u = (cos a, sin a, 0)`` in B (``a`` = ``params.roller_angles[i]``), i.e. the physical roller axis
at angle ``a`` from B_x, and it spins freely about that axis (Coulomb drag ``roller_friction`` scaled to the
static wheel load, a little armature for numerical robustness).

Roller shape: an ellipsoid of radius ``b`` across and half-length ``A`` along its axis, centred ``c = r - b``
from the axle. Its lowest point when the wheel has turned by ``delta`` from the roller's bottom position
is ``c cos(delta) + sqrt(A^2 cos^2(a) sin^2(delta) + b^2 (1 - cos^2(a) sin^2(delta)))``; choosing
``A^2 = b^2 + c b / cos^2(a)`` makes that equal to ``r`` to second order in ``delta``, so the wheel rolls on a
near-circular envelope (ripple 0.2 mm for 12 rollers, b = 0.15 r). Ellipsoids roll smoothly on a plane
(capsule rollers add a detent torque and a limit cycle at 2.5 ms).

The contact point moves along the roller (across the wheel width) as the wheel turns, as on a real
Mecanum wheel, and the effective radius ripples slightly: this model validates the virtual one; it is
~20x more expensive and wants a 0.5 ms timestep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from odd_gym.model._geometry import GRAVITY, quat_z_to
from odd_gym.model.solver import SolverSettings, apply
from odd_gym.params import RobotParams

WANTS_ROLLER_MESH = False

N_ROLLERS = 12
ROLLER_RADIUS_FRACTION = 0.15  # b / r
ROLLER_MASS_FRACTION = 0.40  # of wheel_mass, all rollers of a wheel together
ROLLER_ARMATURE = 2e-6  # kg m^2 per roller hinge
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class RollerLayout:
    """Rollers of one wheel in the hub frame: centres (n, 3), unit axes (n, 3), ellipsoid semi-axes (A, b)."""

    centres: np.ndarray
    axes: np.ndarray
    semi_axes: tuple[float, float]


def _lowest_point(c: float, a_len: float, b: float, alpha: float, n_rollers: int, samples: int) -> np.ndarray:
    ca = math.cos(alpha)
    delta = np.linspace(-math.pi / n_rollers, math.pi / n_rollers, samples)
    best = np.full_like(delta, -np.inf)
    for k in (-1, 0, 1):  # the roller at the bottom and its neighbours
        dl = delta + 2 * math.pi * k / n_rollers
        az = -ca * np.sin(dl)
        best = np.maximum(best, c * np.cos(dl) + np.sqrt(a_len**2 * az**2 + b**2 * (1 - az**2)))
    return best


def roller_layout(params: RobotParams, alpha: float, n_rollers: int = N_ROLLERS,
                  radius: float | None = None) -> RollerLayout:
    """Geometry of the rollers of a wheel with ground-roller angle ``alpha`` and rolling radius ``radius`` (default
    ``params.wheel_radius``; see the module docstring).

    The centre distance is then nudged so that the mean rolling radius over a roller pitch is exactly ``r``.
    """
    r = params.wheel_radius if radius is None else float(radius)
    b = ROLLER_RADIUS_FRACTION * r
    c = r - b
    a_len = math.sqrt(b * b + c * b / math.cos(alpha) ** 2)
    c += r - float(np.mean(_lowest_point(c, a_len, b, alpha, n_rollers, 721)))
    centres, axes = [], []
    for j in range(n_rollers):
        beta = 2 * math.pi * j / n_rollers
        cb, sb = math.cos(beta), math.sin(beta)
        rot = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])  # about +y
        centres.append(rot @ np.array([0.0, 0.0, -c]))
        axes.append(rot @ np.array([math.cos(alpha), math.sin(alpha), 0.0]))
    return RollerLayout(np.array(centres), np.array(axes), (a_len, b))


def add_wheel_contact(spec: mujoco.MjSpec, carrier: mujoco.MjsBody, hub: mujoco.MjsBody, params: RobotParams,
                      k: int) -> tuple[float, float]:
    """Add wheel ``k``'s (0-based) rollers to its hub; return (their mass, their share of the axle inertia)."""
    i = k + 1
    alpha = params.roller_angles[k]
    lay = roller_layout(params, alpha, radius=params.wheel_radii[k])
    a_len, b = lay.semi_axes
    n = len(lay.centres)
    m_r = ROLLER_MASS_FRACTION * params.wheel_mass / n
    i_axis = 0.4 * m_r * b * b
    i_perp = 0.2 * m_r * (a_len * a_len + b * b)
    load = params.total_mass * GRAVITY / 4.0
    friction_torque = params.roller_friction * load * b
    axle = np.array([0.0, 1.0, 0.0])
    axle_inertia = 0.0
    for j, (centre, axis) in enumerate(zip(lay.centres, lay.axes, strict=True)):
        name = f"roller{i}_{j}"
        q = quat_z_to(axis)
        body = hub.add_body(name=name, pos=centre.tolist(), quat=q.tolist())
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0], armature=ROLLER_ARMATURE,
                       frictionloss=friction_torque)
        body.explicitinertial = True
        body.mass = m_r
        body.ipos = [0.0, 0.0, 0.0]
        body.inertia = [i_perp, i_perp, i_axis]
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[b, b, a_len], contype=0, conaffinity=1,
                      condim=3, friction=[params.ground_friction, 0.0, 0.0], solref=list(CONTACT_SOLREF),
                      solimp=list(CONTACT_SOLIMP), group=0, material="roller", mass=0.0)
        # the roller turns with the hub about the axle (its free spin about its own axis is a separate dof)
        ca = float(np.dot(axis, axle))
        dist2 = float(centre[0] ** 2 + centre[2] ** 2)
        axle_inertia += m_r * dist2 + i_axis * ca * ca + i_perp * (1.0 - ca * ca)
    return ROLLER_MASS_FRACTION * params.wheel_mass, axle_inertia


def configure_options(spec: mujoco.MjSpec, params: RobotParams, dt: float, settings: SolverSettings) -> None:
    # impratio 10 (v0 and v1): stiffer friction, less creep of the roller contacts under the slide friction
    apply(spec, settings, settings.impratio)
