"""Teachers for imitation: the tuned cascade PID's control law as labels for the ``ik`` action map, consistent
with what was applied.

The trap of a "shadow" PID beside a network: the PID is stateful, and its states (the integrated forward speed, the
integrators of its loops) follow its *own* outputs, not the network's; along the network's path they drift away
from anything the network can see, and labels from them are inconsistent (cloning or DAgger on them falls, with the
currents at the limit). :class:`PidTeacher` removes that: it evaluates the PID's law (:class:`policies.pid.CascadePid`,
the same gains and formulas) on the states of the *student's* map and inputs
(:class:`policies.action_map.BatchMap`): the forward speed the map applied last (``v``), the integral of the
forward-speed error (``x_int``), the integrated yaw error (``yaw_int``) and the spacing reference (``d_err``), all
driven by measurements and by the applied action only. Its only own states are the speed-loop integrators of the
steering and distance cascades, which integrate measured errors. The label is the ``ik`` map's output ``u`` that
would make the map command what the PID would command from there: ``u_0`` from the PID's forward acceleration,
``u_1 = 0`` (the PID passes ydot_B through), ``u_2``/``u_3`` from the steering/distance cascades' outputs minus the
command (each through the inverse of the map's ``ik_scale u + ik_cubic u^3``). :class:`Reflex` adds what the PID
lacks against pushes (off by default).

Run by itself (the map driven by its own labels) it is the tuned PID: the same wheel commands
(tests/test_teacher.py), as long as no label leaves [-1, 1] and ``|x_int|`` stays within
:data:`policies.action_map.X_INT_MAX` (the PID integrates to ``i_limit / ki_v``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym.params import RobotParams
from policies.action_map import BatchMap
from policies.pid import PITCH_REF_MAX, LoopGains, PidGains, load_gains

_S = layout.OBS_SLICES
#: The map inputs the teacher reads (the ``ik`` map must compute them).
NEEDS = ("x_int", "yaw_int", "d_err")


class _Cascades:
    """:class:`policies.pid._Cascade` (position PD -> speed PI, conditional integration) for ``n`` robots."""

    def __init__(self, g: LoopGains, n: int) -> None:
        self.g = g
        self.integral = np.zeros(n)

    def __call__(self, pos_err: np.ndarray, feedforward: np.ndarray, speed: np.ndarray, dt: float) -> np.ndarray:
        g = self.g
        speed_ref = feedforward + np.clip(g.kp * pos_err, -g.pos_limit, g.pos_limit)  # kd acts on a zero rate
        e = speed_ref - speed
        out = speed_ref + g.kp_v * e + self.integral
        grow = (np.abs(out) < g.out_limit) | (out * e < 0)
        self.integral = np.where(grow, np.clip(self.integral + g.ki_v * e * dt, -g.i_limit, g.i_limit),
                                 self.integral)
        return np.clip(speed_ref + g.kp_v * e + self.integral, -g.out_limit, g.out_limit)


@dataclass(frozen=True)
class Reflex:
    """What the teacher adds to the PID's law (all off by default: the teacher is the tuned PID).

    * ``v_max`` (m/s): the limit of the integrated forward speed instead of the PID's balance-loop output limit
      (2.0 m/s): a push along x that needs the wheels faster than that to catch the robot is a fall for the PID.
    * the squeeze reflex: a lateral push on the platform squeezes the passive slides to their end stop within
      ~40 ms, faster than the distance loop (limited to 0.3 m/s) spreads the groups; the teacher adds to the spacing
      rate ``clip(-rate_gain * dz(ddot_meas - ddot_cmd, rate_deadzone) + accel_gain * dz(|a_y|, accel_deadzone),
      +-limit)`` (m/s; ``dz`` the dead zone, ``a_y`` the accelerometer's lateral reading, which sees the push within
      a sample, the draw-wire rate after ~5 samples). Standing still or driving, neither leaves its dead zone.
    """

    v_max: float | None = None
    rate_gain: float = 0.0
    """(m/s) of spacing rate per (m/s) of the measured spacing rate's error beyond the dead zone."""
    rate_deadzone: float = 0.1
    """m/s."""
    accel_gain: float = 0.0
    """(m/s) of spacing rate per (m/s^2) of lateral specific force beyond the dead zone."""
    accel_deadzone: float = 5.0
    """m/s^2."""
    limit: float = 2.0
    """m/s: limit of the reflex's spacing rate."""


def _dz(x: np.ndarray, width: float) -> np.ndarray:
    return np.sign(x) * np.maximum(np.abs(x) - width, 0.0)


def invert_cubic(c: np.ndarray, a: float, b: float) -> np.ndarray:
    """u with ``a u + b u^3 = c`` (a > 0, b >= 0: monotonic, one real root), elementwise."""
    c = np.asarray(c, dtype=np.float64)
    if b <= 0:
        return c / a
    p, q = a / b, c / b  # u^3 + p u - q = 0
    r = np.sqrt(q * q / 4.0 + p**3 / 27.0)
    return np.cbrt(q / 2.0 + r) + np.cbrt(q / 2.0 - r)


class PidTeacher:
    """Labels ``u`` (n, 4) for an ``ik`` :class:`~policies.action_map.BatchMap` of ``n`` robots (see the module
    docstring). Call :meth:`label` once per control period with the network input the map just produced (after
    :meth:`~policies.action_map.BatchMap.inputs`, before the map acts)."""

    def __init__(self, amap: BatchMap, params: RobotParams, gains: PidGains | None = None,
                 reflex: Reflex | None = None) -> None:
        spec = amap.spec
        if spec.base != "ik":
            raise ValueError("PidTeacher labels the ik map (env.action.base: ik)")
        missing = [k for k in NEEDS if k not in spec.inputs]
        if missing:
            raise ValueError(f"PidTeacher reads the map inputs {list(NEEDS)}; env.action.inputs lacks {missing}")
        self.amap, self.params = amap, params
        self.gains = gains if gains is not None else load_gains()
        self.dt = amap.dt
        n = amap.n
        self._steer = _Cascades(self.gains.steering, n)
        self._dist = _Cascades(self.gains.distance, n)
        self._col = {k: layout.OBS_SIZE + spec.inputs.index(k) for k in NEEDS}
        self._scale = np.asarray(spec.ik_scale, dtype=np.float64)
        self._cubic = np.asarray(spec.ik_cubic, dtype=np.float64)
        self.reflex = reflex if reflex is not None else Reflex()
        v_lim = self.reflex.v_max if self.reflex.v_max is not None else self.gains.balance.out_limit
        self._v_lim = min(float(v_lim), float(spec.v_max))

    def reset(self, rows: np.ndarray | None = None) -> None:
        sel = slice(None) if rows is None else rows
        self._steer.integral[sel] = 0.0
        self._dist.integral[sel] = 0.0

    def label(self, x: np.ndarray) -> np.ndarray:
        """(n, 4) labels in [-1, 1] for network inputs ``x`` (n, input_size) of all robots."""
        x = np.asarray(x, dtype=np.float64)
        p, gb, dt = self.params, self.gains.balance, self.dt
        cmd = x[:, _S["command"]]
        pitch = x[:, _S["tilt"].start]
        gyro = x[:, _S["gyro"]]
        pitch_rate, yaw_rate = gyro[:, 1], gyro[:, 2]
        v_meas = p.wheel_radius * (x[:, _S["wheel_speed"]].mean(axis=1) + pitch_rate)
        e_v = cmd[:, 0] - v_meas
        x_int = x[:, self._col["x_int"]]
        pitch_ref = np.clip(np.clip(gb.kp_v * e_v + gb.ki_v * x_int, -gb.pos_limit, gb.pos_limit),
                            -PITCH_REF_MAX, PITCH_REF_MAX)
        accel = gb.kp * (pitch - pitch_ref) + gb.kd * pitch_rate
        v_prev = self.amap.v
        v_new = np.clip(v_prev + accel * dt, -self._v_lim, self._v_lim)
        phidot = self._steer(x[:, self._col["yaw_int"]], cmd[:, 2], yaw_rate, dt)
        d_rate = x[:, _S["spacing_rate"].start]
        ddot = self._dist(x[:, self._col["d_err"]], cmd[:, 3], d_rate, dt)
        rf = self.reflex
        if rf.rate_gain or rf.accel_gain:
            a_y = x[:, _S["accel"].start + 1]
            ddot = ddot + np.clip(-rf.rate_gain * _dz(d_rate - cmd[:, 3], rf.rate_deadzone)
                                  + rf.accel_gain * np.maximum(np.abs(a_y) - rf.accel_deadzone, 0.0),
                                  -rf.limit, rf.limit)
        c = np.stack([(v_new - v_prev) / dt, np.zeros_like(v_new), phidot - cmd[:, 2], ddot - cmd[:, 3]], axis=1)
        u = np.zeros_like(c)
        for k in (0, 2, 3):
            if self._scale[k] > 0:
                u[:, k] = invert_cubic(c[:, k], self._scale[k], self._cubic[k])
        return np.clip(u, -1.0, 1.0)


class TeacherPolicy:
    """The teacher driving its own ``ik`` map, as a :class:`policies.base.Policy` (one robot): what the student
    imitates, for measuring it on the benchmark's scenarios (``python -m eval.teacher``). Built for the nominal
    robot, as the student is."""

    action_mode = "speed"

    def __init__(self, spec: Any, params: RobotParams, dt: float, gains: PidGains | None = None,
                 reflex: Reflex | None = None) -> None:
        self.spec, self.params, self.dt = spec, params, float(dt)
        self.gains, self.reflex = gains, reflex
        self.obs_version = layout.OBS_VERSION
        self.reset()

    def reset(self) -> None:
        self.map = self.spec.build_batch(self.params, self.dt, 1)
        self.teacher = PidTeacher(self.map, self.params, self.gains, self.reflex)

    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64).reshape(1, -1)
        x = self.map.inputs(obs)
        return self.map(self.teacher.label(x), obs)[0]
