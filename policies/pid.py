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
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from odd_gym import layout
from odd_gym.kinematics import wheel_rates
from odd_gym.params import RobotParams
from odd_gym.yamlio import load_file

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
    """Gains from a YAML file written by ``train.tune_pid`` (keys ``balance``, ``steering``, ``distance``)."""
    data = load_file(path, "PID gains file")  # odd_gym.yamlio: duplicate keys, non-text refused in one line
    if not isinstance(data, dict):
        raise ValueError(f"PID gains file {path}: expected a mapping of loops, got {type(data).__name__}")
    loops = {}
    for f_ in fields(PidGains):
        if f_.name not in data:
            raise ValueError(f"{path}: missing loop {f_.name!r}")
        loops[f_.name] = LoopGains(**data[f_.name])
    return PidGains(**loops)


class _Cascade:
    """Position PD -> speed PI with conditional integration, plus the speed reference as feedforward.

    ``speed_ref = feedforward + clip(kp * pos_err + kd * pos_rate_err, pos_limit)``;
    ``out = clip(speed_ref + kp_v * e + I, out_limit)`` with ``e = speed_ref - speed`` and
    ``I = clip(I + ki_v * e * dt, i_limit)`` integrated only while ``out`` is not saturated in the direction
    of ``e``. Scalar, allocation-free.
    """

    def __init__(self, g: LoopGains) -> None:
        self.g = g
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def __call__(self, pos_err: float, pos_rate_err: float, feedforward: float, speed: float, dt: float) -> float:
        g = self.g
        speed_ref = feedforward + _clip(g.kp * pos_err + g.kd * pos_rate_err, g.pos_limit)
        e = speed_ref - speed
        out = speed_ref + g.kp_v * e + self.integral
        if abs(out) < g.out_limit or out * e < 0:
            self.integral = _clip(self.integral + g.ki_v * e * dt, g.i_limit)
        return _clip(speed_ref + g.kp_v * e + self.integral, g.out_limit)


def _clip(x: float, limit: float) -> float:
    return limit if x > limit else (-limit if x < -limit else x)


class CascadePid:
    """Parallel cascade PID for ``ODD-v0`` (action mode "speed"). Pure numpy; runs in env and on the robot."""

    action_mode = "speed"
    obs_version = layout.OBS_VERSION

    def __init__(self, params: RobotParams, dt: float, gains: PidGains | None = None,
                 correction_washout_s: float = CORRECTION_WASHOUT_S) -> None:
        """``correction_washout_s`` (s): a correction passed to :meth:`act` goes through a first-order high-pass
        with this time constant, so it can shape transients but never holds a steady offset (the robot cannot
        drift because of it); ``inf`` disables the filter."""
        if not correction_washout_s > 0:
            raise ValueError(f"correction_washout_s must be > 0 s, got {correction_washout_s!r}")
        self.params = params
        self.dt = float(dt)
        self.correction_washout_s = float(correction_washout_s)
        self.gains = gains if gains is not None else load_gains()
        self._alpha = np.asarray(params.roller_angles)
        self._balance = _Cascade(self.gains.balance)
        self._steer = _Cascade(self.gains.steering)
        self._dist = _Cascade(self.gains.distance)
        self.reset()

    def reset(self) -> None:
        self._balance.reset()
        self._steer.reset()
        self._dist.reset()
        self._v_offset = 0.0  # m/s, integrated balance acceleration
        self._yaw_err = 0.0  # rad, integral of (commanded - measured) yaw rate
        self._d_ref: float | None = None  # m, integrated spacing reference
        self._x_err = 0.0
        self._c_low = np.zeros(3)  # low-passed correction (the washout's state)
        self._c_first = True

    def act(self, observation: np.ndarray, correction: np.ndarray | None = None) -> np.ndarray:
        """Normalised wheel-speed targets for one observation.

        ``correction`` (optional, see :data:`CORRECTION_NAMES`): [rad, m/s, m/s], after the washout filter
        (``correction_washout_s``), added to the balance loop's pitch reference (then limited to
        +-:data:`PITCH_REF_MAX`), to the commanded ydot_B and to the distance loop's ddot before the mix. A
        learned policy uses it to reshape the loops' references while the PID keeps the robot balanced
        (``policies.learned``, ``correction: loops``)."""
        o = layout.split_observation(np.asarray(observation, dtype=float))
        c0 = c1 = c2 = 0.0
        if correction is not None:  # washout: the correction minus its low-passed value
            c = np.asarray(correction, dtype=float)
            if c.shape != (3,) or not np.all(np.isfinite(c)):  # a NaN would poison the filter until reset()
                raise ValueError(f"correction must be 3 finite values {CORRECTION_NAMES}, got {correction!r}")
            if self._c_first and np.isfinite(self.correction_washout_s):
                self._c_low[:] = c  # the filter starts settled on the first correction: no start-up kick
            self._c_first = False
            c0, c1, c2 = (float(v) for v in c - self._c_low)
            self._c_low += (c - self._c_low) * min(1.0, self.dt / self.correction_washout_s)
        p, dt = self.params, self.dt
        cmd = o["command"]
        pitch = float(o["tilt"][0])
        pitch_rate = float(o["gyro"][1])
        yaw_rate = float(o["gyro"][2])
        d = float(o["spacing"][0])
        d_rate = float(o["spacing_rate"][0])
        wheel = o["wheel_speed"]
        # Forward speed of B from the encoders: the encoders measure the wheel relative to the body, so the
        # rolling rate over the floor is that plus the body's pitch rate; the mean over the four wheels
        # cancels the yaw and lateral terms of the map for mirror-symmetric rollers.
        v_fwd = p.wheel_radius * (float(np.mean(wheel)) + pitch_rate)

        # Balance: speed PI -> pitch reference -> pitch PD -> forward acceleration -> speed offset.
        gb = self.gains.balance
        e_v = float(cmd[0]) - v_fwd
        x_lim = gb.i_limit / gb.ki_v if gb.ki_v > 0 else 0.0
        self._x_err = _clip(self._x_err + e_v * dt, x_lim)
        pitch_ref = _clip(_clip(gb.kp_v * e_v + gb.ki_v * self._x_err, gb.pos_limit) + c0, PITCH_REF_MAX)
        accel = gb.kp * (pitch - pitch_ref) + gb.kd * pitch_rate
        self._v_offset = _clip(self._v_offset + accel * dt, gb.out_limit)
        xdot = self._v_offset

        # Steering: yaw PD on the integrated yaw error -> yaw-rate PI on the gyro.
        self._yaw_err = _clip(self._yaw_err + (float(cmd[2]) - yaw_rate) * dt, 0.5)
        phidot = self._steer(self._yaw_err, 0.0, float(cmd[2]), yaw_rate, dt)

        # Distance: d PD on the draw-wire -> ddot PI on its rate.
        if self._d_ref is None:
            self._d_ref = d
        self._d_ref = min(max(self._d_ref + float(cmd[3]) * dt, p.d_min + D_REF_MARGIN), p.d_max - D_REF_MARGIN)
        ddot = self._dist(self._d_ref - d, 0.0, float(cmd[3]), d_rate, dt) + c2

        body = np.array([xdot, float(cmd[1]) + c1, phidot, ddot])
        # Rolling rates over the floor, expressed relative to the (pitching) body as the encoders see them.
        target = wheel_rates(body, d, p.wheel_radius, p.wheel_spacing, self._alpha) - pitch_rate
        return np.clip(target / layout.WHEEL_SPEED_SCALE, -1.0, 1.0)
