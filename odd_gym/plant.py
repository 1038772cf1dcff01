"""The simulated ODD plant for N robots at once: MuJoCo physics, the M3508/C620 motors, the wheel-speed loop, the
sensors, pushes and the true body state. ``ODD-v0`` (N = 1), the vector env (N > 1) and the simulated CAN robot
(``simrobot/robot.py``) all drive this one plant.

One physics substep (:meth:`Plant.substep`) runs, for every robot, in one compiled kernel (numba, see
:mod:`odd_gym._jit`): wheel speeds from the physics state -> encoder quantisation -> speed PI
(:func:`odd_gym.actuators.speed_pi_update`, action mode "speed") -> C620/M3508 model
(:func:`odd_gym.actuators.motor_update`) -> wheel torques into ``ctrl``; push forces into ``xfrc_applied``; then
the backend steps all robots on its thread pool (:mod:`odd_gym.backend`). The readings of the true state
(:meth:`Plant.read_truth`) are one more kernel; the sensor models are :class:`odd_gym.sensors.ImuBank` and
:class:`odd_gym.sensors.DrawWireBank` (per-robot noise and random streams) and the encoders' quantisation.

Each robot can carry its own :class:`RobotParams` and :class:`SensorNoise` (:meth:`Plant.set_robot`): parameters the
MuJoCo model does not read (motor, ESC, encoder, :data:`PLANT_ONLY_FIELDS`) change arrays of the plant only; others
compile that robot's model and swap it in (the batch keeps one model per robot; sizes are the same).

Units: SI (m, rad, s, A, N m); frames and signs of :mod:`odd_gym.conventions`.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from odd_gym import conventions
from odd_gym._jit import kernel
from odd_gym.actuators import (
    MOTOR_NPARAM,
    SPEED_NPARAM,
    SpeedLoopGains,
    motor_params,
    motor_update,
    speed_loop_params,
    speed_pi_update,
)
from odd_gym.backend import MujocoBatchBackend, PhysicsBackend
from odd_gym.errors import ConfigError, InvalidParamsError, brief
from odd_gym.model import ModelIndex, SolverSettings, build_model
from odd_gym.params import RobotParams
from odd_gym.sensors import DrawWireBank, ImuBank, SensorNoise, WheelEncoders, rpm_feedback

#: the frame conventions' functions, compiled for the kernels below
euler_zyx = kernel(conventions.euler_zyx)
heading_velocity = kernel(conventions.heading_velocity)

#: RobotParams fields that the MuJoCo model does not depend on (motor, ESC): changing them changes plant arrays
#: only (and the actuators' ctrlrange, which follows the wheel torque at the current limit). Tested against
#: the model builder in tests/test_vector_env.py (test_plant_only_fields_do_not_change_the_model).
PLANT_ONLY_FIELDS = frozenset({
    "torque_constant", "max_current", "speed_constant", "phase_resistance", "supply_voltage", "current_loop_tau",
    "motor_coulomb_friction", "motor_viscous_friction",
})

# Columns of the truth array (:meth:`Plant.read_truth`), one row per robot. Pitch, roll, gyro and accel are
# contiguous (1..8) in the order the IMU model takes them.
T_YAW, T_PITCH, T_ROLL = 0, 1, 2
"""rad: Z-Y-X Euler angles of the platform (:func:`odd_gym.conventions.yaw_pitch_roll`)."""
T_GYRO = 3
"""3 columns: true angular rate at the IMU (rad/s, body frame), from the MuJoCo gyro sensor."""
T_ACCEL = 6
"""3 columns: true specific force at the IMU (m/s^2, body frame)."""
T_VEL = 9
"""4 columns from here: [xdot_B, ydot_B, phidot_B, ddot] (m/s, m/s, rad/s, m/s), true, in the heading frame."""
T_D = 13
"""m: spacing d from the slide positions."""
T_TOUCH = 14
"""1.0 if a non-wheel robot part touches the floor, else 0.0."""
T_WHEEL = 15
"""4 columns: true wheel rates (rad/s, + rolls forward)."""
N_TRUTH = 19
#: Columns of the IMU's true input [pitch, roll, gyro (3), accel (3)].
T_IMU = slice(T_PITCH, T_ACCEL + 3)


@kernel
def _drive(qvel: np.ndarray, ctrl: np.ndarray, xfrc: np.ndarray, wheel_dof: np.ndarray, motor_act: np.ndarray,
           platform: int, speed_mode: bool, target: np.ndarray, integral: np.ndarray, current: np.ndarray,
           i_cmd: np.ndarray, speed_prm: np.ndarray, motor_prm: np.ndarray, enc: np.ndarray,
           push_force: np.ndarray, push_left: np.ndarray, dt: float) -> int:
    """One substep's controls for every robot: push forces, speed loop (``speed_mode``) or current commands,
    motor model, wheel torques. Returns -1, or the first robot whose wheel speed is not finite."""
    n = qvel.shape[0]
    for r in range(n):
        if push_left[r] > 0:
            push_left[r] -= 1
            for c in range(3):
                xfrc[r, platform, c] = push_force[r, c] if push_left[r] > 0 else 0.0
        sp = speed_prm[r]
        mp = motor_prm[r]
        for k in range(4):
            w = qvel[r, wheel_dof[k]]
            if w != w:
                return r
            if speed_mode:
                fb = rpm_feedback(w, enc[r, 0], enc[r, 1])
                u, integral[r, k] = speed_pi_update(target[r, k], fb, integral[r, k], sp, dt)
            else:
                u = target[r, k]
            i_cmd[r, k] = u
            current[r, k], ctrl[r, motor_act[k]] = motor_update(u, current[r, k], w, mp)
    return -1


@kernel
def _hold(qpos: np.ndarray, qvel: np.ndarray, held: np.ndarray, root_qpos: np.ndarray, rq: int, rv: int) -> None:
    """Freeze the root pose and velocity of the held robots (the operator holding the robot before arming)."""
    for r in range(qpos.shape[0]):
        if held[r]:
            for c in range(7):
                qpos[r, rq + c] = root_qpos[r, c]
            for c in range(6):
                qvel[r, rv + c] = 0.0


@kernel
def _truth(qpos: np.ndarray, qvel: np.ndarray, xquat: np.ndarray, xmat: np.ndarray, sensordata: np.ndarray,
           platform: int, rv: int, sl_q: int, sr_q: int, sl_v: int, sr_v: int, d_init: float,
           wheel_dof: np.ndarray, gyro_adr: int, accel_adr: int, touch_adr: np.ndarray, out: np.ndarray) -> None:
    """The true state of every robot into ``out`` (columns ``T_*``)."""
    for r in range(qpos.shape[0]):
        q = xquat[r, platform]
        yaw, pitch, roll = euler_zyx(q[0], q[1], q[2], q[3])
        out[r, 0] = yaw
        out[r, 1] = pitch
        out[r, 2] = roll
        for c in range(3):
            out[r, 3 + c] = sensordata[r, gyro_adr + c]
            out[r, 6 + c] = sensordata[r, accel_adr + c]
        v = qvel[r]
        vx, vy, wz = heading_velocity(v[rv:rv + 3], v[rv + 3:rv + 6], xmat[r, platform], yaw)
        out[r, 9] = vx
        out[r, 10] = vy
        out[r, 11] = wz
        out[r, 12] = v[sl_v] + v[sr_v]
        out[r, 13] = d_init + qpos[r, sl_q] + qpos[r, sr_q]
        touch = 0.0
        for a in touch_adr:
            if sensordata[r, a] > 0.0:
                touch = 1.0
        out[r, 14] = touch
        for k in range(4):
            out[r, 15 + k] = v[wheel_dof[k]]


@kernel
def _wheel_feedback(truth: np.ndarray, enc: np.ndarray, out: np.ndarray) -> None:
    """Encoder speed feedback (rad/s through integer rpm) of every robot's wheels."""
    for r in range(truth.shape[0]):
        for k in range(4):
            out[r, k] = rpm_feedback(truth[r, 15 + k], enc[r, 0], enc[r, 1])


class Plant:
    """N ODD robots: physics, motors, speed loop, sensors, pushes. See the module docstring.

    State arrays (``(N, 4)`` unless noted, one row per robot, motors 1..4):

    * ``current`` (A): actual torque current of each motor after the last substep (what the C620 reports);
    * ``current_command`` (A): the current commanded in the last substep (speed-loop output or the input);
    * ``speed_integral`` (A): the speed loop's integral term.

    ``truth`` (``(N, N_TRUTH)``, columns ``T_*``) holds the true state after :meth:`read_truth`.
    """

    def __init__(self, params: RobotParams | Sequence[RobotParams] | None = None, n: int | None = None, *,
                 contact: str = "virtual", timestep: float | None = None,
                 noise: SensorNoise | Sequence[SensorNoise] | None = None, imu_period: float | None = None,
                 speed_gains: SpeedLoopGains | None = None, nthread: int = 1,
                 backend: PhysicsBackend | None = None, solver: str | SolverSettings | None = None) -> None:
        plist = _per_robot(params if params is not None else RobotParams.default(), n, RobotParams, "params",
                           InvalidParamsError)
        n = len(plist)
        nlist = _per_robot(noise if noise is not None else SensorNoise(), n, SensorNoise, "noise", ConfigError)
        self.n = n
        self.contact = contact
        self.solver = solver
        self.params: list[RobotParams] = list(plist)
        self.noise: list[SensorNoise] = list(nlist)
        self.speed_gains = speed_gains if speed_gains is not None else SpeedLoopGains()
        self.model = build_model(plist[0], contact=contact, timestep=timestep, solver=solver)
        self.index = ModelIndex.from_model(self.model)
        self.dt = float(self.model.opt.timestep)
        self._timestep = timestep
        self.backend: PhysicsBackend = backend if backend is not None else MujocoBatchBackend(self.model, n, nthread)
        idx = self.index
        self._wheel_dof = np.asarray(idx.wheel_qvel, dtype=np.int64)
        self._motor_act = np.asarray(idx.motor_actuators, dtype=np.int64)
        self._touch_adr = np.asarray(idx.touch_adr, dtype=np.int64)
        self._platform = int(idx.platform_body)

        self.imu = ImuBank(list(nlist), n, sample_period=imu_period)
        self.draw_wire = DrawWireBank(list(nlist), n)
        self.encoders: list[WheelEncoders] = [WheelEncoders(p) for p in plist]

        self.target = np.zeros((n, 4))
        self.current = np.zeros((n, 4))
        self.current_command = np.zeros((n, 4))
        self.speed_integral = np.zeros((n, 4))
        self.truth = np.zeros((n, N_TRUTH))
        self.wheel_feedback = np.zeros((n, 4))
        self._speed_prm = np.zeros((n, SPEED_NPARAM))
        self._motor_prm = np.zeros((n, MOTOR_NPARAM))
        self._enc = np.zeros((n, 2))
        self._push_force = np.zeros((n, 3))
        self._push_left = np.zeros(n, dtype=np.int64)
        self.held = np.zeros(n, dtype=np.bool_)
        self.diverged = np.zeros(n, dtype=np.bool_)
        """robots whose simulation became unstable since their last :meth:`reset` (set by :meth:`step`: MuJoCo reset
        them to the model's defaults, so their state is not the continuation of the episode)."""
        self._any_held = False
        self._held_root = np.zeros((n, 7))
        for r, p in enumerate(plist):
            self._set_plant_rows(r, p)
            if p != plist[0]:
                self._set_model(r, p)

    # ------------------------------------------------------------------------------------------------
    # Robots
    # ------------------------------------------------------------------------------------------------
    def _set_plant_rows(self, r: int, p: RobotParams) -> None:
        self._speed_prm[r] = speed_loop_params(self.speed_gains, p.max_current)
        self._motor_prm[r] = motor_params(p, self.dt)
        self.encoders[r] = enc = WheelEncoders(p)
        self._enc[r] = enc.feedback_constants

    def _set_model(self, r: int, p: RobotParams) -> None:
        self.backend.set_model(r, build_model(p, contact=self.contact, timestep=self._timestep,
                                                   solver=self.solver))

    def set_robot(self, robot: int, params: RobotParams | None = None, noise: SensorNoise | None = None) -> None:
        """Give robot ``robot`` other parameters and/or sensor noise, from its next :meth:`reset` on.

        Motor/ESC fields (:data:`PLANT_ONLY_FIELDS`) change plant arrays and, where the wheel torque at the current
        limit changes, that robot's actuator ctrlrange in place; any other field compiles the robot's model."""
        if params is not None:
            old = self.params[robot]
            changed = {f.name for f in dataclasses.fields(RobotParams)
                       if f.compare and getattr(old, f.name) != getattr(params, f.name)}
            if changed - PLANT_ONLY_FIELDS:
                self._set_model(robot, params)
            elif params.max_wheel_torque != old.max_wheel_torque:
                m = self.backend.model(robot)
                if m is self.model:  # shared with other robots: give this one its own copy
                    m = _copy_model(self.model)
                m.actuator_ctrlrange[self._motor_act] = [-2.0 * params.max_wheel_torque,
                                                         2.0 * params.max_wheel_torque]
                self.backend.set_model(robot, m)
            self.params[robot] = params
            self._set_plant_rows(robot, params)
        if noise is not None:
            self.noise[robot] = noise
            self.imu.set_noise(robot, noise)
            self.draw_wire.set_noise(robot, noise)

    # ------------------------------------------------------------------------------------------------
    # Episodes
    # ------------------------------------------------------------------------------------------------
    def reset(self, robot: int, rng: np.random.Generator, spacing: float, pitch: float = 0.0,
              yaw: float = 0.0) -> None:
        """Start an episode of robot ``robot``: physics to the model defaults, then the pose (spacing m, pitch and
        yaw rad; ``ModelIndex.set_pose``) and ``mj_forward``; motors, speed loop, push and hold cleared; IMU and
        draw-wire reset with ``rng`` (biases drawn from it, in that order)."""
        be = self.backend
        ids = [robot]
        be.reset(ids)
        self.index.write_pose(be.qpos[robot], spacing, pitch, yaw)
        be.forward(ids)
        self.current[robot] = 0.0
        self.current_command[robot] = 0.0
        self.speed_integral[robot] = 0.0
        self.target[robot] = 0.0
        self._push_left[robot] = 0
        self.held[robot] = False
        self._any_held = bool(self.held.any())
        self.imu.reset(robot, rng)
        self.draw_wire.reset(robot, rng)

    def settle(self, robot: int, steps: int) -> None:
        """Let robot ``robot``'s suspension settle for ``steps`` physics steps with its root pose held and no motor
        torque (the other robots do not move: they are held for the duration), then zero its velocities and run
        ``mj_forward``. Used before release by the simulated CAN robot."""
        be = self.backend
        held = self.held.copy()
        ctrl = be.ctrl.copy()
        qpos0, qvel0 = be.qpos.copy(), be.qvel.copy()
        others = np.arange(self.n) != robot
        self.held[:] = True
        self._held_root[:] = be.qpos[:, self.index.root_qpos:self.index.root_qpos + 7]
        be.ctrl[robot] = 0.0
        for _ in range(int(steps)):
            be.step(1)
            _hold(be.qpos, be.qvel, self.held, self._held_root, self.index.root_qpos, self.index.root_qvel)
            be.qpos[others] = qpos0[others]
            be.qvel[others] = qvel0[others]
        be.qvel[robot] = 0.0
        be.ctrl[:] = ctrl
        self.held[:] = held
        be.forward([robot])

    def hold(self, robot: int, on: bool = True, root: np.ndarray | None = None) -> None:
        """Hold robot ``robot``'s root pose (its pose now, or ``root``: the free joint's 7 qpos) and zero its root
        velocity after every substep, or let go."""
        rq = self.index.root_qpos
        self._held_root[robot] = self.backend.qpos[robot, rq:rq + 7] if root is None else root
        self.held[robot] = bool(on)
        self._any_held = bool(self.held.any())

    def push(self, robot: int, impulse: np.ndarray, duration: float = 0.01) -> None:
        """Push robot ``robot``: a horizontal impulse (N s, world [x, y] or [x, y, z]) spread as a constant force over
        ``duration`` s (whole physics steps), at the platform's centre of mass, from the next substep on."""
        j = np.zeros(3)
        imp = np.asarray(impulse, dtype=float)
        if imp.shape not in ((2,), (3,)) or not np.all(np.isfinite(imp)):
            raise ValueError(f"impulse must be 2 or 3 finite numbers (N s), got {brief(impulse)}")
        j[: imp.size] = imp
        steps = max(1, int(round(duration / self.dt)))
        self._push_force[robot] = j / (steps * self.dt)
        self._push_left[robot] = steps + 1  # one extra substep clears the force again

    # ------------------------------------------------------------------------------------------------
    # Stepping and reading
    # ------------------------------------------------------------------------------------------------
    def substep(self, speed_mode: bool = True) -> None:
        """One physics step of every robot with the inputs in :attr:`target` (wheel-speed targets in rad/s for the
        speed loop when ``speed_mode``, else C620 current commands in A)."""
        be = self.backend
        bad = _drive(be.qvel, be.ctrl, be.xfrc_applied, self._wheel_dof, self._motor_act, self._platform,
                     speed_mode, self.target, self.speed_integral, self.current, self.current_command,
                     self._speed_prm, self._motor_prm, self._enc, self._push_force, self._push_left, self.dt)
        if bad >= 0:
            raise FloatingPointError(f"robot {bad}: the simulation diverged (wheel speed is not finite)")
        be.step(1)
        if self._any_held:
            _hold(be.qpos, be.qvel, self.held, self._held_root, self.index.root_qpos, self.index.root_qvel)

    def step(self, nsub: int, speed_mode: bool = True) -> None:
        """``nsub`` substeps (:meth:`substep`) with the inputs held. Flags in :attr:`diverged` the robots whose
        simulation MuJoCo found unstable (NaN, inf or huge ``qpos``/``qvel``/``qacc``) and reset to the model's
        defaults within them, since their last :meth:`reset` (MuJoCo's warning counters)."""
        for _ in range(nsub):
            self.substep(speed_mode)
        self.backend.unstable(self.diverged)

    def read_truth(self) -> np.ndarray:
        """Fill and return :attr:`truth` (columns ``T_*``): the true state after the last substep. As with
        ``mj_step``, pose-derived values (attitude, sensors) describe the state before that substep's integration,
        velocities and slide positions the state after it."""
        be, idx = self.backend, self.index
        _truth(be.qpos, be.qvel, be.xquat, be.xmat, be.sensordata, self._platform, idx.root_qvel,
               idx.slide_left_qpos, idx.slide_right_qpos, idx.slide_left_qvel, idx.slide_right_qvel, idx.d_init,
               self._wheel_dof, idx.gyro_adr, idx.accel_adr, self._touch_adr, self.truth)
        return self.truth

    def read_wheel_feedback(self) -> np.ndarray:
        """Fill and return :attr:`wheel_feedback`: each wheel's rate (rad/s) as its ESC reports it (integer rotor
        rpm), from :attr:`truth` (call :meth:`read_truth` first)."""
        _wheel_feedback(self.truth, self._enc, self.wheel_feedback)
        return self.wheel_feedback

    def positions(self, robot: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World positions (m) of B, L and R of robot ``robot`` (before the last substep's integration)."""
        s, idx = self.backend.site_xpos[robot], self.index
        return s[idx.site_B].copy(), s[idx.site_L].copy(), s[idx.site_R].copy()

    def data(self, robot: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Robot ``robot`` as an ``MjData`` with its derived fields computed (rendering, inspection)."""
        return self.backend.data(robot, data)

    def robot_model(self, robot: int) -> mujoco.MjModel:
        """The MuJoCo model robot ``robot`` runs on."""
        return self.backend.model(robot)


def _per_robot(value, n: int | None, kind: type, name: str, error: type[ConfigError]) -> list:
    if isinstance(value, kind):
        return [value] * (1 if n is None else int(n))
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise error(f"{name}: expected {kind.__name__} or a list of them, got {type(value).__name__}")
    items = list(value)
    if n is not None and len(items) != n:
        raise ValueError(f"{name}: got {len(items)} values for {n} robots")
    if not items:
        raise ValueError(f"{name}: need at least one robot")
    for v in items:
        if not isinstance(v, kind):
            raise error(f"{name}: expected {kind.__name__}, got {type(v).__name__}")
    return items


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    return copy.copy(model)
