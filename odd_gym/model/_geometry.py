"""Geometry shared by the builder and the two contact models (pure numpy, no MuJoCo)."""

from __future__ import annotations

import math

import numpy as np

from odd_gym.params import RobotParams

GRAVITY = 9.81

#: Fractions of one wheel's mass put on the (non-rotating) suspension carrier and, in the virtual contact
#: model, on the light contact body; the hub gets the rest, so each wheel still weighs ``wheel_mass``.
CARRIER_MASS_FRACTION = 0.10
VIRTUAL_MASS_FRACTION = 0.02


def quat_z_to(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto the direction ``v``."""
    v = np.asarray(v, dtype=float)
    v = v / np.linalg.norm(v)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, v))
    if c < -1.0 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, v)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def quat_from_mat(mat: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a 3x3 rotation matrix (columns = rotated frame's axes)."""
    m = np.asarray(mat, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera quaternion for a camera at ``pos`` looking at ``target`` with world z up (camera looks along -z)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return quat_from_mat(np.column_stack([x, y, -f]))


def payload_box_size(params: RobotParams) -> np.ndarray:
    """Full edge lengths (x, y, z) of the uniform box with the payload's mass and principal inertia.

    Falls back to a 0.2 m cube scaled to the mean inertia if the inertia is not that of any box
    (triangle inequality violated).
    """
    m = max(params.payload_mass, 1e-9)
    ixx, iyy, izz = params.payload_inertia
    # uniform box: Ixx = m (b^2 + c^2) / 12, ...  ->  a^2 = 6 (Iyy + Izz - Ixx) / m, ...
    sq = np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz]) * 6.0 / m
    if np.all(sq > 1e-6):
        return np.clip(np.sqrt(sq), 0.05, 0.6)
    side = float(np.clip(math.sqrt(6.0 * (ixx + iyy + izz) / 3.0 / m), 0.05, 0.6))
    return np.array([side, side, side])


def static_wheel_load(params: RobotParams) -> float:
    """N: static load on one suspension spring (everything above the springs, shared by four wheels)."""
    sprung = params.total_mass - 4 * params.wheel_mass  # carrier, hub and contact body move with the spring
    return sprung * GRAVITY / 4.0


def suspension_springref(params: RobotParams) -> float:
    """Spring reference of each suspension slide so the loaded robot rests at q_susp = 0 (nominal height).

    The slide axis is +B_z (hub up relative to its group = compression), so the spring has to be preloaded:
    k (0 - springref) = load  ->  springref = -load / k.
    """
    return -static_wheel_load(params) / params.suspension_stiffness


def roller_directions(alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, m) in B for a ground roller at angle ``alpha`` from B_x.

    ``u = (cos a, sin a, 0)`` is the roller axis (the direction in which the contact cannot slip);
    ``m = (-sin a, cos a, 0)`` is the free direction (the roller rolls), chosen so that ``m = +B_y`` for a
    plain wheel (a = 0).
    """
    return (np.array([math.cos(alpha), math.sin(alpha), 0.0]),
            np.array([-math.sin(alpha), math.cos(alpha), 0.0]))
