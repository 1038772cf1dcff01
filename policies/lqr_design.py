"""Design of the LQR baseline from :class:`~odd_gym.params.RobotParams` alone (MuJoCo + SciPy; off the robot).

Pipeline, per spacing ``d`` of a grid over ``[d_min, d_max]`` (:func:`design_point`, docs/lqr.md):

1. **Linearise** the MuJoCo model (:func:`odd_gym.model.build_model`, virtual contacts, the env's physics step)
   about upright standing at spacing ``d`` with :func:`mujoco.mjd_transitionFD` (centred differences): the
   40-dimensional tangent state (positions, velocities) and the four wheel torques. The Coulomb frictions
   (slides' ``frictionloss``, the gearboxes' ``motor_coulomb_friction``) have no slope at rest that means
   anything (stuck or infinitely steep), so the design model leaves them out; they are what the integral action
   and the estimator's noise are for (the tests check the closed loop with the gearbox friction's slope at rest,
   2.6 N m s/rad, and with stuck slides). The virtual contact couples each wheel to its contact body by a soft
   joint equality whose impedance (``solimp``) rises from 0.95 at zero deflection to 0.99 past 1 mrad: at rest,
   finite differences see the softest coupling, which the robot leaves as soon as a wheel carries torque (the
   env's step responses match the 0.99 linearisation and not the 0.95 one, and the tuned PID itself is unstable
   on the latter), so the design model holds the equalities at their loaded impedance (``solimp[1]``).
2. **Close the inner loops the policy commands through**: the env's wheel-speed PI
   (:class:`odd_gym.actuators.SpeedLoop`, one step per physics step) and the C620 current lag
   (:class:`odd_gym.actuators.MotorModel`, exact for a held command) become 8 more states; the policy's action (the
   four wheel-speed targets, rad/s) is held over the ``policy_dt / physics_dt`` physics steps of one policy step.
   This gives the **full model** ``X+ = Phi X + Gamma u`` at the policy rate (48 states).
3. **Reduce** to the 10 states the controller needs (:data:`STATE_NAMES`): pitch, pitch rate, the body velocities
   ``[xdot_B, ydot_B, phidot_B, ddot]`` and the four speed-loop integrators. The other 38 (suspension, roll,
   contact and constraint transients, currents, positions nothing depends on) are replaced by their
   minimum-variance estimate given the kept ones, ``X = Pi z`` with ``Pi = P C' (C P C')^-1``, ``P`` the
   covariance the inputs and disturbances build up over :attr:`DesignSettings.reduction_horizon_s`; so
   ``z+ = (C Phi Pi) z + (C Gamma) u`` (exact for the kept states' own rows, approximate for the rest).
4. **LQR with integral action** on the reduced model plus four integral states (the integrals of the commanded
   minus the estimated ``xdot_B``, ``ydot_B``, ``phidot_B``, and ``d_ref - d`` for the spacing rate), with Bryson
   weights (:class:`DesignSettings`: the deviation each quantity may reach, and the motor current, penalised
   through ``i = kp (u - w) + I``) solved by :func:`scipy.linalg.solve_discrete_are`; the steady state of a
   command gives the feedforward (``z_ss = Nz c``, ``u_ss = Nu c``).
5. **Steady-state Kalman filter** on the reduced model with the IMU's one-sample delay as three more states
   (pitch, pitch rate and yaw rate as the policy sees them), measurements IMU pitch, gyro y and z, the four ESC
   wheel speeds; noise from :class:`odd_gym.sensors.SensorNoise` (white noise plus the episode bias, as noise)
   and the encoders' rpm quantum; process noise from the gearbox friction and a horizontal force on the body.

The schedule (:class:`policies.lqr.LqrGains`) interpolates every matrix linearly in ``d``. ``python -m
policies.lqr_design`` prints the design's timing and closed-loop figures; ``--write`` regenerates the shipped
gains of the default robot (``policies/shipped/lqr.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import scipy
import scipy.linalg as sla

from odd_gym.actuators import SpeedLoopGains
from odd_gym.config import EnvConfig
from odd_gym.conventions import yaw_pitch_roll
from odd_gym.kinematics import wheel_rates
from odd_gym.model import DEFAULT_TIMESTEP, ModelIndex, build_model
from odd_gym.params import RobotParams
from odd_gym.sensors import SensorNoise
from policies.lqr import (
    DESIGN_VERSION,
    LEAN_LIMIT,
    MEAS_NAMES,
    SHIPPED_PATH,
    STATE_NAMES,
    LqrGains,
    runtime_matrices,
)
from policies.pid import D_REF_MARGIN

#: Index of each kept state in the reduced state vector z.
Z = {name: i for i, name in enumerate(STATE_NAMES)}
N_Z = len(STATE_NAMES)
#: Reduced-state indices of the tracked velocities [xdot_B, ydot_B, phidot_B, ddot].
VEL = [Z["xdot"], Z["ydot"], Z["phidot"], Z["ddot"]]
#: Reduced-state indices the IMU reports (delayed), in the order of MEAS_NAMES: tilt pitch, roll, gyro x, y, z.
IMU_STATES = [Z["pitch"], Z["roll"], Z["roll_rate"], Z["pitch_rate"], Z["phidot"]]
N_IMU = len(IMU_STATES)
#: N m s/rad: friction_eps of MotorModel is 0.05 rad/s; the tanh's slope at rest is T_c / eps.
FRICTION_EPS = 0.05


@dataclass(frozen=True)
class DesignSettings:
    """What the design is asked for. Bryson's rule: each weight is 1 / (the deviation that may be reached)^2.

    The values are chosen for the robot's physics, not for benchmark scenarios (docs/lqr.md)."""

    pitch: float = 0.05
    """rad: the lean the controller may use (0.05 rad = 3 deg accelerates at g tan(pitch) = 0.5 m/s^2)."""
    pitch_rate: float = 0.5
    """rad/s: the pitch rate of such a lean taken within 0.1 s."""
    xdot: float = 0.2
    """m/s: forward speed error, a quarter of the task's command range (CommandRanges.xdot_max = 0.8)."""
    ydot: float = 0.125
    """m/s: lateral speed error, a quarter of ydot_max = 0.5."""
    phidot: float = 0.375
    """rad/s: yaw-rate error, a quarter of phidot_max = 1.5."""
    ddot: float = 0.03
    """m/s: spacing-rate error, a quarter of ddot_max = 0.12."""
    integral_time: float = 2.5
    """s: the integral of a speed error is weighted as that speed error held for this long (the x, y and yaw
    integrals' limits are xdot * integral_time, ...): the integrals remove offsets (sensor biases, friction) over
    seconds, about a command's hold time (1.5..4 s), and leave transients to the proportional part. A much shorter
    time turns the speed loop into a position loop that makes up for the lag after a step by overshooting."""
    d_err: float = 0.01
    """m: spacing error d_ref - d (the reference stays 15 mm inside the slides' end stops)."""
    current: float | None = None
    """A: motor current of each wheel; None: the traction limit :func:`traction_current` (6.1 A for the default
    robot): past it the wheel slips, and the encoders no longer tell the body's speed."""
    speed_target: float = 50.0
    """rad/s: a small direct weight on the wheel-speed target (the action's full scale), for regularity."""
    n_grid: int = 7
    """spacings in the schedule, evenly over [d_min, d_max] less D_REF_MARGIN at each end (15 mm)."""
    reduction_horizon_s: float = 0.25
    """s: the covariance P of the reduction is the one white inputs build up over this time (about 1.5 of the
    pendulum's 0.17 s time constant: long enough to excite the balance mode, short of its blow-up)."""
    wheel_torque_noise: float | None = None
    """N m: process noise per wheel and policy step; None: the gearbox's Coulomb friction (motor_coulomb_friction),
    which the design model leaves out."""
    body_force_noise: float | None = None
    """N: process noise, horizontal force on the platform per policy step (what the estimator expects of pushes,
    bumps and the slides' friction); None: chosen by :func:`design` (:func:`robust_force_noise`): the larger it is,
    the sooner the estimator sees a push, but the more it chases the gearbox's stiction, which the model leaves
    out."""
    min_damping: float = 0.2
    """-: the damping ratio the closed loop must keep with the gearbox friction's slope at rest (the worst case of
    the stiction the model leaves out); it bounds body_force_noise."""
    encoder_noise: float | None = None
    """rad/s: wheel-speed measurement noise; None: derived from the robot (:func:`encoder_noise`): the rpm quantum
    and the wheel speed the design model cannot predict because it leaves the gearbox's Coulomb friction out."""
    bias_time: float = 2.0
    """s: the estimator takes the IMU's biases (tilt, gyro; SensorNoise's bias std, constant per run) as random walks
    that drift by one std in this time: it learns a bias within about that time and forgets an old one."""
    imu_delay_samples: int | None = None
    """policy steps of IMU delay the estimator models; None: SensorNoise().imu_delay in whole policy steps (5 ms:
    1 step at 200 Hz)."""

    def resolved(self, params: RobotParams, policy_dt: float, noise: SensorNoise | None = None) -> DesignSettings:
        """A copy with the robot-derived defaults (None) filled in, except body_force_noise (:func:`design`)."""
        noise = noise if noise is not None else SensorNoise()
        return dataclasses.replace(
            self,
            current=self.current if self.current is not None else traction_current(params),
            wheel_torque_noise=(self.wheel_torque_noise if self.wheel_torque_noise is not None
                                else params.motor_coulomb_friction),
            encoder_noise=self.encoder_noise if self.encoder_noise is not None else encoder_noise(params, policy_dt),
            imu_delay_samples=(self.imu_delay_samples if self.imu_delay_samples is not None
                               else imu_delay_steps(noise.imu_delay, policy_dt)))

    def process_noise(self, params: RobotParams) -> np.ndarray:
        """Std of the disturbances [4 wheel torques (N m), body force x, y (N)] per policy step."""
        t = self.wheel_torque_noise if self.wheel_torque_noise is not None else params.motor_coulomb_friction
        # unresolved (None): the slides' Coulomb friction, the smallest value robust_force_noise considers
        f = self.body_force_noise if self.body_force_noise is not None else 2.0 * params.slide_friction
        return np.array([t] * 4 + [f] * 2)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# 1-2. The full linear model at the policy rate
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FullModel:
    """``X+ = Phi X + Gamma u + Gw w`` at the policy rate; X = [MuJoCo tangent state (2 nv, the contact bodies'
    angles as wind-up; B's floor position and heading and the wheel angles dropped: 33), speed-loop integrators I
    (4, A), motor currents i (4, A)]; u: wheel-speed targets (rad/s); w: disturbances [4 wheel torques (N m), body
    force x, y (N)], held over the policy step."""

    d: float
    Phi: np.ndarray
    Gamma: np.ndarray
    Gw: np.ndarray
    Cz: np.ndarray
    """(10, N): the kept states (STATE_NAMES) as functions of X."""
    Cw: np.ndarray
    """(4, N): the encoders' wheel speeds (relative to the body, rad/s)."""
    Ci: np.ndarray
    """(4, N): the motor currents (A)."""
    Cd: np.ndarray
    """(1, N): the spacing d - d_lin (m)."""
    physics_steps: int


def _settled_data(model: mujoco.MjModel, index: ModelIndex, d: float) -> mujoco.MjData:
    """Upright at spacing ``d``, suspension and contacts settled (velocities zeroed every step), at rest."""
    data = mujoco.MjData(model)
    index.set_pose(model, data, d, 0.0, 0.0)
    for _ in range(int(round(1.0 / model.opt.timestep))):
        data.ctrl[:] = 0.0
        mujoco.mj_step(model, data)
        data.qvel[:] = 0.0
    index.set_pose(model, data, d, 0.0, 0.0)  # exact upright again (keeps the settled height and suspension)
    data.qvel[:] = 0.0
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    return data


def _moving_data(model: mujoco.MjModel, index: ModelIndex, params: RobotParams, d: float,
                 motion: tuple[float, float, float]) -> mujoco.MjData:
    """:func:`_settled_data`, then moving at ``motion`` = [xdot_B, ydot_B, phidot_B] (m/s, m/s, rad/s): body,
    wheels and contact bodies as ideal rolling needs (:func:`odd_gym.kinematics.wheel_rates`), the constraint
    forces settled over a few physics steps at zero torque, B put back at the origin with yaw 0."""
    data = _settled_data(model, index, d)
    if not any(motion):
        return data
    w = wheel_rates([*motion, 0.0], d, params.wheel_radius, params.wheel_spacing, params.roller_angles)
    r = index.root_qvel
    data.qvel[r : r + 2] = motion[:2]
    data.qvel[r + 5] = motion[2]
    for k in range(4):
        data.qvel[index.wheel_qvel[k]] = w[k]
        eq = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"roll{k + 1}")
        data.qvel[model.jnt_dofadr[model.eq_obj1id[eq]]] = model.eq_data[eq][1] * w[k]
    for _ in range(4):
        mujoco.mj_step(model, data)
        data.qvel[r + 3 : r + 5] = 0.0  # no pitching or rolling from the settling
        data.qvel[r + 5] = motion[2]
    data.qpos[index.root_qpos : index.root_qpos + 2] = 0.0
    index.set_pose(model, data, index.spacing(data), 0.0, 0.0)
    return data


def _force_jacobian(model: mujoco.MjModel, data: mujoco.MjData, body: int, eps: float = 1e-3) -> np.ndarray:
    """(2 nv, 2) d(next tangent state)/d(horizontal force on ``body``'s CoM, world x, y) over one physics step."""
    nv = model.nv
    out = np.zeros((2 * nv, 2))
    base = mujoco.MjData(model)
    for k in range(2):
        states = []
        for sgn in (1.0, -1.0):
            mujoco.mj_copyData(base, model, data)
            base.xfrc_applied[body, k] = sgn * eps
            mujoco.mj_step(model, base)
            states.append((base.qpos.copy(), base.qvel.copy()))
        dq = np.zeros(nv)
        mujoco.mj_differentiatePos(model, dq, 1.0, states[1][0], states[0][0])
        out[:nv, k] = dq / (2 * eps)
        out[nv:, k] = (states[0][1] - states[1][1]) / (2 * eps)
    return out


def linearise(params: RobotParams, d: float, policy_dt: float = EnvConfig().policy_dt,
              physics_dt: float | None = None, speed_gains: SpeedLoopGains | None = None, *,
              friction_slope: float = 0.0, slide_friction: bool = False,
              motion: tuple[float, float, float] = (0.0, 0.0, 0.0), loaded_equalities: bool = True) -> FullModel:
    """The full linear model (see :class:`FullModel`) of ``params``'s robot at spacing ``d`` (m).

    The design uses the defaults. The robustness checks vary them: ``friction_slope`` (N m s/rad), extra linear
    damping of each gearbox (the tanh's slope at rest, ``motor_coulomb_friction / 0.05`` = 2.6, is the worst
    case); ``slide_friction``: keep the slides' Coulomb friction (linearised at rest: stuck slides); ``motion``:
    linearise about coasting at [xdot_B, ydot_B, phidot_B] instead of standing (no equilibrium: the rollers' free
    direction slides, where finite differences straddle the friction cone's kink); ``loaded_equalities=False``:
    the contact bodies' couplings at the impedance they have with no torque at all (module docstring, step 1)."""
    h = float(physics_dt if physics_dt is not None else DEFAULT_TIMESTEP["virtual"])
    steps = policy_dt / h
    if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
        raise ValueError(f"policy_dt {policy_dt} must be a whole multiple of the physics step {h}")
    steps = int(round(steps))
    model = build_model(params, contact="virtual", timestep=h)
    index = ModelIndex.from_model(model)
    # Linearise the soft contacts without ODD-v1's noslip post-pass: finite differences through it give a
    # degenerate model (it projects the perturbed contact velocities back onto no-slip: every closed loop of the
    # design came out with spectral radius >= 1, measured 2026-12-21). noslip only removes the soft contacts'
    # steady creep (docs/model.md, "Creep"), which a linear model about rest does not have.
    model.opt.noslip_iterations = 0
    if not slide_friction:
        model.dof_frictionloss[:] = 0.0
    if loaded_equalities:
        model.eq_solimp[:, 0] = model.eq_solimp[:, 1]
    data = _moving_data(model, index, params, d, motion)
    nv = model.nv
    n = 2 * nv
    A = np.zeros((n, n))
    B = np.zeros((n, model.nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, A, B, None, None)
    Bf = _force_jacobian(model, data, index.platform_body)
    motor_cols = np.asarray(index.motor_actuators)
    B = B[:, motor_cols]

    g = speed_gains if speed_gains is not None else SpeedLoopGains()
    a = math.exp(-h / params.current_loop_tau)
    kt = params.torque_constant
    b = params.motor_viscous_friction + friction_slope
    N = n + 8
    Wsel = np.zeros((4, n))
    Wsel[np.arange(4), nv + np.asarray(index.wheel_qvel)] = 1.0
    # One physics step as a map of [x (n), I (4), i (4), u (4), w (6)] (the env's order: read w, speed PI,
    # current lag, torque = kt i - b w, mj_step).
    cols = N + 4 + 6
    e = np.zeros((4, cols))
    e[:, :n] = -Wsel
    e[:, N : N + 4] = np.eye(4)
    i_new = np.zeros((4, cols))
    i_new[:, n : n + 4] = np.eye(4)
    i_new += g.ki * h * e
    cmd = g.kp * e + i_new
    cur = np.zeros((4, cols))
    cur[:, n + 4 : n + 8] = a * np.eye(4)
    cur += (1.0 - a) * cmd
    tau = kt * cur
    tau[:, :n] -= b * Wsel
    tau[:, N + 4 : N + 8] += np.eye(4)  # torque disturbances at the wheels
    x_new = np.zeros((n, cols))
    x_new[:, :n] = A
    x_new += B @ tau
    x_new[:, N + 8 :] += Bf
    step = np.vstack([x_new, i_new, cur])
    As, Bs, Ws = step[:, :N], step[:, N : N + 4], step[:, N + 4 :]
    Phi, Gamma, Gw = np.eye(N), np.zeros((N, 4)), np.zeros((N, 6))
    for _ in range(steps):  # targets and disturbances held over the policy step
        Phi, Gamma, Gw = As @ Phi, As @ Gamma + Bs, As @ Gw + Ws

    # Coordinates nothing depends on: the position and heading of B on the floor (with B's velocity in its heading
    # frame) and, once each contact body's angle is written as the wind-up (its angle over the coupling ratio c
    # minus the wheel's: how far the ground contact lags the wheel; MuJoCo equality roll<i>: vroll = c * wheel,
    # soft), the wheel angles. They are dropped (checked: their columns of Phi are unit vectors), so every mode left
    # is one the controller has to care about.
    r = index.root_qvel
    T = np.eye(N)
    wind = []
    for k in range(4):
        eq = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"roll{k + 1}")
        vroll = int(model.jnt_dofadr[model.eq_obj1id[eq]])
        T[vroll, :] = 0.0
        T[vroll, vroll] = 1.0 / model.eq_data[eq][1]
        T[vroll, index.wheel_qvel[k]] = -1.0
        wind.append(vroll)
    # B's velocity in its heading frame instead of the world's (they differ by the heading once B moves).
    # v_B = R(-psi) v_W: linearised, dv_B = R(-psi0) dv_W + dR(-psi)/dpsi v_W0 dpsi.
    psi0 = yaw_pitch_roll(data.xquat[index.platform_body])[0]
    c0, s0 = math.cos(psi0), math.sin(psi0)
    vx0, vy0 = (float(v) for v in data.qvel[r : r + 2])
    T[nv + r : nv + r + 2, nv + r : nv + r + 2] = [[c0, s0], [-s0, c0]]
    T[nv + r + 0, r + 5] = -s0 * vx0 + c0 * vy0
    T[nv + r + 1, r + 5] = -c0 * vx0 - s0 * vy0
    Tinv = np.linalg.inv(T)
    Phi, Gamma, Gw = T @ Phi @ Tinv, T @ Gamma, T @ Gw
    drop = [r + 0, r + 1, r + 5, *index.wheel_qvel]
    off = max(float(np.max(np.abs(Phi[:, j] - np.eye(N)[:, j]))) for j in drop)
    # At rest the columns are unit vectors to finite-difference noise (1e-8..1e-5); coasting is no exact equilibrium
    # (it slows down under friction over the step): the heading then couples at the 1e-3 level.
    if off > (1e-4 if not any(motion) else 1e-2):
        raise RuntimeError(f"linearise: a dropped coordinate influences the dynamics ({off:.2e}): model changed?")
    keep = np.array([j for j in range(N) if j not in set(drop)])
    pos = {j: i for i, j in enumerate(keep)}  # old tangent index -> kept index

    def sel(rows: list[tuple[int, list[int], list[float]]]) -> np.ndarray:
        C = np.zeros((len(rows), len(keep)))
        for i, cols, vals in rows:
            for c, v in zip(cols, vals, strict=True):
                C[i, pos[c]] = v
        return C

    z_rows = [
        # free-joint tangent: rotations about the platform's own axes (= B at the upright pose): x roll, y pitch
        (Z["pitch"], [r + 4], [1.0]), (Z["pitch_rate"], [nv + r + 4], [1.0]),
        (Z["roll"], [r + 3], [1.0]), (Z["roll_rate"], [nv + r + 3], [1.0]),
        (Z["xdot"], [nv + r + 0], [1.0]), (Z["ydot"], [nv + r + 1], [1.0]), (Z["phidot"], [nv + r + 5], [1.0]),
        (Z["ddot"], [nv + index.slide_left_qvel, nv + index.slide_right_qvel], [1.0, 1.0]),
    ]
    for k in range(4):
        z_rows += [(Z[f"w{k + 1}"], [nv + index.wheel_qvel[k]], [1.0]), (Z[f"I{k + 1}"], [n + k], [1.0]),
                   (Z[f"wind{k + 1}"], [wind[k]], [1.0])]
    Cz = sel(z_rows)
    Cw = sel([(k, [nv + index.wheel_qvel[k]], [1.0]) for k in range(4)])
    Ci = sel([(k, [n + 4 + k], [1.0]) for k in range(4)])
    Cd = sel([(0, [index.slide_left_qvel, index.slide_right_qvel], [1.0, 1.0])])  # a slide's tangent = its dof
    Phi, Gamma, Gw = Phi[np.ix_(keep, keep)], Gamma[keep], Gw[keep]
    return FullModel(d=float(d), Phi=Phi, Gamma=Gamma, Gw=Gw, Cz=Cz, Cw=Cw, Ci=Ci, Cd=Cd, physics_steps=steps)


# ---------------------------------------------------------------------------------------------
# 3. Reduction
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReducedModel:
    """``z+ = A z + B u + G w`` on :data:`STATE_NAMES`; ``Cw``, ``Cd`` the wheel speeds and d in z."""

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    Cw: np.ndarray
    Pi: np.ndarray
    """(N, 10): the full state's minimum-variance reconstruction from z."""


def reduce(full: FullModel, settings: DesignSettings, policy_dt: float, sw: np.ndarray) -> ReducedModel:
    """The reduced model (module docstring, step 3); ``sw``: the disturbances' std (DesignSettings.process_noise)."""
    s = settings
    excite = (full.Gamma * (s.speed_target * 0.1) ** 2) @ full.Gamma.T  # white targets, 5 rad/s
    excite = excite + (full.Gw * sw**2) @ full.Gw.T
    P = np.zeros_like(full.Phi)
    Ak = np.eye(full.Phi.shape[0])
    for _ in range(max(1, int(round(s.reduction_horizon_s / policy_dt)))):
        P += Ak @ excite @ Ak.T
        Ak = full.Phi @ Ak
    C = full.Cz
    Pi = P @ C.T @ np.linalg.inv(C @ P @ C.T)
    return ReducedModel(A=C @ full.Phi @ Pi, B=C @ full.Gamma, G=C @ full.Gw, Cw=full.Cw @ Pi, Pi=Pi)


# ---------------------------------------------------------------------------------------------
# 4-5. Regulator and estimator at one spacing
# ---------------------------------------------------------------------------------------------
def _augmented(red: ReducedModel, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The design model [z; xi] with xi+ = xi - dt * (velocities in z)."""
    n = N_Z + 4
    A = np.zeros((n, n))
    A[:N_Z, :N_Z] = red.A
    A[N_Z:, N_Z:] = np.eye(4)
    A[N_Z + np.arange(4), VEL] = -dt
    B = np.zeros((n, 4))
    B[:N_Z] = red.B
    return A, B


def traction_current(params: RobotParams) -> float:
    """A: the wheel current whose torque the floor's friction just carries when the robot stands on four wheels:
    ``ground_friction * (total_mass g / 4) * r / torque_constant``."""
    return params.ground_friction * params.total_mass * 9.81 / 4.0 * params.wheel_radius / params.torque_constant


def _lqr(red: ReducedModel, settings: DesignSettings, dt: float, current: float) -> np.ndarray:
    """Gain K (4, nz + 4) with u = -K [z; xi] (deviations from the command's steady state); ``current`` (A): the
    Bryson limit of each wheel's current."""
    s = settings
    A, B = _augmented(red, dt)
    n = A.shape[0]
    Q = np.zeros((n, n))
    for name, lim in (("pitch", s.pitch), ("pitch_rate", s.pitch_rate), ("xdot", s.xdot), ("ydot", s.ydot),
                      ("phidot", s.phidot), ("ddot", s.ddot)):
        Q[Z[name], Z[name]] = 1.0 / lim**2
    for k, lim in enumerate((s.xdot * s.integral_time, s.ydot * s.integral_time, s.phidot * s.integral_time,
                             s.d_err)):
        Q[N_Z + k, N_Z + k] = 1.0 / lim**2
    # The current each wheel's speed loop asks for during the step: i = kp (u - w) + I, w = Cw z.
    kp = SpeedLoopGains().kp
    Mz = np.zeros((4, n))
    Mz[:, :N_Z] = -kp * red.Cw
    Mz[:, [Z[f"I{k + 1}"] for k in range(4)]] += np.eye(4)
    Mu = kp * np.eye(4)
    wi = 1.0 / current**2
    Q = Q + wi * Mz.T @ Mz
    R = wi * Mu.T @ Mu + np.eye(4) / s.speed_target**2
    S = wi * Mz.T @ Mu
    P = sla.solve_discrete_are(A, B, Q, R, s=S)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)


def _feedforward(red: ReducedModel) -> tuple[np.ndarray, np.ndarray]:
    """(Nz (10, 4), Nu (4, 4)): the steady state z = Nz c, u = Nu c of a command c = [xdot, ydot, phidot, ddot]."""
    M = np.zeros((N_Z + 4, N_Z + 4))
    M[:N_Z, :N_Z] = red.A - np.eye(N_Z)
    M[:N_Z, N_Z:] = red.B
    M[N_Z + np.arange(4), VEL] = 1.0
    rhs = np.zeros((N_Z + 4, 4))
    rhs[N_Z:] = np.eye(4)
    sol = np.linalg.lstsq(M, rhs, rcond=None)[0]
    return sol[:N_Z], sol[N_Z:]


def _estimator_model(red: ReducedModel, delay: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, G, C) of the estimator state [z; the IMU states 1..delay steps old; the IMU's biases (MEAS_NAMES[:5])]
    and its measurements (MEAS_NAMES). The biases are random walks; G's last 5 columns drive them."""
    nd = N_IMU * delay
    n = N_Z + nd + N_IMU
    A = np.eye(n)  # the bias block stays the identity
    A[: N_Z + nd, : N_Z + nd] = 0.0
    A[:N_Z, :N_Z] = red.A
    src = IMU_STATES
    for k in range(delay):  # block k holds the IMU states k + 1 steps old
        rows = N_Z + N_IMU * k + np.arange(N_IMU)
        A[rows, src] = 1.0
        src = list(rows)
    B = np.zeros((n, 4))
    B[:N_Z] = red.B
    G = np.zeros((n, red.G.shape[1] + N_IMU))
    G[:N_Z, : red.G.shape[1]] = red.G
    G[N_Z + nd :, red.G.shape[1] :] = np.eye(N_IMU)
    C = np.zeros((len(MEAS_NAMES), n))
    C[np.arange(N_IMU), src] = 1.0
    C[np.arange(N_IMU), N_Z + nd + np.arange(N_IMU)] = 1.0
    C[N_IMU:, :N_Z] = red.Cw
    return A, B, G, C


def encoder_noise(params: RobotParams, policy_dt: float) -> float:
    """rad/s: the wheel-speed error the estimator must allow for: the ESC's rpm quantum (uniform, ``q / sqrt(12)``)
    and the gearbox's Coulomb friction ``T_c``, which the linear model leaves out: over one policy step it changes
    the wheel's speed by up to ``T_c dt / J`` (``J`` the wheel's own and its rotor's inertia), taken as uniform in
    that range (``/ sqrt(3)``). 0.046 rad/s for the default robot: the wheels are trusted to 0.6 mm/s of rim speed."""
    q = 2.0 * math.pi / 60.0 / params.gear_ratio
    j = params.wheel_armature + params.wheel_inertia
    return math.sqrt(q * q / 12.0 + (params.motor_coulomb_friction * policy_dt / j) ** 2 / 3.0)


def _kalman(red: ReducedModel, noise: SensorNoise, sw: np.ndarray, enc: float, delay: int,
            bias_time: float, dt: float) -> tuple[np.ndarray, ...]:
    """(A, B, C, L) of the steady-state Kalman filter (current-estimate form: x += L (y - C x)). The IMU's biases
    are random walks that reach their std (SensorNoise) in ``bias_time`` s."""
    A, B, G, C = _estimator_model(red, delay)
    walk = math.sqrt(dt / bias_time) * np.array([noise.tilt_bias_std] * 2 + [noise.gyro_bias_std] * 3)
    Qn = (G * np.concatenate([sw, walk]) ** 2) @ G.T + 1e-12 * np.eye(A.shape[0])
    Rn = np.diag([noise.tilt_std**2] * 2 + [noise.gyro_std**2] * 3 + [enc**2] * 4)
    P = sla.solve_discrete_are(A.T, C.T, Qn, Rn)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)
    return A, B, C, L


@dataclass(frozen=True)
class PointDesign:
    """The design at one spacing (arrays as in :class:`policies.lqr.LqrGains`, one grid point)."""

    d: float
    K: np.ndarray
    Nz: np.ndarray
    Nu: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray
    L: np.ndarray
    imu_delay_steps: int
    full: FullModel
    reduced: ReducedModel


def design_point(params: RobotParams, d: float, settings: DesignSettings | None = None,
                 policy_dt: float = EnvConfig().policy_dt, noise: SensorNoise | None = None,
                 full: FullModel | None = None) -> PointDesign:
    """Regulator, feedforward and estimator of ``params``'s robot at spacing ``d`` (m); ``full``: its linearisation
    when already made (``linearise(params, d, policy_dt)``)."""
    noise = noise if noise is not None else SensorNoise()
    s = (settings if settings is not None else DesignSettings()).resolved(params, policy_dt, noise)
    full = full if full is not None else linearise(params, d, policy_dt)
    sw = s.process_noise(params)
    red = reduce(full, s, policy_dt, sw)
    current, encoder, delay = s.current, s.encoder_noise, s.imu_delay_samples
    if current is None or encoder is None or delay is None:  # resolved() fills them in
        raise ValueError(f"design settings not resolved: {s}")
    K = _lqr(red, s, policy_dt, current)
    Nz, Nu = _feedforward(red)
    Ae, Be, Ce, L = _kalman(red, noise, sw, encoder, delay, s.bias_time, policy_dt)
    return PointDesign(d=float(d), K=K, Nz=Nz, Nu=Nu, Ae=Ae, Be=Be, Ce=Ce, L=L, imu_delay_steps=delay, full=full,
                       reduced=red)


def _step_lean(pt: PointDesign, dt: float, seconds: float = 3.0) -> float:
    """rad per m/s: the largest |pitch| of the reduced model's closed loop (state feedback, the policy's law) after a
    unit step of the forward command."""
    red = pt.reduced
    kz, kxi = pt.K[:, :N_Z], pt.K[:, N_Z:]
    fc = pt.Nu + kz @ pt.Nz
    c = np.array([1.0, 0.0, 0.0, 0.0])
    z, xi, peak = np.zeros(N_Z), np.zeros(4), 0.0
    for _ in range(int(round(seconds / dt))):
        u = fc @ c - kz @ z - kxi @ xi
        xi = xi + dt * (c - z[VEL])
        z = red.A @ z + red.B @ u
        peak = max(peak, abs(float(z[Z["pitch"]])))
    return peak


def robust_force_noise(params: RobotParams, settings: DesignSettings, policy_dt: float) -> float:
    """N: the largest body-force process noise on the ladder ``2 slide_friction * sqrt(2)^k`` (k = 0..10: 6..192 N
    for the default robot) for which the closed loop at the middle of the slides keeps ``settings.min_damping``
    with the gearbox friction's slope at rest (``motor_coulomb_friction / 0.05``) and the nominal IMU delay; the
    first rung if none does. Observed in ODD-v0 (default robot): past the limit, standing still turns into a limit
    cycle of the wheels (0.1-0.2 rad/s rms at 50-100 N) exactly as the linear check says."""
    d = 0.5 * (params.d_min + params.d_max)
    stuck = linearise(params, d, policy_dt, friction_slope=params.motor_coulomb_friction / FRICTION_EPS)
    full = linearise(params, d, policy_dt)
    best = 2.0 * params.slide_friction
    for k in range(11):
        f = 2.0 * params.slide_friction * math.sqrt(2.0) ** k
        pt = design_point(params, d, dataclasses.replace(settings, body_force_noise=f), policy_dt, full=full)
        m = runtime_matrices(pt.K, pt.Nz, pt.Nu, pt.Ae, pt.Be, pt.Ce, pt.L)
        rho, zeta = loop_figures(closed_loop(stuck, m, pt.imu_delay_steps, policy_dt), policy_dt)
        if not (rho < 1.0 and zeta >= settings.min_damping):
            break
        best = f
    return best


def design(params: RobotParams, policy_dt: float = EnvConfig().policy_dt,
           settings: DesignSettings | None = None) -> LqrGains:
    """The gain schedule of ``params``'s robot over ``[d_min, d_max]`` (module docstring)."""
    s = settings if settings is not None else DesignSettings()
    t0 = time.perf_counter()
    s = s.resolved(params, policy_dt)
    if s.body_force_noise is None:
        s = dataclasses.replace(s, body_force_noise=robust_force_noise(params, s, policy_dt))
    # The spacing reference stays D_REF_MARGIN inside the end stops; at an end stop itself the linearisation would
    # see the slide's limit constraint (stuck slides).
    ds = np.linspace(params.d_min + D_REF_MARGIN, params.d_max - D_REF_MARGIN, s.n_grid)
    pts = [design_point(params, float(d), s, policy_dt) for d in ds]
    return LqrGains(
        d_grid=ds, K=np.stack([p.K for p in pts]), Nz=np.stack([p.Nz for p in pts]),
        Nu=np.stack([p.Nu for p in pts]), Ae=np.stack([p.Ae for p in pts]), Be=np.stack([p.Be for p in pts]),
        Ce=np.stack([p.Ce for p in pts]), L=np.stack([p.L for p in pts]),
        dt=float(policy_dt), params_digest=params.digest(), design_version=DESIGN_VERSION,
        settings=s.to_dict(), design_s=time.perf_counter() - t0,
        d_limits=(params.d_min, params.d_max), wheel_radius=params.wheel_radius,
        wheel_spacing=params.wheel_spacing, roller_angles=tuple(params.roller_angles),
        xdot_step_lean=max(_step_lean(pt, policy_dt) for pt in pts), imu_delay_steps=pts[0].imu_delay_steps,
        provenance={"mujoco": mujoco.__version__, "scipy": scipy.__version__, "numpy": np.__version__,
                    "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")},
    )


@functools.lru_cache(maxsize=8)
def cached_design(params: RobotParams, policy_dt: float) -> LqrGains:
    """:func:`design` with the default settings, cached per process (keyed by the parameters and the period)."""
    return design(params, policy_dt)


# ---------------------------------------------------------------------------------------------
# Closed-loop analysis on the full model (tests, docs)
# ---------------------------------------------------------------------------------------------
def closed_loop(full: FullModel, gains: LqrGains | dict[str, np.ndarray], imu_delay_samples: int = 1,
                dt: float | None = None) -> np.ndarray:
    """The closed-loop matrix of the full model with :class:`policies.lqr.LqrPolicy`'s linear part at ``full.d``.

    State: [X (N), the IMU delay line (5 per sample of delay), estimator prior (ne), velocity integrals (3)];
    command zero. The policy's step: y from X and the delay line, posterior x = prior + L (y - Ce prior),
    u = -Kz x_z - Kxi [xi; -d] (d from the draw-wire, i.e. X), xi += -dt v(x_z), prior+ = Ae x + Be u. Clipping and the
    integrals' limits are not in it: it is the loop for small deviations. ``gains``: a schedule, or one point's
    :func:`policies.lqr.runtime_matrices` (then ``dt`` is needed)."""
    if isinstance(gains, LqrGains):
        m, dt = gains.runtime_at(full.d), gains.dt
    else:  # one point's runtime matrices (policies.lqr.runtime_matrices) and dt
        m = gains
    N = full.Phi.shape[0]
    ne = m["Ae"].shape[0]
    nd = N_IMU * imu_delay_samples
    o_e, o_i = N + nd, N + nd + ne
    n = o_i + 3
    imu_rows = full.Cz[IMU_STATES]
    My = np.zeros((len(MEAS_NAMES), n))
    if imu_delay_samples == 0:
        My[:N_IMU, :N] = imu_rows
    else:
        My[:N_IMU, o_e - N_IMU : o_e] = np.eye(N_IMU)
    My[N_IMU:, :N] = full.Cw
    prior = np.zeros((ne, n))
    prior[:, o_e:o_i] = np.eye(ne)
    post = m["Mx"] @ np.vstack([prior, My])
    xi = np.zeros((4, n))
    xi[:3, o_i:] = np.eye(3)
    xi[3, :N] = -full.Cd[0]
    u = -m["Kz"] @ post[:N_Z] - m["Kxi"] @ xi
    F = np.zeros((n, n))
    F[:N] = full.Phi @ np.eye(N, n) + full.Gamma @ u
    for k in range(imu_delay_samples):
        rows = slice(N + N_IMU * k, N + N_IMU * (k + 1))
        if k == 0:
            F[rows, :N] = imu_rows
        else:
            F[rows, N + N_IMU * (k - 1) : N + N_IMU * k] = np.eye(N_IMU)
    F[o_e:o_i] = m["Ae"] @ post + m["Be"] @ u
    F[o_i:] = xi[:3] - dt * post[VEL[:3]]
    return F


def loop_figures(F: np.ndarray, dt: float, slow: float = 100.0) -> tuple[float, float]:
    """(spectral radius, smallest damping ratio of the modes slower than ``slow`` rad/s) of a discrete closed loop
    ``F`` with period ``dt`` (s). The damping ratio of a mode ``lambda`` is that of ``s = ln(lambda) / dt``."""
    ev = np.linalg.eigvals(F)
    rho = float(np.max(np.abs(ev)))
    s = np.log(ev[np.abs(ev) > 1e-12].astype(complex)) / dt
    s = s[np.abs(s) < slow]
    zeta = float(np.min(-s.real / np.abs(s))) if s.size else 1.0
    return rho, zeta


def imu_delay_steps(imu_delay: float, dt: float) -> int:
    """Policy steps by which the env's IMU model delays its samples (:class:`odd_gym.sensors.Imu`: the newest sample
    at least ``imu_delay`` old, with 1 us tolerance)."""
    return max(0, math.ceil((imu_delay - 1e-6) / dt))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write the default robot's gains to {SHIPPED_PATH}")
    args = ap.parse_args(argv)
    p = RobotParams.default()
    gains = design(p)
    dt = gains.dt
    print(f"design of the default robot ({p.digest()}): {gains.design_s:.2f} s for {len(gains.d_grid)} spacings; "
          f"body-force noise {gains.settings['body_force_noise']:.1f} N, IMU delay {gains.imu_delay_steps} step(s), "
          f"a forward step of up to {LEAN_LIMIT / gains.xdot_step_lean:.2f} m/s passed at once")
    print("(the randomised robots' closed loops: pytest -s tests/test_lqr.py -k randomised)")
    print()
    print("Closed loop of the full linear model (spectral radius / smallest damping ratio below 100 rad/s):")
    print()
    print("| d (m) | IMU delay 0 | 1 step (nominal) | 2 steps | gearbox friction at rest | stuck slides |")
    print("|---|---|---|---|---|---|")
    for d in gains.d_grid:
        cells = []
        for kw, delay in (({}, 0), ({}, 1), ({}, 2), ({"friction_slope": p.motor_coulomb_friction / FRICTION_EPS}, 1),
                          ({"slide_friction": True}, 1)):
            rho, zeta = loop_figures(closed_loop(linearise(p, float(d), dt, **kw), gains, delay), dt)
            cells.append(f"{rho:.4f} / {zeta:.2f}")
        print(f"| {d:.3f} | " + " | ".join(cells) + " |")
    print()
    print(f"Coasting instead of standing (d = {p.d_init} m, the gains designed at rest):")
    print()
    print("| linearised about | spectral radius / damping |")
    print("|---|---|")
    for motion in ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, 1.0), (0.5, 0.0, 1.0)):
        rho, zeta = loop_figures(closed_loop(linearise(p, p.d_init, dt, motion=motion), gains, 1), dt)
        print(f"| xdot, ydot, phidot = {motion} | {rho:.4f} / {zeta:.2f} |")
    if args.write:
        gains.save(SHIPPED_PATH)
        print(f"wrote {SHIPPED_PATH}")
    return 0


__all__ = ["DesignSettings", "FullModel", "ReducedModel", "PointDesign", "linearise", "reduce", "design_point",
           "design", "cached_design", "closed_loop", "loop_figures", "imu_delay_steps",
           "encoder_noise", "traction_current", "robust_force_noise", "main"]

if __name__ == "__main__":
    raise SystemExit(main())
