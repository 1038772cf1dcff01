"""Teachers for imitation: the tuned cascade PID's control law as labels for the ``ik`` action map, consistent
with what was applied.

The trap of a "shadow" PID beside a network: the PID is stateful, and its states (the integrated forward speed, the
integrators of its loops) follow its *own* outputs, not the network's; along the network's path they drift away
from anything the network can see, and labels from them are inconsistent (cloning or DAgger on them falls, with the
currents at the limit). :class:`PidTeacher` removes that: it evaluates the PID's law (the kernel
:func:`policies.pid.pid_loops_batch`, the very code :class:`policies.pid.CascadePid` runs) on the states of the
*student's* map and inputs
(:class:`policies.action_map.BatchMap`): the forward speed the map applied last (``v``), the integral of the
forward-speed error (``x_int``), the integrated yaw error (``yaw_int``) and the spacing reference (``d_err``), all
driven by measurements and by the applied action only. Its only own states are the speed-loop integrators of the
steering and distance cascades, which integrate measured errors. The label is the ``ik`` map's output ``u`` that
would make the map command what the PID would command from there: ``u_0`` from the PID's forward acceleration,
``u_1 = 0`` (the PID passes ydot_B through), ``u_2``/``u_3`` from the steering/distance cascades' outputs minus the
command (each through the inverse of the map's ``ik_scale u + ik_cubic u^3``). What the teacher changes is a
parameter of that law: its gains (``train.imitate.teacher_gains``: speed gains scaled, loop integrators off), the
forward-speed limit (:attr:`Reflex.v_max`) and, as the law's spacing-rate correction, the squeeze reflex
(:class:`Reflex`, off by default).

Run by itself (the map driven by its own labels) it is the tuned PID: the same wheel commands
(tests/test_vec_train.py), as long as no label leaves [-1, 1] and ``|x_int|`` stays within
:data:`policies.action_map.X_INT_MAX` (the PID integrates to ``i_limit / ki_v``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym.params import RobotParams
from policies import pid as _pid
from policies.action_map import BatchMap
from policies.pid import PidGains, gain_matrix, load_gains

_S = layout.OBS_SLICES
#: The map inputs the teacher reads (the ``ik`` map must compute them).
NEEDS = ("x_int", "yaw_int", "d_err")


@dataclass(frozen=True)
class Reflex:
    """What the teacher adds to the PID's law (all off by default: the teacher is the tuned PID).

    * ``v_max`` (m/s): the limit of the integrated forward speed instead of the PID's balance-loop output limit
      (2.0 m/s): a push along x that needs the wheels faster than that to catch the robot is a fall for the PID.
    * the squeeze reflex: a lateral push on the platform squeezes the passive slides to their end stop within
      ~40 ms, faster than the distance loop (limited to 0.3 m/s) spreads the groups; the teacher adds to the spacing
      rate ``clip(-rate_gain * dz(ddot_meas - ddot_cmd, rate_deadzone) + accel_gain * dz(|a_y|, accel_deadzone),
      +-limit)`` (m/s; ``dz`` the dead zone, ``a_y`` the accelerometer's lateral reading, which sees the push within
      a sample, the draw-wire rate after ~5 samples). Standing still or driving, neither leaves its dead zone. It
      enters the PID's law where a ``loops`` correction's spacing rate does (:func:`policies.pid.pid_loops`'s
      ``c2``).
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
        _pid.compile_law()
        spec = amap.spec
        if spec.base != "ik":
            raise ValueError("PidTeacher labels the ik map (env.action.base: ik)")
        missing = [k for k in NEEDS if k not in spec.inputs]
        if missing:
            raise ValueError(f"PidTeacher reads the map inputs {list(NEEDS)}; env.action.inputs lacks {missing}")
        self.amap, self.params = amap, params
        self.gains = gains if gains is not None else load_gains()
        self.dt = amap.dt
        self._g = gain_matrix(self.gains)
        self._integral = np.zeros((amap.n, 2))  # the steering and distance speed-loop integrators
        self._col = {k: layout.OBS_SIZE + spec.inputs.index(k) for k in NEEDS}
        self._pos = [self._col[k] for k in NEEDS]  # the law's position inputs: x_int, yaw_int, d_err
        self._scale = np.asarray(spec.ik_scale, dtype=np.float64)
        self._cubic = np.asarray(spec.ik_cubic, dtype=np.float64)
        self.reflex = reflex if reflex is not None else Reflex()
        v_lim = self.reflex.v_max if self.reflex.v_max is not None else self.gains.balance.out_limit
        self._v_lim = min(float(v_lim), float(spec.v_max))

    def reset(self, rows: np.ndarray | None = None) -> None:
        sel = slice(None) if rows is None else rows
        self._integral[sel] = 0.0

    def label(self, x: np.ndarray) -> np.ndarray:
        """(n, 4) labels in [-1, 1] for network inputs ``x`` (n, input_size) of all robots."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        dt = self.dt
        cmd = x[:, _S["command"]]
        corr = np.zeros((len(x), 3))
        rf = self.reflex
        if rf.rate_gain or rf.accel_gain:
            d_rate = x[:, _S["spacing_rate"].start]
            a_y = x[:, _S["accel"].start + 1]
            corr[:, 2] = np.clip(-rf.rate_gain * _dz(d_rate - cmd[:, 3], rf.rate_deadzone)
                                 + rf.accel_gain * np.maximum(np.abs(a_y) - rf.accel_deadzone, 0.0),
                                 -rf.limit, rf.limit)
        v_prev = self.amap.v
        v_new = v_prev.copy()
        body = np.empty((len(x), 4))
        _pid.pid_loops_batch(self._g, x, np.ascontiguousarray(x[:, self._pos]), corr, v_new, self._integral,
                             self._v_lim, float(self.params.wheel_radius), dt, body)
        c = np.stack([(v_new - v_prev) / dt, np.zeros_like(v_new), body[:, 2] - cmd[:, 2], body[:, 3] - cmd[:, 3]],
                     axis=1)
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
