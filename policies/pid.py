"""The paper's parallel cascade PID (section V-B), as a :class:`~policies.base.Policy`.

Four loops, as the paper describes them, all fed from the robot's own sensors (the env observation):

* balance -- pitch PD position loop (IMU pitch and pitch rate) with a PI speed loop on the forward wheel
  speed (encoders): the speed PI sets the pitch reference, the pitch PD sets the forward acceleration,
  which is integrated into a forward speed offset. (A velocity-servoed wheel needs the integration: a pitch
  PD that set the wheel *speed* directly has no restoring term and cannot balance.)
* steering -- yaw PD position loop (yaw error integrated from the gyro against the commanded yaw rate)
  with a PI speed loop on the yaw rate (gyro z).
* distance -- d PD position loop (draw-wire d against the integrated spacing-rate command) with a PI speed
  loop on the draw-wire rate.
* motor -- speed PI -> current: the env's / runtime's :class:`odd_gym.actuators.SpeedLoop`, fed with the
  wheel-speed targets this policy returns (action mode "speed"); the current loop is the C620's.

The three speed outputs and the commanded body motion are mixed into the four wheel-speed targets with the
ODD kinematics (:func:`odd_gym.kinematics.wheel_rates`). Every loop has output limits and conditional
integration (anti-windup); integrators start at zero and the position references start at the measured
values on the first call after :meth:`reset`.

The law is written once, as kernels over N robots (:func:`cascade_update`, :func:`pid_loops`,
:func:`pid_loops_batch`, :func:`cascade_pid_batch`; compiled with numba where it is installed, the same arithmetic
interpreted where not, :mod:`odd_gym._jit`). :class:`CascadePid` runs it for one robot or ``n``; the PID base of
:mod:`policies.action_map` is one :class:`CascadePid` of N robots; the imitation teacher (:mod:`train.teacher`) runs
:func:`pid_loops_batch` on the ``ik`` map's integrals (docs/pid.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from odd_gym import _jit, layout, loader
from odd_gym.params import RobotParams

#: m: the spacing reference stays this far inside [d_min, d_max] (the slides' end stops).
D_REF_MARGIN = 0.015

#: The loop inputs a learned correction may add to (:meth:`CascadePid.act`'s ``correction``), in this order:
#: the balance loop's pitch reference (rad), the lateral body speed ydot_B (m/s) and the spacing rate ddot (m/s)
#: that go into the kinematic mix.
CORRECTION_NAMES = ("pitch_ref", "ydot", "ddot")
#: rad: limit of the corrected pitch reference (the fall limit of ODD-v0 is 0.6 rad).
PITCH_REF_MAX = 0.35
#: s: default time constant of the correction's washout (high-pass) filter.
CORRECTION_WASHOUT_S = 1.5


@dataclass(frozen=True)
class LoopGains:
    """Gains of one cascade: position PD (kp, kd) then speed PI (kp_v, ki_v), with output limits."""

    kp: float
    kd: float
    kp_v: float
    ki_v: float
    pos_limit: float
    """limit of the position loop's output."""
    out_limit: float
    """limit of the cascade's output (units of the speed it adds to the mix)."""
    i_limit: float
    """limit of the speed-loop integrator's contribution."""


@dataclass(frozen=True)
class PidGains:
    """Gains of the parallel cascade PID. Units in each field's docstring; see docs/pid.md.

    The defaults here are the hand-set starting point of the search; the tuned gains are
    :func:`load_gains` (what ``policies.make("pid", env)`` and ``CascadePid(..., gains=None)`` use)."""

    balance: LoopGains = field(default_factory=lambda: LoopGains(
        kp=60.0, kd=9.0, kp_v=0.15, ki_v=0.05, pos_limit=0.25, out_limit=2.0, i_limit=0.12,
    ))
    """pitch PD: (m/s^2)/rad and (m/s^2)/(rad/s) of forward acceleration; speed PI: rad of pitch reference per
    m/s of speed error and per m of its integral; pos_limit: rad of pitch reference; out_limit: m/s offset."""
    steering: LoopGains = field(default_factory=lambda: LoopGains(
        kp=3.0, kd=0.0, kp_v=0.6, ki_v=4.0, pos_limit=1.5, out_limit=2.0, i_limit=1.0,
    ))
    """yaw PD: (rad/s)/rad; yaw-rate PI: (rad/s)/(rad/s) and /rad; limits in rad/s."""
    distance: LoopGains = field(default_factory=lambda: LoopGains(
        kp=4.0, kd=0.0, kp_v=0.5, ki_v=3.0, pos_limit=0.2, out_limit=0.3, i_limit=0.15,
    ))
    """d PD: (m/s)/m; ddot PI: (m/s)/(m/s) and /m; limits in m/s."""


#: The gains found by ``python -m train.tune_pid`` (docs/pid.md), shipped with the package.
TUNED_GAINS_PATH = Path(__file__).with_name("pid_gains.yaml")


def load_gains(path: str | Path = TUNED_GAINS_PATH) -> PidGains:
    """Gains from a YAML file written by ``train.tune_pid``: every loop (``balance``, ``steering``, ``distance``)
    with every gain, and the ``searched`` record of the search that found them (not read). Read by the one strict
    config loader (:mod:`odd_gym.loader`): an unknown or missing key, a value that is not a finite number, is one
    :class:`~odd_gym.errors.ConfigError` line naming the file and the key."""
    what = "PID gains file"
    data = loader.read_mapping(path, what, empty=": name the gains of the balance, steering and distance loops")
    data.pop("searched", None)  # train.tune_pid's record of the search, not a gain
    return loader.build(PidGains, data, source=f"{what} {path}", required=[f.name for f in fields(PidGains)])


# ---------------------------------------------------------------------------------------------
# The law, written once: kernels over N robots (odd_gym._jit: numba where installed, the same arithmetic without)
# ---------------------------------------------------------------------------------------------
_LAW: list[str] = []
_COMPILED = False


def _law(fn):  # type: ignore[no-untyped-def]
    """Mark ``fn`` as a function of the law: written plain, compiled in place on first use (:func:`compile_law`)."""
    _LAW.append(fn.__name__)
    return fn


def compile_law() -> None:
    """Compile the law's functions in place (numba, where installed; else they stay plain), once. Called by the
    first :meth:`CascadePid.act` / :meth:`CascadePid.act_batch` and by the teacher; so importing this module, or
    building a policy, loads no numba (the robot runtime warms its policies up before arming: the compilation, or
    the load from numba's cache, falls there and not into a cycle)."""
    global _COMPILED
    if not _COMPILED:
        _jit.compile_in_place(globals(), _LAW)
        _COMPILED = True


#: Columns of a loop's gain row (:func:`gain_matrix`), in :class:`LoopGains`' field order.
KP, KD, KP_V, KI_V, POS_LIMIT, OUT_LIMIT, I_LIMIT = range(7)
#: Rows of the gain matrix: the balance, steering and distance loops.
BALANCE, STEERING, DISTANCE = range(3)

#: Columns of :attr:`CascadePid.state` (one row per robot): the integral of the forward-speed error (m), the
#: integrated forward speed (m/s), the integrated yaw error (rad), the spacing reference (m, NaN until the first
#: call), the steering and distance speed-loop integrators, the washout's low-passed correction (3) and whether the
#: washout has seen its first correction yet (1.0: not yet).
S_X, S_V, S_YAW, S_D_REF, S_I_STEER, S_I_DIST, S_C_LOW, S_C_FIRST = 0, 1, 2, 3, 4, 5, 6, 9
N_STATE = 10
#: rad: limit of the integrated yaw error (the ``ik`` map's ``yaw_int`` input keeps the same limit).
YAW_ERR_MAX = 0.5

# Columns of the constant row :class:`CascadePid` hands to :func:`cascade_pid_batch`.
_P_DT, _P_R, _P_W, _P_X_LIM, _P_D_LO, _P_D_HI, _P_V_LIM, _P_WASH, _P_WASH_ON = range(9)
_O_CMD = layout.OBS_SLICES["command"].start
_O_PITCH = layout.OBS_SLICES["tilt"].start
_O_GYRO = layout.OBS_SLICES["gyro"].start
_O_WHEEL = layout.OBS_SLICES["wheel_speed"].start
_O_D = layout.OBS_SLICES["spacing"].start
_O_D_RATE = layout.OBS_SLICES["spacing_rate"].start
_SCALE = float(layout.WHEEL_SPEED_SCALE)


def loop_row(g: LoopGains) -> np.ndarray:
    """A loop's gains as the kernels read them: shape (7,), columns :data:`KP` .. :data:`I_LIMIT`."""
    return np.array([float(getattr(g, f.name)) for f in fields(LoopGains)])


def gain_matrix(gains: PidGains) -> np.ndarray:
    """The gains as the kernels read them: shape (3, 7), rows :data:`BALANCE`, :data:`STEERING`, :data:`DISTANCE`
    (:func:`loop_row` each)."""
    return np.stack([loop_row(g) for g in (gains.balance, gains.steering, gains.distance)])


@_law
def _clip(x: float, limit: float) -> float:
    return limit if x > limit else (-limit if x < -limit else x)


@_law
def cascade_update(g: np.ndarray, integral: float, pos_err: float, pos_rate_err: float, feedforward: float,
                   speed: float, dt: float) -> tuple[float, float]:
    """One cascade, one step: position PD -> speed PI with conditional integration, the speed reference as
    feedforward. ``g``: a gain row. Returns ``(output, new integral)``:

    ``speed_ref = feedforward + clip(kp * pos_err + kd * pos_rate_err, pos_limit)``;
    ``out = clip(speed_ref + kp_v * e + I, out_limit)`` with ``e = speed_ref - speed`` and
    ``I = clip(I + ki_v * e * dt, i_limit)`` integrated only while ``out`` is not saturated in the direction
    of ``e``."""
    speed_ref = feedforward + _clip(g[KP] * pos_err + g[KD] * pos_rate_err, g[POS_LIMIT])
    e = speed_ref - speed
    out = speed_ref + g[KP_V] * e + integral
    if abs(out) < g[OUT_LIMIT] or out * e < 0:
        integral = _clip(integral + g[KI_V] * e * dt, g[I_LIMIT])
    return _clip(speed_ref + g[KP_V] * e + integral, g[OUT_LIMIT]), integral


@_law
def forward_speed(obs: np.ndarray, r: int, radius: float) -> float:
    """m/s: the forward speed of B from robot ``r``'s encoders and gyro (see :func:`pid_loops`)."""
    w = obs[r, _O_WHEEL] + obs[r, _O_WHEEL + 1]
    w = w + obs[r, _O_WHEEL + 2]
    w = w + obs[r, _O_WHEEL + 3]
    return radius * (w / 4.0 + obs[r, _O_GYRO + 1])


@_law
def pid_loops(g: np.ndarray, obs: np.ndarray, r: int, v_meas: float, x_int: float, yaw_int: float, d_err: float,
              c0: float, c1: float, c2: float, v: float, i_steer: float, i_dist: float, v_limit: float,
              dt: float) -> tuple[float, float, float, float, float, float]:
    """The cascade PID's law for robot ``r`` of ``obs`` (rows of at least ``OBS_SIZE``): its body rates from the
    measurements, the loops' position inputs and their states. Returns ``(xdot, ydot, phidot, ddot, i_steer,
    i_dist)``; ``xdot`` is the new integrated forward speed ``v``.

    * balance: speed PI (``x_int`` the integral of the forward-speed error ``cmd_0 - v_meas``) -> pitch reference
      (+ ``c0``, limited to +-:data:`PITCH_REF_MAX`) -> pitch PD -> forward acceleration, integrated into ``v``
      (limited to +-``v_limit``);
    * steering: :func:`cascade_update` on the yaw error ``yaw_int`` and the gyro's yaw rate, the commanded yaw rate
      as feedforward;
    * distance: :func:`cascade_update` on the spacing error ``d_err`` and the draw-wire rate, the commanded spacing
      rate as feedforward, then + ``c2``;
    * ydot_B: the command's, + ``c1``.
    """
    gb = g[BALANCE]
    e_v = obs[r, _O_CMD] - v_meas
    pitch_ref = _clip(_clip(gb[KP_V] * e_v + gb[KI_V] * x_int, gb[POS_LIMIT]) + c0, PITCH_REF_MAX)
    accel = gb[KP] * (obs[r, _O_PITCH] - pitch_ref) + gb[KD] * obs[r, _O_GYRO + 1]
    v = _clip(v + accel * dt, v_limit)
    phidot, i_steer = cascade_update(g[STEERING], i_steer, yaw_int, 0.0, obs[r, _O_CMD + 2], obs[r, _O_GYRO + 2],
                                     dt)
    ddot, i_dist = cascade_update(g[DISTANCE], i_dist, d_err, 0.0, obs[r, _O_CMD + 3], obs[r, _O_D_RATE], dt)
    return v, obs[r, _O_CMD + 1] + c1, phidot, ddot + c2, i_steer, i_dist


@_law
def pid_loops_batch(g: np.ndarray, obs: np.ndarray, pos: np.ndarray, corr: np.ndarray, v: np.ndarray,
                    integral: np.ndarray, v_limit: float, radius: float, dt: float, body: np.ndarray) -> None:
    """:func:`pid_loops` for every robot, on position inputs kept elsewhere: ``pos`` (n, 3) = [x_int, yaw_int,
    d_err], ``corr`` (n, 3) = [c0, c1, c2]; updates ``v`` (n,) and ``integral`` (n, 2) = [steering, distance] and
    writes the body rates (n, 4) into ``body``. (The teacher, :mod:`train.teacher`, runs the law this way on the
    ``ik`` map's integrals.)"""
    for r in range(obs.shape[0]):
        xd, yd, ph, dd, i_s, i_d = pid_loops(g, obs, r, forward_speed(obs, r, radius), pos[r, 0], pos[r, 1],
                                             pos[r, 2], corr[r, 0], corr[r, 1], corr[r, 2], v[r], integral[r, 0],
                                             integral[r, 1], v_limit, dt)
        v[r] = xd
        integral[r, 0] = i_s
        integral[r, 1] = i_d
        body[r, 0] = xd
        body[r, 1] = yd
        body[r, 2] = ph
        body[r, 3] = dd


@_law
def cascade_pid_batch(g: np.ndarray, prm: np.ndarray, tan: np.ndarray, obs: np.ndarray, corr: np.ndarray,
                      has_corr: bool, state: np.ndarray, out: np.ndarray) -> None:
    """:class:`CascadePid`'s step for every robot: the correction's washout, the loops' position inputs integrated
    from the measurements (state columns ``S_*``), :func:`pid_loops`, and the kinematic mix into normalised
    wheel-speed targets (``out``, (n, 4)) relative to the pitching body. ``prm``: the constant row (``_P_*``),
    ``tan``: tan of the four roller angles."""
    dt = prm[_P_DT]
    radius = prm[_P_R]
    for r in range(obs.shape[0]):
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        if has_corr:  # washout: the correction minus its low-passed value
            if state[r, S_C_FIRST] != 0.0:
                if prm[_P_WASH_ON] != 0.0:  # the filter starts settled on the first correction: no start-up kick
                    for k in range(3):
                        state[r, S_C_LOW + k] = corr[r, k]
                state[r, S_C_FIRST] = 0.0
            c0 = corr[r, 0] - state[r, S_C_LOW]
            c1 = corr[r, 1] - state[r, S_C_LOW + 1]
            c2 = corr[r, 2] - state[r, S_C_LOW + 2]
            for k in range(3):
                state[r, S_C_LOW + k] += (corr[r, k] - state[r, S_C_LOW + k]) * prm[_P_WASH]
        # The loops' position inputs, integrated from the measurements and the command.
        v_meas = forward_speed(obs, r, radius)
        state[r, S_X] = _clip(state[r, S_X] + (obs[r, _O_CMD] - v_meas) * dt, prm[_P_X_LIM])
        state[r, S_YAW] = _clip(state[r, S_YAW] + (obs[r, _O_CMD + 2] - obs[r, _O_GYRO + 2]) * dt, YAW_ERR_MAX)
        d = obs[r, _O_D]
        d_ref = state[r, S_D_REF]
        if d_ref != d_ref:  # NaN: the reference starts at the first measurement
            d_ref = d
        d_ref = min(max(d_ref + obs[r, _O_CMD + 3] * dt, prm[_P_D_LO]), prm[_P_D_HI])
        state[r, S_D_REF] = d_ref
        xb, yb, ph, dd, i_s, i_d = pid_loops(g, obs, r, v_meas, state[r, S_X], state[r, S_YAW], d_ref - d,
                                             c0, c1, c2, state[r, S_V], state[r, S_I_STEER], state[r, S_I_DIST],
                                             prm[_P_V_LIM], dt)
        state[r, S_V] = xb
        state[r, S_I_STEER] = i_s
        state[r, S_I_DIST] = i_d
        # The mix (odd_gym.kinematics.wheel_rates): rolling rates over the floor, expressed relative to the
        # (pitching) body as the encoders see them, normalised.
        w = prm[_P_W]
        yo = 0.5 * (d + w)
        yi = 0.5 * (d - w)
        vl = yb + 0.5 * dd
        vr = yb - 0.5 * dd
        q = obs[r, _O_GYRO + 1]
        out[r, 0] = _clip(((xb - yo * ph + tan[0] * vl) / radius - q) / _SCALE, 1.0)
        out[r, 1] = _clip(((xb - yi * ph + tan[1] * vl) / radius - q) / _SCALE, 1.0)
        out[r, 2] = _clip(((xb + yi * ph + tan[2] * vr) / radius - q) / _SCALE, 1.0)
        out[r, 3] = _clip(((xb + yo * ph + tan[3] * vr) / radius - q) / _SCALE, 1.0)


class CascadePid:
    """Parallel cascade PID for ``ODD-v0`` (action mode "speed") for ``n`` robots (one by default): :meth:`act`
    for one robot, :meth:`act_batch` for all. Runs in the env, on the robot and in the training env (the PID base of
    :mod:`policies.action_map`); the arithmetic is :func:`cascade_pid_batch`."""

    action_mode = "speed"
    obs_version = layout.OBS_VERSION
    #: a closed-loop balancer (:data:`policies.base.BALANCER_DOC`): the robot runtime accepts it as the fallback.
    balancer = True

    def __init__(self, params: RobotParams, dt: float, gains: PidGains | None = None,
                 correction_washout_s: float = CORRECTION_WASHOUT_S, n: int = 1) -> None:
        """``correction_washout_s`` (s): a correction passed to :meth:`act` goes through a first-order high-pass
        with this time constant, so it can shape transients but never holds a steady offset (the robot cannot
        drift because of it); ``inf`` disables the filter."""
        if not correction_washout_s > 0:
            raise ValueError(f"correction_washout_s must be > 0 s, got {correction_washout_s!r}")
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, got {n!r}")
        self.params = params
        self.dt = float(dt)
        self.n = int(n)
        self.correction_washout_s = float(correction_washout_s)
        self.gains = gains if gains is not None else load_gains()
        self._alpha = np.asarray(params.roller_angles)
        gb = self.gains.balance
        self._g = gain_matrix(self.gains)
        prm = np.zeros(9)
        prm[_P_DT] = self.dt
        prm[_P_R] = float(params.wheel_radius)
        prm[_P_W] = float(params.wheel_spacing)
        prm[_P_X_LIM] = gb.i_limit / gb.ki_v if gb.ki_v > 0 else 0.0
        prm[_P_D_LO] = params.d_min + D_REF_MARGIN
        prm[_P_D_HI] = params.d_max - D_REF_MARGIN
        prm[_P_V_LIM] = gb.out_limit
        prm[_P_WASH] = min(1.0, self.dt / self.correction_washout_s)
        prm[_P_WASH_ON] = 1.0 if math.isfinite(self.correction_washout_s) else 0.0
        self._prm = prm
        self._tan = np.array([math.tan(a) for a in params.roller_angles])
        self.state = np.zeros((self.n, N_STATE))
        """the robots' states, columns ``S_*``."""
        self._no_corr = np.zeros((self.n, 3))
        self.reset()

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Start over (robots ``rows``; all when None): integrators and the washout at zero, the position references
        taken from the next measurement."""
        sel = slice(None) if rows is None else rows
        self.state[sel] = 0.0
        self.state[sel, S_D_REF] = np.nan
        self.state[sel, S_C_FIRST] = 1.0

    def batch(self, n: int) -> CascadePid:
        """The same PID (gains, robot, rates) for ``n`` robots at once (:meth:`act_batch`, :meth:`reset` of rows):
        row ``i`` computes what a one-robot PID fed robot ``i``'s observations would, to the last bit (the law is a
        loop over rows). The batched episode runner (:func:`odd_gym.tasks.episode.run_batched`) uses it."""
        return CascadePid(self.params, self.dt, self.gains, self.correction_washout_s, n)

    def act(self, observation: np.ndarray, correction: np.ndarray | None = None) -> np.ndarray:
        """Normalised wheel-speed targets (4,) for one observation (``n`` = 1).

        ``correction`` (optional, see :data:`CORRECTION_NAMES`): [rad, m/s, m/s], after the washout filter
        (``correction_washout_s``), added to the balance loop's pitch reference (then limited to
        +-:data:`PITCH_REF_MAX`), to the commanded ydot_B and to the distance loop's ddot before the mix. A
        learned policy uses it to reshape the loops' references while the PID keeps the robot balanced
        (``policies.learned``, ``correction: loops``)."""
        if self.n != 1:
            raise ValueError(f"act() is for one robot; this PID runs {self.n} (act_batch)")
        c = None
        if correction is not None:
            c = np.asarray(correction, dtype=float)
            if c.shape != (3,):
                raise ValueError(f"correction must be 3 finite values {CORRECTION_NAMES}, got {correction!r}")
            c = c.reshape(1, 3)
        return self.act_batch(np.asarray(observation, dtype=float).reshape(1, -1), c)[0]

    def act_batch(self, observations: np.ndarray, correction: np.ndarray | None = None) -> np.ndarray:
        """Normalised wheel-speed targets (n, 4) for the observations (n, OBS_SIZE) of all robots; ``correction``:
        (n, 3) or None (see :meth:`act`)."""
        obs = np.ascontiguousarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[0] != self.n or obs.shape[1] < layout.OBS_SIZE:
            raise ValueError(f"observations must have shape ({self.n}, {layout.OBS_SIZE}), got {obs.shape}")
        if correction is None:
            c, has = self._no_corr, False
        else:
            c = np.ascontiguousarray(correction, dtype=np.float64)
            # a NaN would poison the filter until reset()
            if c.shape != (self.n, 3) or not np.all(np.isfinite(c)):
                raise ValueError(f"correction must be 3 finite values {CORRECTION_NAMES} per robot, "
                                 f"got {correction!r}")
            has = True
        out = np.empty((self.n, layout.ACTION_SIZE))
        if not _COMPILED:
            compile_law()
        cascade_pid_batch(self._g, self._prm, self._tan, obs, c, has, self.state, out)
        return out
