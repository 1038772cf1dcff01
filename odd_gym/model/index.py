"""Addresses and ids in a compiled ODD model, resolved by name so that nothing downstream hard-codes them."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from odd_gym.conventions import MOTOR_NAMES, WHEEL_NAMES
from odd_gym.model.builder import WHEEL_CONTACT_PREFIXES


def _ro(a) -> np.ndarray:
    arr = np.asarray(a, dtype=np.intp).copy()
    arr.setflags(write=False)
    return arr


def _ro_mask(n: int, true_at: list[int]) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[true_at] = True
    mask.setflags(write=False)
    return mask


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        raise KeyError(f"model has no {objtype.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return int(i)


@dataclass(frozen=True, eq=False)
class ModelIndex:
    """Where things are in a model built by :func:`odd_gym.model.build_model`.

    qpos/qvel entries are addresses into ``data.qpos`` / ``data.qvel``; arrays are read-only ``intp``
    (usable for fancy indexing); ``*_adr`` sensor entries are start addresses into ``data.sensordata``
    (gyro 3, accelerometer 3, framequat 4 values).
    """

    contact: str
    """"virtual" or "rollers" (detected from the model)."""
    d_init: float
    """m: spacing at slide qpos = 0."""
    root_qpos: int
    """First of the 7 qpos of the free joint ``root``: position of B in the world (3), platform quaternion
    (w, x, y, z) (4). ``data.qpos[root_qpos : root_qpos + 7]``."""
    root_qvel: int
    """First of the 6 qvel of ``root``: linear velocity of B in the world frame (3), then the platform's
    angular velocity in its own frame B (3). ``data.qvel[root_qvel : root_qvel + 6]``."""
    slide_left_qpos: int
    slide_left_qvel: int
    slide_right_qpos: int
    slide_right_qvel: int
    wheel_qpos: np.ndarray
    """(4,) hinges wheel1..4 (rad, relative to their group; > 0 rolls forward)."""
    wheel_qvel: np.ndarray
    susp_qpos: np.ndarray
    """(4,) suspension slides susp1..4 (m along B_z, > 0 = compression; ~0 at static rest)."""
    susp_qvel: np.ndarray
    motor_actuators: np.ndarray
    """(4,) actuator ids of motor1..4 (torque at the wheel, N m, gear 1): ``data.ctrl[motor_actuators]``."""
    site_B: int
    site_L: int
    site_R: int
    site_imu: int
    gyro_adr: int
    accel_adr: int
    quat_adr: int
    platform_body: int
    left_group_body: int
    right_group_body: int
    floor_geom: int
    body_geoms: np.ndarray
    """Robot geoms other than the wheels that collide with the floor (a contact with one = the body touched)."""
    wheel_geoms: np.ndarray
    """Geoms that carry the wheel-floor contacts (virtual capsules or rollers)."""
    equality_centering: int
    touch_adr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    """(len(body_geoms),) sensordata addresses of the contact sensors that count each body collider's contacts
    with the floor (``builder.TOUCH_SENSOR_PREFIX``)."""
    _is_body_geom: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)
    """(ngeom,) True for the geoms in :attr:`body_geoms` (fast lookup)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> ModelIndex:
        J, B, S, A, G, SE, EQ = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE,
                                 mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_SENSOR,
                                 mujoco.mjtObj.mjOBJ_EQUALITY)

        def jq(name: str) -> int:
            return int(model.jnt_qposadr[_id(model, J, name)])

        def jv(name: str) -> int:
            return int(model.jnt_dofadr[_id(model, J, name)])

        root = _id(model, J, "root")
        if model.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError("joint 'root' is not a free joint")
        qa, va = int(model.jnt_qposadr[root]), int(model.jnt_dofadr[root])
        left, right = _id(model, B, "left_group"), _id(model, B, "right_group")
        d_init = float(model.body_pos[left][1] - model.body_pos[right][1])
        platform = _id(model, B, "platform")
        floor = _id(model, G, "floor")

        wheel_geoms, body_geoms = [], []
        robot_bodies = {platform}
        for b in range(model.nbody):  # bodies below the platform
            p = b
            while p > 0 and p != platform:
                p = int(model.body_parentid[p])
            if p == platform:
                robot_bodies.add(b)
        pair_geoms = set(model.pair_geom1.tolist()) | set(model.pair_geom2.tolist())
        for g in range(model.ngeom):
            if g == floor or int(model.geom_bodyid[g]) not in robot_bodies:
                continue
            name = mujoco.mj_id2name(model, G, g) or ""
            collides = (model.geom_contype[g] & model.geom_conaffinity[floor]) or \
                (model.geom_conaffinity[g] & model.geom_contype[floor]) or g in pair_geoms
            if not collides:
                continue
            if name.startswith(WHEEL_CONTACT_PREFIXES):
                wheel_geoms.append(g)
            else:
                body_geoms.append(g)
        contact = "virtual" if mujoco.mj_name2id(model, B, "contact1") >= 0 else "rollers"
        touch = []
        for g in body_geoms:
            name = "touch_" + (mujoco.mj_id2name(model, G, g) or "")
            touch.append(int(model.sensor_adr[_id(model, SE, name)]))

        return cls(
            contact=contact,
            d_init=d_init,
            root_qpos=qa,
            root_qvel=va,
            slide_left_qpos=jq("slide_left"),
            slide_left_qvel=jv("slide_left"),
            slide_right_qpos=jq("slide_right"),
            slide_right_qvel=jv("slide_right"),
            wheel_qpos=_ro([jq(n) for n in WHEEL_NAMES]),
            wheel_qvel=_ro([jv(n) for n in WHEEL_NAMES]),
            susp_qpos=_ro([jq(f"susp{i}") for i in range(1, 5)]),
            susp_qvel=_ro([jv(f"susp{i}") for i in range(1, 5)]),
            motor_actuators=_ro([_id(model, A, n) for n in MOTOR_NAMES]),
            site_B=_id(model, S, "B"),
            site_L=_id(model, S, "L"),
            site_R=_id(model, S, "R"),
            site_imu=_id(model, S, "imu"),
            gyro_adr=int(model.sensor_adr[_id(model, SE, "imu_gyro")]),
            accel_adr=int(model.sensor_adr[_id(model, SE, "imu_accel")]),
            quat_adr=int(model.sensor_adr[_id(model, SE, "imu_quat")]),
            platform_body=platform,
            left_group_body=left,
            right_group_body=right,
            floor_geom=floor,
            body_geoms=_ro(body_geoms),
            wheel_geoms=_ro(wheel_geoms),
            equality_centering=_id(model, EQ, "centering"),
            touch_adr=_ro(touch),
            _is_body_geom=_ro_mask(model.ngeom, body_geoms),
        )

    # ------------------------------------------------------------------------------------------------
    @property
    def motor_ids(self) -> np.ndarray:
        """Alias of :attr:`motor_actuators`."""
        return self.motor_actuators

    @property
    def root_qpos_slice(self) -> slice:
        return slice(self.root_qpos, self.root_qpos + 7)

    @property
    def root_qvel_slice(self) -> slice:
        return slice(self.root_qvel, self.root_qvel + 6)

    def set_pose(self, model: mujoco.MjModel, data: mujoco.MjData, spacing: float, pitch: float = 0.0,
                 yaw: float = 0.0) -> None:
        """Put the robot at the world origin with spacing ``spacing`` (m), ``pitch`` and ``yaw`` (rad, Z-Y order
        as in :func:`odd_gym.conventions.yaw_pitch_roll`), keeping the rest of ``data``; then ``mj_forward``."""
        self.write_pose(data.qpos, spacing, pitch, yaw)
        mujoco.mj_forward(model, data)

    def write_pose(self, qpos: np.ndarray, spacing: float, pitch: float = 0.0, yaw: float = 0.0) -> None:
        """Write the pose of :meth:`set_pose` into a qpos vector (the platform quaternion and the two slides)."""
        q, qy, qp = np.zeros(4), np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(qy, np.array([0.0, 0.0, 1.0]), yaw)
        mujoco.mju_axisAngle2Quat(qp, np.array([0.0, 1.0, 0.0]), pitch)
        mujoco.mju_mulQuat(q, qy, qp)
        qpos[self.root_qpos + 3 : self.root_qpos + 7] = q
        half = 0.5 * (spacing - self.d_init)
        qpos[self.slide_left_qpos] = half
        qpos[self.slide_right_qpos] = half

    def spacing(self, data: mujoco.MjData) -> float:
        """d = |LR| in m, from the slide positions."""
        return self.d_init + float(data.qpos[self.slide_left_qpos]) + float(data.qpos[self.slide_right_qpos])

    def spacing_rate(self, data: mujoco.MjData) -> float:
        """d_dot in m/s, from the slide velocities."""
        return float(data.qvel[self.slide_left_qvel]) + float(data.qvel[self.slide_right_qvel])

    def body_touches_ground(self, data: mujoco.MjData) -> bool:
        """True if any non-wheel robot geom is in contact with the floor (after mj_step / mj_forward), from the
        touch sensors (:attr:`touch_adr`)."""
        return bool((data.sensordata[self.touch_adr] > 0.0).any())
