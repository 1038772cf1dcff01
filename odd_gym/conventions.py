"""Frames, signs and numbering: defined here once, imported everywhere (env, policies, robot runtime).

Plain Python + numpy (no numba: the robot runtime imports this module through the policies); the plant compiles
:func:`euler_zyx` and :func:`heading_velocity` for its kernels (:mod:`odd_gym.plant`).

Frames (the paper's, section V-A):

* ``E`` -- world frame, z up.
* ``B`` -- body frame, origin at the midpoint of L and R on the wheel axis; x forward, y left, z up.
  Yaw ``phi`` is the angle from E_x to B_x, counter-clockwise positive (right-hand rule about z).
  Pitch is the rotation about B_y, positive when the top of the robot leans *forward* (+x); roll is the
  rotation about B_x, positive when the top leans to the right (right-hand rule about +x).

Wheels are numbered 1..4 from left (+y) to right (-y). Wheels 1, 2 form the left group, whose centre
(midpoint of the contact points W1, W2) is ``L``; wheels 3, 4 form the right group with centre ``R``.
``d = |LR|`` is the spacing, ``w`` the distance between the two wheels of one group. In B:

    y_1 = +(d + w)/2,  y_2 = +(d - w)/2,  y_3 = -(d - w)/2,  y_4 = -(d + w)/2.

A wheel rate ``theta_dot_i`` (rad/s) is positive when the wheel rolls the robot forward (+B_x).
The command / body-velocity vector is ``[xdot_B, ydot_B, phidot_B, ddot]`` in (m/s, m/s, rad/s, m/s),
expressed in B.
"""

from __future__ import annotations

import math

import numpy as np

N_WHEELS = 4
WHEEL_NAMES = ("wheel1", "wheel2", "wheel3", "wheel4")
MOTOR_NAMES = ("motor1", "motor2", "motor3", "motor4")

#: +1 for wheels of the left group (1, 2), -1 for the right group (3, 4).
GROUP_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
#: +1 for the outer wheel of a group (1, 4), -1 for the inner one (2, 3).
OUTER_SIGN = np.array([1.0, -1.0, -1.0, 1.0])

#: Names and units of the body-velocity / command vector.
BODY_VELOCITY_NAMES = ("xdot_B", "ydot_B", "phidot_B", "ddot")
BODY_VELOCITY_UNITS = ("m/s", "m/s", "rad/s", "m/s")


def wheel_lateral_offsets(d: float | np.ndarray, w: float) -> np.ndarray:
    """Lateral position y_i (m, in B) of wheels 1..4 for spacing ``d`` (m) and in-group spacing ``w`` (m).

    ``d`` may carry a leading batch shape; the result has shape ``(..., 4)``.
    """
    d = np.asarray(d, dtype=float)[..., None]
    return GROUP_SIGN * d / 2.0 + OUTER_SIGN * GROUP_SIGN * w / 2.0


def yaw_pitch_roll(quat_wxyz: np.ndarray) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (rad) of a unit quaternion [w, x, y, z] (MuJoCo order), body to world.

    R = Rz(yaw) Ry(pitch) Rx(roll). With this order, pitch > 0 is the top leaning forward (+B_x) and
    roll > 0 the top leaning right (-B_y), as defined in this module's docstring.
    """
    w, x, y, z = quat_wxyz.tolist() if isinstance(quat_wxyz, np.ndarray) else quat_wxyz
    return euler_zyx(w, x, y, z)


def euler_zyx(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in rad of the unit quaternion (w, x, y, z): :func:`yaw_pitch_roll` on scalars."""
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    r10 = 2.0 * (x * y + w * z)
    r00 = 1.0 - 2.0 * (y * y + z * z)
    pitch = math.atan2(-r20, math.sqrt(r21 * r21 + r22 * r22))
    roll = math.atan2(r21, r22)
    yaw = math.atan2(r10, r00)
    return yaw, pitch, roll


def heading_velocity(v_world: np.ndarray, omega_body: np.ndarray, rot: np.ndarray,
                     yaw: float) -> tuple[float, float, float]:
    """(xdot_B, ydot_B, phidot_B) of a body: the horizontal world velocity ``v_world`` (m/s, [x, y, ...]) turned
    into the heading frame of yaw ``yaw`` (rad), and the yaw rate (rad/s) = the world-z component of the body's
    angular velocity ``omega_body`` (rad/s, in the body frame, as a free joint's qvel holds it), with ``rot`` the
    body-to-world rotation matrix (9 values, row-major, MuJoCo's ``xmat``)."""
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = v_world[0], v_world[1]
    return (c * vx + s * vy, -s * vx + c * vy,
            rot[6] * omega_body[0] + rot[7] * omega_body[1] + rot[8] * omega_body[2])


def world_to_heading(v_world_xy: np.ndarray, yaw: float) -> np.ndarray:
    """Rotate a horizontal world-frame vector (..., 2) into the heading frame of B (x forward, y left)."""
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.asarray(v_world_xy, dtype=float)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)
