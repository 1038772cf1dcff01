"""Tests of the MuJoCo model (odd_gym.model): structure, parameters, constraints, and the key check that both
contact models reproduce the ideal-rolling Mecanum kinematics while the robot balances and drives.

Kinematic check (``test_kinematics_*``): a simple balancing controller (PD on pitch + PI on the forward speed,
P servos on ydot, phidot and ddot, all estimated from the wheels through the inverse drive map) drives a
ramped command. After the ramp we record

* the *measured* motion of B: the world velocity of site ``B`` expressed in the heading frame (yaw only),
  the world yaw rate, and ddot from the slide velocities;
* the *predicted* motion: ``odd_gym.kinematics.body_velocity`` of the measured wheel spin rates. A wheel's
  spin relative to the ground is its hinge rate plus the body pitch rate (both about B_y).

Errors are normalised by the commanded magnitude in a metric where a yaw rate counts as the wheel-rim speed
it causes: ``W = diag(1, 1, rho, 1)``, ``rho = (d_init + w) / 2``.

* ``mean error``: ``|W (mean(measured) - mean(predicted))| / |W mean(command)|`` over the run (the error of
  the displacement over the run, per second);
* ``instantaneous error``: ``mean_t |W (measured - predicted)| / |W mean(command)|`` (includes the roller
  ripple of the rollers model: the contact point runs across each roller, so the lateral lever of each wheel
  oscillates by ~+-20 mm).

Tolerances asserted (measured values are printed with ``-s``; see the final report in the commit message):
virtual model <= 2 % mean and <= 3 % instantaneous; rollers model <= 3.5 % mean and <= 12 % instantaneous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from odd_gym.conventions import MOTOR_NAMES, WHEEL_NAMES, wheel_lateral_offsets  # noqa: E402
from odd_gym.errors import InvalidParamsError  # noqa: E402
from odd_gym.model import DEFAULT_TIMESTEP, ModelIndex, build_model  # noqa: E402
from odd_gym.params import RobotParams  # noqa: E402

try:  # the colleague's kinematics module; fall back to the formula if it is missing
    from odd_gym.kinematics import body_velocity as _body_velocity
    from odd_gym.kinematics import drive_matrix as _drive_matrix
except ImportError:  # pragma: no cover
    _body_velocity = None
    _drive_matrix = None

CTRL_DT = 0.0025


# ---------------------------------------------------------------------------------------------------------------------
# helpers
def drive_matrix(d: float, p: RobotParams) -> np.ndarray:
    """J with theta_dot = J [xdot, ydot, phidot, ddot]: rows [1, T_i, -y_i, s_i T_i / 2] / r."""
    if _drive_matrix is not None:
        return _drive_matrix(d, p.wheel_radius, p.wheel_spacing, np.array(p.roller_angles))
    t = np.tan(np.array(p.roller_angles))
    y = wheel_lateral_offsets(d, p.wheel_spacing)
    s = np.array([1.0, 1.0, -1.0, -1.0])
    return np.column_stack([np.ones(4), t, -y, s * t / 2]) / p.wheel_radius


def body_velocity(theta_dot: np.ndarray, d: float, p: RobotParams) -> np.ndarray:
    if _body_velocity is not None:
        return np.asarray(_body_velocity(theta_dot, d, p.wheel_radius, p.wheel_spacing, np.array(p.roller_angles)))
    return np.linalg.solve(drive_matrix(d, p), theta_dot)


def pitch_yaw(xmat: np.ndarray) -> tuple[float, float]:
    """(pitch, yaw) of the platform: pitch > 0 = top leans towards +B_x (rotation about +B_y)."""
    rot = np.asarray(xmat).reshape(3, 3)
    bx, bz = rot[:, 0], rot[:, 2]
    yaw = math.atan2(bx[1], bx[0])
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return math.atan2(float(bz @ heading), float(bz[2])), yaw


@dataclass
class Run:
    t: np.ndarray
    pitch: np.ndarray
    d: np.ndarray
    measured: np.ndarray  # (n, 4) [xdot_B, ydot_B, phidot_B, ddot] from the simulation
    predicted: np.ndarray  # (n, 4) ideal rolling of the measured wheel rates
    command: np.ndarray  # (n, 4)
    touched: bool
    centre_offset: float  # max | |BL| - |BR| | (m)

    def window(self, t0: float) -> Run:
        s = self.t >= t0
        return Run(self.t[s], self.pitch[s], self.d[s], self.measured[s], self.predicted[s], self.command[s],
                   self.touched, self.centre_offset)

    def errors(self, params: RobotParams) -> tuple[float, float]:
        w = np.array([1.0, 1.0, 0.5 * (params.d_init + params.wheel_spacing), 1.0])
        mag = float(np.linalg.norm(w * self.command.mean(axis=0)))
        mean_err = float(np.linalg.norm(w * (self.measured.mean(axis=0) - self.predicted.mean(axis=0)))) / mag
        inst_err = float(np.mean(np.linalg.norm(w * (self.measured - self.predicted), axis=1))) / mag
        return mean_err, inst_err

    def tracking(self, params: RobotParams) -> float:
        """Relative error of the achieved mean motion against the command (the test really drove)."""
        w = np.array([1.0, 1.0, 0.5 * (params.d_init + params.wheel_spacing), 1.0])
        mag = float(np.linalg.norm(w * self.command.mean(axis=0)))
        return float(np.linalg.norm(w * (self.measured.mean(axis=0) - self.command.mean(axis=0)))) / mag


def measure(model: mujoco.MjModel, data: mujoco.MjData, idx: ModelIndex, params: RobotParams):
    pitch, yaw = pitch_yaw(data.xmat[idx.platform_body])
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, idx.site_B, vel, 0)  # world-oriented
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = vel[3], vel[4]
    measured = np.array([c * vx + s * vy, -s * vx + c * vy, vel[2], idx.spacing_rate(data)])
    pitch_rate = data.qvel[idx.root_qvel + 4]  # angular velocity about B_y (free joint: body frame)
    spin = data.qvel[idx.wheel_qvel] + pitch_rate
    predicted = body_velocity(spin, idx.spacing(data), params)
    return pitch, measured, predicted, spin


def drive(params: RobotParams, contact: str, command, duration: float, ramp: float = 0.4,
          model: mujoco.MjModel | None = None) -> Run:
    """Balance the robot and drive ``command`` (4-vector, ramped in over ``ramp`` s) for ``duration`` s."""
    m = model if model is not None else build_model(params, contact)
    d = mujoco.MjData(m)
    idx = ModelIndex.from_model(m)
    mujoco.mj_forward(m, d)
    nsub = max(1, round(CTRL_DT / m.opt.timestep))
    target = np.asarray(command, dtype=float)
    k_pitch, k_rate, k_v, k_x = 250.0, 30.0, 40.0, 15.0
    k_p = np.array([150.0, 8.0, 300.0])  # ydot, phidot, ddot servos (P + I)
    k_i = 5.0 * k_p
    x_int, i_err = 0.0, np.zeros(3)
    tau_max = params.max_wheel_torque
    rows, touched, centre = [], False, 0.0
    for n in range(int(round(duration / CTRL_DT))):
        t = n * CTRL_DT
        cmd = target * min(t / ramp, 1.0) if ramp > 0 else target
        pitch, _, est, _ = measure(m, d, idx, params)
        pitch_rate = d.qvel[idx.root_qvel + 4]
        x_int += (est[0] - cmd[0]) * CTRL_DT
        err = cmd[1:] - est[1:]
        i_err += err * CTRL_DT
        # steady turning with a body-frame velocity needs a_x = -phidot * ydot: lean into it
        pitch_ref = -cmd[2] * cmd[1] / 9.81
        force = np.concatenate([
            [k_pitch * (pitch - pitch_ref) + k_rate * pitch_rate + k_v * (est[0] - cmd[0]) + k_x * x_int],
            k_p * err + k_i * i_err + np.array([params.total_mass * cmd[2] * cmd[0], 0.0, 0.0]),
        ])
        jac = drive_matrix(idx.spacing(d), params)
        d.ctrl[idx.motor_actuators] = np.clip(np.linalg.solve(jac.T, force), -tau_max, tau_max)
        for _ in range(nsub):
            mujoco.mj_step(m, d)
        touched = touched or idx.body_touches_ground(d)
        pitch, meas, pred, _ = measure(m, d, idx, params)
        b, left, right = d.site_xpos[idx.site_B], d.site_xpos[idx.site_L], d.site_xpos[idx.site_R]
        centre = max(centre, abs(np.linalg.norm(b - left) - np.linalg.norm(b - right)))
        rows.append((t + CTRL_DT, pitch, idx.spacing(d), *meas, *pred, *cmd))
        if not np.all(np.isfinite(d.qpos)) or abs(pitch) > 1.0:
            break
    a = np.array(rows)
    return Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3:7], a[:, 7:11], a[:, 11:15], touched, centre)


@pytest.fixture(scope="module")
def params() -> RobotParams:
    return RobotParams.default()


@pytest.fixture(scope="module")
def virtual(params: RobotParams) -> mujoco.MjModel:
    return build_model(params, "virtual")


@pytest.fixture(scope="module")
def rollers(params: RobotParams) -> mujoco.MjModel:
    return build_model(params, "rollers")


ASYMMETRIC = dict(roller_angles=(math.radians(35.0), math.radians(-50.0), math.radians(50.0), math.radians(-35.0)))
VARIANTS = {
    "default": {},
    "asymmetric_rollers": ASYMMETRIC,
    "small_robot": dict(wheel_radius=0.05, wheel_width=0.03, wheel_spacing=0.07, d_min=0.15, d_max=0.40, d_init=0.25,
                        wheel_mass=0.3, wheel_inertia=4e-4),
    "tall_heavy_payload": dict(payload_mass=8.0, payload_com_height=0.45, payload_inertia=(0.12, 0.10, 0.06),
                               suspension_stiffness=8000.0),
    "light_payload": dict(payload_mass=0.5, payload_inertia=(0.002, 0.002, 0.002), slide_friction=0.0),
}


# ---------------------------------------------------------------------------------------------------------------------
# structure
@pytest.mark.parametrize("contact", ["virtual", "rollers"])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_builds_from_params(variant: str, contact: str) -> None:
    p = RobotParams.default().replace(**VARIANTS[variant])
    m = build_model(p, contact)
    idx = ModelIndex.from_model(m)
    assert m.opt.timestep == pytest.approx(DEFAULT_TIMESTEP[contact])
    assert float(np.sum(m.body_mass)) == pytest.approx(p.total_mass, rel=1e-9)
    assert idx.contact == contact
    assert idx.d_init == pytest.approx(p.d_init)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert idx.spacing(d) == pytest.approx(p.d_init)
    # B sits on the wheel axis at the wheel radius above the floor at the reference pose
    assert d.site_xpos[idx.site_B][2] == pytest.approx(p.wheel_radius, abs=1e-9)
    # wheel lateral positions follow conventions.wheel_lateral_offsets
    y = wheel_lateral_offsets(p.d_init, p.wheel_spacing)
    hubs = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"hub{i}") for i in range(1, 5)]
    np.testing.assert_allclose(d.xpos[hubs][:, 1], y, atol=1e-12)
    np.testing.assert_allclose(d.xpos[hubs][:, 2], p.wheel_radius, atol=1e-12)


def test_timestep_and_contact_arguments(params: RobotParams) -> None:
    assert DEFAULT_TIMESTEP == {"virtual": 0.0025, "rollers": 0.0005}
    assert build_model(params, timestep=0.002).opt.timestep == pytest.approx(0.002)
    with pytest.raises(ValueError, match="unknown contact"):
        build_model(params, "ideal")
    with pytest.raises(ValueError):
        build_model(params, "virtual", timestep=-1.0)
    with pytest.raises(InvalidParamsError, match="payload_inertia"):  # no rigid body has it: refused up front
        build_model(params.replace(payload_inertia=(0.01, 0.01, 0.05)))


@pytest.mark.parametrize("contact", ["virtual", "rollers"])
def test_names_exist(params: RobotParams, contact: str, virtual, rollers) -> None:
    m = virtual if contact == "virtual" else rollers
    o = mujoco.mjtObj
    expect = {
        o.mjOBJ_JOINT: ["root", "slide_left", "slide_right", *WHEEL_NAMES, "susp1", "susp2", "susp3", "susp4"],
        o.mjOBJ_BODY: ["platform", "left_group", "right_group", "payload"],
        o.mjOBJ_ACTUATOR: list(MOTOR_NAMES),
        o.mjOBJ_SITE: ["B", "L", "R", "imu"],
        o.mjOBJ_SENSOR: ["imu_gyro", "imu_accel", "imu_quat"],
        o.mjOBJ_EQUALITY: ["centering"],
        o.mjOBJ_GEOM: ["floor"],
        o.mjOBJ_CAMERA: ["track"],
    }
    for objtype, names in expect.items():
        for name in names:
            assert mujoco.mj_name2id(m, objtype, name) >= 0, (objtype, name)
    jid = lambda n: mujoco.mj_name2id(m, o.mjOBJ_JOINT, n)  # noqa: E731
    assert m.jnt_type[jid("root")] == mujoco.mjtJoint.mjJNT_FREE
    assert m.jnt_bodyid[jid("root")] == mujoco.mj_name2id(m, o.mjOBJ_BODY, "platform")
    np.testing.assert_allclose(m.jnt_axis[jid("slide_left")], [0, 1, 0])
    np.testing.assert_allclose(m.jnt_axis[jid("slide_right")], [0, -1, 0])
    for i, name in enumerate(WHEEL_NAMES, start=1):
        assert m.jnt_type[jid(name)] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(m.jnt_axis[jid(name)], [0, 1, 0])
        assert m.jnt_type[jid(f"susp{i}")] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_allclose(m.jnt_axis[jid(f"susp{i}")], [0, 0, 1])
    sensor = lambda n: mujoco.mj_name2id(m, o.mjOBJ_SENSOR, n)  # noqa: E731
    imu = mujoco.mj_name2id(m, o.mjOBJ_SITE, "imu")
    assert m.sensor_type[sensor("imu_gyro")] == mujoco.mjtSensor.mjSENS_GYRO
    assert m.sensor_type[sensor("imu_accel")] == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    assert m.sensor_type[sensor("imu_quat")] == mujoco.mjtSensor.mjSENS_FRAMEQUAT
    assert {m.sensor_objid[sensor(n)] for n in ("imu_gyro", "imu_accel", "imu_quat")} == {imu}
    assert m.geom_type[mujoco.mj_name2id(m, o.mjOBJ_GEOM, "floor")] == mujoco.mjtGeom.mjGEOM_PLANE
    # sites: B at the platform origin, imu above it, L / R on the wheel axis at the group centres
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    idx = ModelIndex.from_model(m)
    np.testing.assert_allclose(d.site_xpos[idx.site_B], d.xpos[idx.platform_body], atol=1e-12)
    assert d.site_xpos[idx.site_imu][2] - d.site_xpos[idx.site_B][2] == pytest.approx(0.10)
    np.testing.assert_allclose(d.site_xpos[idx.site_L], [0, params.d_init / 2, params.wheel_radius], atol=1e-12)
    np.testing.assert_allclose(d.site_xpos[idx.site_R], [0, -params.d_init / 2, params.wheel_radius], atol=1e-12)


def test_model_index_addresses(virtual) -> None:
    m = virtual
    idx = ModelIndex.from_model(m)
    o = mujoco.mjtObj
    for k, name in enumerate(WHEEL_NAMES):
        j = mujoco.mj_name2id(m, o.mjOBJ_JOINT, name)
        assert idx.wheel_qpos[k] == m.jnt_qposadr[j] and idx.wheel_qvel[k] == m.jnt_dofadr[j]
        a = idx.motor_actuators[k]
        assert mujoco.mj_id2name(m, o.mjOBJ_ACTUATOR, a) == MOTOR_NAMES[k]
        assert m.actuator_trnid[a, 0] == j and m.actuator_gear[a, 0] == 1.0
    for k in range(4):
        j = mujoco.mj_name2id(m, o.mjOBJ_JOINT, f"susp{k + 1}")
        assert idx.susp_qpos[k] == m.jnt_qposadr[j] and idx.susp_qvel[k] == m.jnt_dofadr[j]
    root = mujoco.mj_name2id(m, o.mjOBJ_JOINT, "root")
    assert (idx.root_qpos, idx.root_qvel) == (m.jnt_qposadr[root], m.jnt_dofadr[root])
    assert idx.gyro_adr == m.sensor_adr[mujoco.mj_name2id(m, o.mjOBJ_SENSOR, "imu_gyro")]
    assert m.geom_bodyid[idx.floor_geom] == 0
    assert len(idx.body_geoms) >= 3 and idx.floor_geom not in idx.body_geoms
    assert set(idx.body_geoms).isdisjoint(idx.wheel_geoms) and len(idx.wheel_geoms) == 4
    assert not idx.wheel_qpos.flags.writeable


def test_parameters_reach_the_model(params: RobotParams, virtual) -> None:
    m = virtual
    o = mujoco.mjtObj
    idx = ModelIndex.from_model(m)
    jid = lambda n: mujoco.mj_name2id(m, o.mjOBJ_JOINT, n)  # noqa: E731
    bid = lambda n: mujoco.mj_name2id(m, o.mjOBJ_BODY, n)  # noqa: E731
    for name in WHEEL_NAMES:
        assert m.dof_armature[m.jnt_dofadr[jid(name)]] == pytest.approx(params.wheel_armature)
    for a in idx.motor_actuators:
        lo, hi = m.actuator_ctrlrange[a]
        assert lo <= -params.max_wheel_torque and hi >= params.max_wheel_torque
    for name in ("slide_left", "slide_right"):
        dof = m.jnt_dofadr[jid(name)]
        assert m.dof_frictionloss[dof] == pytest.approx(params.slide_friction)
        assert m.dof_damping[dof] == pytest.approx(params.slide_damping)
        lo, hi = m.jnt_range[jid(name)]
        assert m.jnt_limited[jid(name)]
        assert params.d_init + 2 * lo == pytest.approx(params.d_min)
        assert params.d_init + 2 * hi == pytest.approx(params.d_max)
    for i in range(1, 5):
        j = jid(f"susp{i}")
        dof = m.jnt_dofadr[j]
        assert m.jnt_stiffness[j] == pytest.approx(params.suspension_stiffness)
        assert m.dof_damping[dof] == pytest.approx(params.suspension_damping)
        lo, hi = m.jnt_range[j]
        assert m.jnt_limited[j] and hi - lo == pytest.approx(2 * params.suspension_travel)
        # the spring is preloaded so the static load compresses it to ~0 (nominal height)
        load = (params.total_mass - 4 * params.wheel_mass) * 9.81 / 4
        assert -m.qpos_spring[m.jnt_qposadr[j]] * params.suspension_stiffness == pytest.approx(load)
    assert m.body_mass[bid("payload")] == pytest.approx(params.payload_mass)
    np.testing.assert_allclose(m.body_inertia[bid("payload")], params.payload_inertia)
    assert m.body_pos[bid("payload")][2] == pytest.approx(params.payload_com_height)
    for g in ("left_group", "right_group"):
        assert m.body_mass[g := bid(g)] == pytest.approx(params.group_mass)
        assert m.body_ipos[g][2] == pytest.approx(params.group_com_height)
    # wheel: hub + carrier + contact body = wheel_mass; axle inertia incl. the coupled contact body
    for i in range(1, 5):
        parts = [bid(f"carrier{i}"), bid(f"hub{i}"), bid(f"contact{i}")]
        assert float(np.sum(m.body_mass[parts])) == pytest.approx(params.wheel_mass)
        eq = mujoco.mj_name2id(m, o.mjOBJ_EQUALITY, f"roll{i}")
        ratio = m.eq_data[eq][1]
        contact_inertia = m.body_inertia[bid(f"contact{i}")][0]  # isotropic
        hub_axle = m.body_inertia[bid(f"hub{i}")][1]  # hub principal axes are B-aligned
        assert hub_axle + contact_inertia * ratio**2 == pytest.approx(params.wheel_inertia)


def test_virtual_contact_geometry(params: RobotParams, virtual) -> None:
    """One contact per wheel, directly under the hub, its frame's first tangent along the roller's free direction."""
    m, d = virtual, mujoco.MjData(virtual)
    idx = ModelIndex.from_model(m)
    for _ in range(200):  # settle (falls slowly from the upright reference, fine for 0.5 s)
        mujoco.mj_step(m, d)
    wheel_contacts = [d.contact[i] for i in range(d.ncon) if d.contact.geom[i][1] in set(idx.wheel_geoms)]
    assert len(wheel_contacts) == 4
    for c in wheel_contacts:
        k = list(idx.wheel_geoms).index(c.geom[1])
        a = params.roller_angles[k]
        free = d.xmat[idx.platform_body].reshape(3, 3) @ np.array([-math.sin(a), math.cos(a), 0.0])
        free[2] = 0.0
        free /= np.linalg.norm(free)
        assert abs(float(np.dot(c.frame[3:6], free))) == pytest.approx(1.0, abs=1e-3)
        np.testing.assert_allclose(c.friction[:2], [params.roller_friction, params.ground_friction])
        hub = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"hub{k + 1}")]
        assert np.linalg.norm(c.pos[:2] - hub[:2]) < 2e-3


def test_visual_wheels_do_not_collide(virtual, rollers) -> None:
    for m in (virtual, rollers):
        idx = ModelIndex.from_model(m)
        floor = idx.floor_geom
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if name.startswith("hub"):
                assert not (m.geom_contype[g] & m.geom_conaffinity[floor]) and \
                    not (m.geom_conaffinity[g] & m.geom_contype[floor]), name


# ---------------------------------------------------------------------------------------------------------------------
# constraints
def test_centering_keeps_platform_at_midpoint(params: RobotParams) -> None:
    """Push only the left slide: the rack and pinion moves both groups equally; the slide stops bound d."""
    m = build_model(params, "virtual")
    m.opt.gravity[:] = 0.0  # floating: only the slides move
    d = mujoco.MjData(m)
    idx = ModelIndex.from_model(m)
    spacings, offsets, diffs = [], [], []
    for force in (12.0, -12.0):
        for _ in range(600):
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[idx.slide_left_qvel] = force
            mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)  # site positions of the new qpos
            b, left, right = d.site_xpos[idx.site_B], d.site_xpos[idx.site_L], d.site_xpos[idx.site_R]
            spacings.append(idx.spacing(d))
            offsets.append(abs(np.linalg.norm(b - left) - np.linalg.norm(b - right)))
            diffs.append(abs(d.qpos[idx.slide_left_qpos] - d.qpos[idx.slide_right_qpos]))
            assert idx.spacing(d) == pytest.approx(float(np.linalg.norm(left - right)), abs=1e-9)
    spacings = np.array(spacings)
    assert spacings.max() - spacings.min() > 0.2  # it really moved
    assert spacings.max() == pytest.approx(params.d_max, abs=3e-3)  # reached the outer stop, not beyond
    assert spacings.min() == pytest.approx(params.d_min, abs=3e-3)
    assert max(offsets) < 2e-3 and max(diffs) < 2e-3


def test_body_touches_ground_when_fallen(virtual) -> None:
    m, d = virtual, mujoco.MjData(virtual)
    idx = ModelIndex.from_model(m)
    mujoco.mj_forward(m, d)
    assert not idx.body_touches_ground(d)
    d.qvel[idx.root_qvel + 4] = 0.5  # a nudge forward, zero torque: it falls over
    touched = False
    for _ in range(1600):
        mujoco.mj_step(m, d)
        if idx.body_touches_ground(d):
            touched = True
            break
    assert touched
    assert abs(pitch_yaw(d.xmat[idx.platform_body])[0]) > 0.5


@pytest.mark.parametrize("contact", ["virtual", "rollers"])
def test_balanced_rest_state_and_imu(params: RobotParams, contact: str, virtual, rollers) -> None:
    """Standing still and balanced: nominal height, suspension near 0, IMU reads gravity, quat = platform."""
    m = virtual if contact == "virtual" else rollers
    run = drive(params, contact, [0, 0, 0, 0], 1.0 if contact == "virtual" else 0.6, model=m)
    assert not run.touched and np.abs(run.pitch).max() < 0.05
    d = mujoco.MjData(m)
    idx = ModelIndex.from_model(m)
    mujoco.mj_forward(m, d)
    for _ in range(int(0.4 / m.opt.timestep)):  # short free settle from the reference pose (upright)
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos[idx.susp_qpos]).max() < 0.3 * params.suspension_travel
    assert d.site_xpos[idx.site_B][2] == pytest.approx(params.wheel_radius, abs=1.5e-3)
    acc = d.sensordata[idx.accel_adr: idx.accel_adr + 3]
    gyro = d.sensordata[idx.gyro_adr: idx.gyro_adr + 3]
    quat = d.sensordata[idx.quat_adr: idx.quat_adr + 4]
    np.testing.assert_allclose(acc, [0, 0, 9.81], atol=0.6)
    assert np.linalg.norm(gyro) < 0.2
    np.testing.assert_allclose(np.abs(quat @ d.xquat[idx.platform_body]), 1.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------------------------------
# the key test: kinematics while balancing
MOTIONS = {
    "forward": [0.5, 0.0, 0.0, 0.0],
    "lateral": [0.0, 0.3, 0.0, 0.0],
    "yaw": [0.0, 0.0, 1.0, 0.0],
    "spacing_out": [0.0, 0.0, 0.0, 0.08],
    "spacing_in": [0.0, 0.0, 0.0, -0.05],
    "forward_yaw": [0.4, 0.0, 0.8, 0.0],
    "lateral_yaw": [0.0, 0.3, 0.8, 0.0],
    "forward_lateral_spacing": [0.3, -0.2, 0.0, 0.05],
    "all": [0.3, 0.2, 0.5, -0.04],
}
VIRTUAL_MEAN_TOL, VIRTUAL_INST_TOL = 0.02, 0.03
ROLLERS_MEAN_TOL, ROLLERS_INST_TOL = 0.035, 0.12


def _check_run(run: Run, params: RobotParams, mean_tol: float, inst_tol: float, label: str) -> None:
    assert not run.touched, f"{label}: the body touched the ground"
    assert np.abs(run.pitch).max() < 0.3, f"{label}: lost balance"
    assert params.d_min - 1e-3 <= run.d.min() and run.d.max() <= params.d_max + 1e-3
    assert run.centre_offset < 2e-3
    w = run.window(0.5)
    mean_err, inst_err = w.errors(params)
    print(f"\n{label}: mean error {100 * mean_err:.2f} %, instantaneous {100 * inst_err:.2f} %, "
          f"tracking {100 * w.tracking(params):.1f} %")
    assert w.tracking(params) < 0.25, f"{label}: did not follow the command"
    assert mean_err <= mean_tol, f"{label}: mean kinematic error {mean_err:.4f} > {mean_tol}"
    assert inst_err <= inst_tol, f"{label}: instantaneous kinematic error {inst_err:.4f} > {inst_tol}"


@pytest.mark.parametrize("motion", list(MOTIONS))
def test_kinematics_virtual(params: RobotParams, virtual, motion: str) -> None:
    run = drive(params, "virtual", MOTIONS[motion], 2.5, model=virtual)
    _check_run(run, params, VIRTUAL_MEAN_TOL, VIRTUAL_INST_TOL, f"virtual/{motion}")


@pytest.mark.parametrize("motion", ["forward", "lateral", "yaw", "spacing_out", "all"])
def test_kinematics_virtual_asymmetric_rollers(motion: str) -> None:
    """A non-mirror roller pattern (35, -50, 50, -35 deg): exercises the cos(a) coupling and tan(a) per wheel."""
    p = RobotParams.default().replace(**ASYMMETRIC)
    run = drive(p, "virtual", MOTIONS[motion], 2.5)
    _check_run(run, p, VIRTUAL_MEAN_TOL, VIRTUAL_INST_TOL, f"virtual-asym/{motion}")


#: The rollers model's motions in the default run (each ~0.6 s); the others are integration cases.
ROLLERS_QUICK = ("yaw", "spacing_out", "all")


@pytest.mark.parametrize("motion", [m if m in ROLLERS_QUICK else pytest.param(m, marks=pytest.mark.integration)
                                    for m in MOTIONS])
def test_kinematics_rollers(params: RobotParams, rollers, motion: str) -> None:
    run = drive(params, "rollers", MOTIONS[motion], 2.0, model=rollers)
    _check_run(run, params, ROLLERS_MEAN_TOL, ROLLERS_INST_TOL, f"rollers/{motion}")


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["default", "asymmetric_rollers"])
@pytest.mark.parametrize("motion", list(MOTIONS))
def test_kinematics_rollers_long(variant: str, motion: str) -> None:
    """Longer runs (8 s, or until the slides are near their stops) and a non-mirror roller pattern."""
    p = RobotParams.default().replace(**VARIANTS[variant])
    ddot = MOTIONS[motion][3]
    travel = (p.d_max - p.d_init) if ddot > 0 else (p.d_init - p.d_min)
    duration = min(8.0, 0.85 * travel / abs(ddot)) if ddot else 8.0
    run = drive(p, "rollers", MOTIONS[motion], duration)
    _check_run(run, p, ROLLERS_MEAN_TOL, ROLLERS_INST_TOL, f"rollers-long-{variant}/{motion}")


# ---------------------------------------------------------------------------------------------------------------------
# rendering
def test_render_rgb_array(params: RobotParams, virtual) -> None:
    m, d = virtual, mujoco.MjData(virtual)
    mujoco.mj_forward(m, d)
    try:
        renderer = mujoco.Renderer(m, 240, 320)
    except Exception as exc:  # pragma: no cover - no GL available at all
        pytest.skip(f"no offscreen GL context: {exc}")
    try:
        renderer.update_scene(d, camera="track")
        img = renderer.render()
    finally:
        renderer.close()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert img.std() > 10.0  # not blank
    # the robot (payload box, groups) is in the middle of the picture: it differs from the edges' floor/sky
    centre = img[60:180, 100:220].astype(float)
    assert np.abs(centre.mean(axis=(0, 1)) - img[:, :40].astype(float).mean(axis=(0, 1))).max() > 10.0
