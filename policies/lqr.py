"""The LQR baseline at run time: a gain-scheduled LQR with integral action and a steady-state Kalman filter.

Pure numpy (the robot runtime imports it). The gains come from :mod:`policies.lqr_design` (MuJoCo + SciPy, off the
robot), made from :class:`~odd_gym.params.RobotParams` alone and shipped for the default robot in
``policies/shipped/lqr.json`` with the parameters' digest; :func:`load` refuses a file made for another robot.
:func:`make` (what ``policies.make("lqr", env)`` calls) loads the shipped file when the digest matches and designs
otherwise (needs MuJoCo; ~1 s, cached per process).

One step of :meth:`LqrPolicy.act`, every matrix interpolated linearly in the measured spacing d between the
design's grid points (:meth:`LqrGains.runtime_at`):

1. measurement ``y`` (:data:`MEAS_NAMES`) = IMU pitch and roll, the gyro, the four ESC wheel speeds;
2. estimate ``x = x_prior + L (y - Ce x_prior)``, ``x = [z; the IMU states one step old; the IMU's biases]`` with
   ``z`` the reduced state :data:`STATE_NAMES` (the IMU reports 5 ms late: the filter predicts through the delay);
3. ``u = Nu c - Kz (z - Nz c) - Kxi xi`` (wheel-speed targets, rad/s) for the command ``c`` with the integral states
   ``xi = [int(xdot_c - xdot), int(ydot_c - ydot), int(phidot_c - phidot), d_ref - d]`` (``d_ref`` integrates the
   commanded spacing rate and stays 15 mm inside the end stops, like the PID's; ``d`` is the draw-wire reading; a
   spacing rate that pushes ``d_ref`` against its limit is dropped from ``c``);
4. the action ``u / WHEEL_SPEED_SCALE`` clipped to [-1, 1]; the velocity integrals integrate only while no target
   is clipped (anti-windup) and stay within :data:`INTEGRAL_LIMITS`;
5. ``x_prior = Ae x + Be u_applied``.

State lives in the object only between :meth:`LqrPolicy.reset` calls; the same observations give the same actions.
"""

from __future__ import annotations

import bisect
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.kinematics import body_velocity
from odd_gym.params import RobotParams
from policies.pid import D_REF_MARGIN

#: The schedule shipped for the default robot.
SHIPPED_PATH = Path(__file__).with_name("shipped") / "lqr.json"
FORMAT = "odd-lqr-v1"
#: Bump when the design changes what the gains mean (the shipped file records it; loading checks it).
DESIGN_VERSION = 1

#: The reduced state z of the design: rad, rad/s, m/s, m/s, rad/s, m/s, then the speed loops' integrators (A).
STATE_NAMES = ("pitch", "pitch_rate", "xdot", "ydot", "phidot", "ddot", "roll", "roll_rate", "w1", "w2", "w3", "w4",
               "I1", "I2", "I3", "I4", "wind1", "wind2", "wind3", "wind4")
#: The integral states xi: m, m, rad, m.
INTEGRAL_NAMES = ("x_int", "y_int", "yaw_int", "d_err")
#: The estimator's measurements (rad, rad/s, rad/s, wheel rad/s relative to the body).
MEAS_NAMES = ("tilt_pitch", "tilt_roll", "gyro_x", "gyro_y", "gyro_z", "wheel1", "wheel2", "wheel3", "wheel4")
#: rad: the lean up to which the linear model holds (sin and cos within 1.2 % of their linearisation).
LEAN_LIMIT = 0.15
#: m/s^2: the acceleration that lean sustains, g tan(LEAN_LIMIT).
MAX_ACCEL = 9.81 * math.tan(LEAN_LIMIT)
#: Bounds of the three velocity integrals (m, m, rad): anti-windup.
INTEGRAL_LIMITS = np.array([0.3, 0.3, 0.6])

_IDX = {name: i for i, name in enumerate(STATE_NAMES)}
_VEL = np.array([_IDX[k] for k in ("xdot", "ydot", "phidot", "ddot")])
#: The reduced states the IMU reports, in the order of its measurements (MEAS_NAMES[:5]).
_IMU = np.array([_IDX[k] for k in ("pitch", "roll", "roll_rate", "pitch_rate", "phidot")])
_NZ = len(STATE_NAMES)
_CMD = layout.OBS_SLICES["command"]
_TILT = layout.OBS_SLICES["tilt"]
_GYRO = layout.OBS_SLICES["gyro"]
_WHEEL = layout.OBS_SLICES["wheel_speed"]
_SPACING = layout.OBS_SLICES["spacing"].start


@dataclass(frozen=True)
class LqrGains:
    """A gain schedule over the spacing d. Arrays have a leading axis over :attr:`d_grid` (n grid points).

    K (n, 4, nz + 4): ``u = -K [z; xi]``; Nz (n, nz, 4), Nu (n, 4, 4): the steady state of a command; Ae (n, ne, ne),
    Be (n, ne, 4), Ce (n, 9, ne), L (n, ne, 9): the Kalman filter (``nz = len(STATE_NAMES)``,
    ``ne = nz + 5 * imu_delay_steps + 5``: the reduced state, the IMU's delay line, the IMU's biases)."""

    d_grid: np.ndarray
    K: np.ndarray
    Nz: np.ndarray
    Nu: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray
    L: np.ndarray
    dt: float
    params_digest: str
    design_version: int
    d_limits: tuple[float, float]
    wheel_radius: float
    wheel_spacing: float
    roller_angles: tuple[float, ...]
    xdot_step_lean: float
    """rad per m/s: the largest |pitch| of the linear closed loop's response to a step of the forward command."""
    imu_delay_steps: int
    """policy steps of IMU delay the estimator models (its state: z, the delay line, then the IMU's 5 biases)."""
    settings: dict[str, Any] = field(default_factory=dict)
    design_s: float = 0.0
    provenance: dict[str, Any] = field(default_factory=dict)
    """what made the file: library versions, date (informative; not checked)."""

    _ARRAYS = ("d_grid", "K", "Nz", "Nu", "Ae", "Be", "Ce", "L")

    def __post_init__(self) -> None:
        n = len(self.d_grid)
        ne = self.Ae.shape[-1]
        shapes = {"K": (n, 4, len(STATE_NAMES) + 4), "Nz": (n, len(STATE_NAMES), 4), "Nu": (n, 4, 4),
                  "Ae": (n, ne, ne), "Be": (n, ne, 4), "Ce": (n, len(MEAS_NAMES), ne), "L": (n, ne, len(MEAS_NAMES))}
        bad = [f"{k} {getattr(self, k).shape} != {v}" for k, v in shapes.items() if getattr(self, k).shape != v]
        if ne != _NZ + len(_IMU) * (self.imu_delay_steps + 1):
            bad.append(f"estimator size {ne} != {_NZ} + 5 x (IMU delay {self.imu_delay_steps} + biases)")
        if not (math.isfinite(self.xdot_step_lean) and self.xdot_step_lean > 0):
            bad.append(f"xdot_step_lean must be > 0, got {self.xdot_step_lean}")
        if n < 2 or np.any(np.diff(self.d_grid) <= 0):
            bad.append(f"d_grid must have >= 2 increasing spacings, got {self.d_grid}")
        if any(not np.all(np.isfinite(getattr(self, k))) for k in self._ARRAYS):
            bad.append("non-finite values")
        if bad:
            raise PolicyMismatchError("invalid LQR gains: " + "; ".join(bad))

    @property
    def n_estimator(self) -> int:
        return int(self.Ae.shape[-1])

    def runtime_grid(self) -> dict[str, np.ndarray]:
        """:func:`runtime_matrices` per grid point (leading axis)."""
        return runtime_matrices(self.K, self.Nz, self.Nu, self.Ae, self.Be, self.Ce, self.L)

    def runtime_at(self, d: float) -> dict[str, np.ndarray]:
        """:meth:`runtime_grid` interpolated at spacing ``d`` (m), held constant outside the grid (fresh arrays)."""
        return {k: v.copy() for k, v in _Schedule(self.d_grid, self.runtime_grid()).at(d).items()}

    # ------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": FORMAT, "design_version": self.design_version,
                               "obs_version": layout.OBS_VERSION, "action_mode": "speed", "dt": self.dt,
                               "params_digest": self.params_digest, "d_limits": list(self.d_limits),
                               "wheel_radius": self.wheel_radius, "wheel_spacing": self.wheel_spacing,
                               "roller_angles": list(self.roller_angles), "xdot_step_lean": self.xdot_step_lean,
                               "imu_delay_steps": self.imu_delay_steps,
                               "state_names": list(STATE_NAMES),
                               "integral_names": list(INTEGRAL_NAMES), "meas_names": list(MEAS_NAMES),
                               "settings": self.settings, "design_s": round(self.design_s, 3),
                               "provenance": self.provenance}
        for k in self._ARRAYS:
            out[k] = np.asarray(getattr(self, k)).tolist()
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), separators=(",", ":")) + "\n")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "LQR gains") -> LqrGains:
        problems = []
        if data.get("format") != FORMAT:
            problems.append(f"format {data.get('format')!r} is not {FORMAT!r}")
        if data.get("design_version") != DESIGN_VERSION:
            problems.append(f"design version {data.get('design_version')} != {DESIGN_VERSION} (python -m "
                            "policies.lqr_design --write regenerates the shipped gains)")
        if data.get("obs_version") != layout.OBS_VERSION:
            problems.append(f"observation version {data.get('obs_version')!r} != {layout.OBS_VERSION!r}")
        for key, names in (("state_names", STATE_NAMES), ("meas_names", MEAS_NAMES)):
            if data.get(key) != list(names):
                problems.append(f"{key} {data.get(key)} != {list(names)}")
        missing = [k for k in cls._ARRAYS if k not in data]
        if missing:
            problems.append(f"missing arrays {missing}")
        if problems:
            raise PolicyMismatchError(f"{source}: " + "; ".join(problems))
        return cls(**{k: np.asarray(data[k], dtype=float) for k in cls._ARRAYS}, dt=float(data["dt"]),
                   params_digest=str(data["params_digest"]), design_version=int(data["design_version"]),
                   d_limits=tuple(data["d_limits"]), wheel_radius=float(data["wheel_radius"]),
                   wheel_spacing=float(data["wheel_spacing"]), roller_angles=tuple(data["roller_angles"]),
                   xdot_step_lean=float(data["xdot_step_lean"]), imu_delay_steps=int(data["imu_delay_steps"]),
                   settings=dict(data.get("settings", {})), design_s=float(data.get("design_s", 0.0)),
                   provenance=dict(data.get("provenance", {})))

    @classmethod
    def load(cls, path: str | Path) -> LqrGains:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"LQR gains not found: {p}")
        return cls.from_dict(json.loads(p.read_text()), source=str(p))


def runtime_matrices(K: np.ndarray, Nz: np.ndarray, Nu: np.ndarray, Ae: np.ndarray, Be: np.ndarray, Ce: np.ndarray,
                     L: np.ndarray) -> dict[str, np.ndarray]:
    """The matrices :meth:`LqrPolicy.act` applies (any leading axes): ``Mx = [I - L Ce, L]`` (the posterior from
    ``[prior; y]``), ``Kz``, ``Kxi`` (the state and integral parts of K), ``Fc = Nu + Kz Nz`` (the command's
    feedforward), ``Ae``, ``Be``."""
    ne = Ae.shape[-1]
    kz, kxi = K[..., :_NZ], K[..., _NZ:]
    mx = np.concatenate([np.broadcast_to(np.eye(ne), L.shape[:-2] + (ne, ne)) - L @ Ce, L], axis=-1)
    return {"Mx": mx, "Kz": kz, "Kxi": kxi, "Fc": Nu + kz @ Nz, "Ae": Ae, "Be": Be}


class _Schedule:
    """Linear interpolation in d of a set of matrices, into one preallocated buffer (two numpy calls per step)."""

    def __init__(self, grid: np.ndarray, mats: dict[str, np.ndarray]) -> None:
        n = len(grid)
        flat = np.concatenate([m.reshape(n, -1) for m in mats.values()], axis=1)
        self._p = flat
        self._dp = np.diff(flat, axis=0)
        self._grid = [float(x) for x in grid]
        self._buf = np.empty(flat.shape[1])
        self.views: dict[str, np.ndarray] = {}
        start = 0
        for name, m in mats.items():
            size = int(np.prod(m.shape[1:]))
            self.views[name] = self._buf[start : start + size].reshape(m.shape[1:])
            start += size

    def at(self, d: float) -> dict[str, np.ndarray]:
        """The matrices at ``d`` (views into the buffer: valid until the next call)."""
        g = self._grid
        j = min(max(bisect.bisect_right(g, d) - 1, 0), len(g) - 2)
        t = min(max((d - g[j]) / (g[j + 1] - g[j]), 0.0), 1.0)
        np.multiply(self._dp[j], t, out=self._buf)
        self._buf += self._p[j]
        return self.views


def check(gains: LqrGains, params: RobotParams, dt: float, *, allow_param_mismatch: bool = False,
          source: str = "LQR gains") -> None:
    """Raise :class:`PolicyMismatchError` when ``gains`` were not designed for ``params`` at period ``dt`` (s)."""
    if abs(gains.dt - float(dt)) > 1e-9:
        raise PolicyMismatchError(f"{source}: designed for a control period of {gains.dt} s, the env's is {dt} s")
    if gains.params_digest != params.digest():
        msg = (f"{source} were designed for robot parameters {gains.params_digest}, this robot is {params.digest()} "
               "(odd_gym.RobotParams.digest)")
        if not allow_param_mismatch:
            raise PolicyMismatchError(msg + "; design them for it (policies.lqr_design.design) or pass "
                                      "allow_param_mismatch=True")
        warnings.warn(msg + " (allowed: allow_param_mismatch=True)", stacklevel=3)


class LqrPolicy:
    """The LQR baseline as a :class:`policies.base.Policy` (action mode "speed"). See the module docstring."""

    action_mode = "speed"
    obs_version = layout.OBS_VERSION
    #: a closed-loop balancer (:data:`policies.base.BALANCER_DOC`): the robot runtime accepts it as the fallback.
    balancer = True

    def __init__(self, gains: LqrGains, params: RobotParams | None = None, *, lean_limit: float = LEAN_LIMIT,
                 allow_param_mismatch: bool = False) -> None:
        """``lean_limit`` (rad): the forward command's reference governor (:meth:`_shape_xdot`) keeps the lean
        a command step asks for below this."""
        if not 0 < lean_limit < 0.6:
            raise ValueError(f"lean_limit must lie in (0, 0.6) rad, got {lean_limit!r}")
        self.lean_limit = float(lean_limit)
        #: m/s: the largest forward command step passed at once (the linear loop leans gains.xdot_step_lean per m/s).
        self.max_step = self.lean_limit / gains.xdot_step_lean
        #: m/s^2: the slope of the rest of a larger step.
        self.max_accel = 9.81 * math.tan(self.lean_limit)
        if params is not None:
            check(gains, params, gains.dt, allow_param_mismatch=allow_param_mismatch)
        self.gains = gains
        self.dt = float(gains.dt)
        self._alpha = np.asarray(gains.roller_angles, dtype=float)
        self._d_lo = gains.d_limits[0] + D_REF_MARGIN
        self._d_hi = gains.d_limits[1] - D_REF_MARGIN
        self._delay = gains.imu_delay_steps
        self._sched = _Schedule(gains.d_grid, gains.runtime_grid())
        self._v = np.empty(gains.n_estimator + len(MEAS_NAMES))  # [prior; y]
        self.reset()

    def reset(self) -> None:
        """Forget the estimate, the integrals and the spacing reference (the next call starts from its measurement)."""
        self._x: np.ndarray | None = None
        self._xi = np.zeros(4)  # the three velocity integrals and d_ref - d
        self._d_ref = 0.0
        self._xdot_ref = 0.0
        self._step_budget = 0.0

    def _initial_estimate(self, y: np.ndarray, d: float) -> np.ndarray:
        """The estimator's first prior: the IMU as measured, velocities from the wheel speeds, the wheel states as
        measured, the speed loops' integrators and the wind-up at 0 (as after a reset or at arming)."""
        g = self.gains
        x = np.zeros(g.n_estimator)
        x[_IMU] = y[:5]
        d = min(max(d, g.d_limits[0]), g.d_limits[1])  # the kinematics only hold on the slides
        x[_VEL] = body_velocity(y[5:9] + y[3], d, g.wheel_radius, g.wheel_spacing, self._alpha)
        x[_IMU[-1]] = y[4]  # the gyro's yaw rate rather than the wheels'
        x[_IDX["w1"] : _IDX["w4"] + 1] = y[5:9]
        for k in range(self._delay):
            x[_NZ + 5 * k : _NZ + 5 * (k + 1)] = y[:5]
        return x

    def _shape_xdot(self, xdot_cmd: float) -> float:
        """The forward speed reference (m/s) for the commanded one: a step of up to :attr:`max_step` passes at once,
        the rest follows at :attr:`max_accel` (a budget of step that refills at max_accel). Small steps are tracked
        as the LQR would; a large one does not lean the robot past :attr:`lean_limit`."""
        allowed = self._step_budget + self.max_accel * self.dt
        move = min(max(xdot_cmd - self._xdot_ref, -allowed), allowed)
        self._xdot_ref += move
        self._step_budget = min(self.max_step, allowed - abs(move))
        return self._xdot_ref

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Normalised wheel-speed targets for one observation (see the module docstring)."""
        o = np.asarray(observation, dtype=float)
        if o.shape != (layout.OBS_SIZE,):
            raise ValueError(f"observation must have shape ({layout.OBS_SIZE},), got {o.shape}")
        if not np.isfinite(o).all():  # a NaN would poison the estimate until reset(): refuse it, keep the state
            raise ValueError(f"observation contains NaN or inf: {o.tolist()}")
        d = float(o[_SPACING])
        m = self._sched.at(d)
        ne = self.gains.n_estimator
        v = self._v
        v[ne : ne + 2] = o[_TILT]
        v[ne + 2 : ne + 5] = o[_GYRO]
        v[ne + 5 :] = o[_WHEEL]
        if self._x is None:
            self._x = self._initial_estimate(v[ne:], d)
            self._d_ref = min(max(d, self._d_lo), self._d_hi)
            self._xdot_ref = float(self._x[_VEL[0]])
            self._step_budget = self.max_step
        v[:ne] = self._x
        x = m["Mx"] @ v
        z = x[:_NZ]
        cmd = o[_CMD].copy()
        cmd[0] = self._shape_xdot(float(cmd[0]))
        c3 = float(cmd[3])
        if (c3 > 0.0 and self._d_ref >= self._d_hi) or (c3 < 0.0 and self._d_ref <= self._d_lo):
            cmd[3] = c3 = 0.0
        xi = self._xi
        xi[3] = self._d_ref - d
        u = m["Fc"] @ cmd - m["Kz"] @ z - m["Kxi"] @ xi
        a = u * (1.0 / layout.WHEEL_SPEED_SCALE)
        if float(np.max(np.abs(a))) <= 1.0:  # anti-windup: integrate only while no target is clipped
            np.clip(xi[:3] + self.dt * (cmd[:3] - z[_VEL[:3]]), -INTEGRAL_LIMITS, INTEGRAL_LIMITS, out=xi[:3])
        else:
            a = np.clip(a, -1.0, 1.0)
        self._d_ref = min(max(self._d_ref + self.dt * c3, self._d_lo), self._d_hi)
        self._x = m["Ae"] @ x + m["Be"] @ (a * layout.WHEEL_SPEED_SCALE)
        return a

    def batch(self, n: int) -> LqrBatch:
        """The same LQR (gains, limits) for ``n`` robots at once (:class:`LqrBatch`): row ``i`` computes what this
        policy fed robot ``i``'s observations would, to the last bit. The batched episode runner
        (:func:`odd_gym.tasks.episode.run_batched`) uses it."""
        return LqrBatch(self, n)


class LqrBatch:
    """:class:`LqrPolicy` for ``n`` robots: :meth:`act_batch` is :meth:`LqrPolicy.act` row by row, in stacked numpy
    (the matrices interpolated per row, the products as stacked ``matmul``: each row's product is the one-robot
    product's, bit for bit; tests/test_lqr.py). :meth:`reset` forgets chosen rows."""

    def __init__(self, policy: LqrPolicy, n: int) -> None:
        if n < 1:
            raise ValueError(f"an LQR batch needs n >= 1 robots, got {n}")
        self._one = policy  # its gains, limits and initial estimate; its own state is not touched
        self.n = int(n)
        self.dt = policy.dt
        g = policy.gains
        grid = g.runtime_grid()
        self._grid = np.asarray(g.d_grid, dtype=float)
        self._p = {k: np.ascontiguousarray(v) for k, v in grid.items()}
        self._dp = {k: np.diff(v, axis=0) for k, v in grid.items()}
        ne = g.n_estimator
        self._ne = ne
        self._x = np.zeros((self.n, ne))
        self._fresh = np.ones(self.n, dtype=np.bool_)
        self._xi = np.zeros((self.n, 4))
        self._d_ref = np.zeros(self.n)
        self._xdot_ref = np.zeros(self.n)
        self._step_budget = np.zeros(self.n)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget the state of ``rows`` (all when None), as :meth:`LqrPolicy.reset` does for one robot."""
        r = slice(None) if rows is None else np.asarray(rows, dtype=np.int64)
        self._fresh[r] = True
        self._x[r] = 0.0
        self._xi[r] = 0.0
        self._d_ref[r] = 0.0
        self._xdot_ref[r] = 0.0
        self._step_budget[r] = 0.0

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """Normalised wheel-speed targets (n, 4) for the observations (n, OBS_SIZE) of the ``n`` robots."""
        o = np.asarray(observations, dtype=float)
        if o.shape != (self.n, layout.OBS_SIZE):
            raise ValueError(f"observations must have shape ({self.n}, {layout.OBS_SIZE}), got {o.shape}")
        return self.act_rows(o, np.arange(self.n))

    def act_rows(self, observations: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """:meth:`act_batch` for the robots ``rows`` only (their targets, (len(rows), 4)); the other rows' states
        are not touched (the batched runner asks only for the rows this policy drives)."""
        one = self._one
        obs = np.asarray(observations, dtype=float)
        if obs.ndim != 2 or obs.shape[0] != self.n or obs.shape[1] != layout.OBS_SIZE:
            raise ValueError(f"observations must have shape ({self.n}, {layout.OBS_SIZE}), got {obs.shape}")
        rows = np.asarray(rows, dtype=np.int64)
        o = obs[rows]
        if not np.isfinite(o).all():
            bad = rows[~np.isfinite(o).all(axis=1)].tolist()
            raise ValueError(f"observations of rows {bad} contain NaN or inf")
        ne = self._ne
        k = len(rows)
        d = o[:, _SPACING].copy()
        g = self._grid
        j = np.clip(np.searchsorted(g, d, side="right") - 1, 0, len(g) - 2)
        t = np.minimum(np.maximum((d - g[j]) / (g[j + 1] - g[j]), 0.0), 1.0)
        m = {key: self._dp[key][j] * t.reshape(-1, *([1] * (v.ndim - 1))) + self._p[key][j]
             for key, v in self._p.items()}
        v = np.empty((k, ne + len(MEAS_NAMES)))
        v[:, ne : ne + 2] = o[:, _TILT]
        v[:, ne + 2 : ne + 5] = o[:, _GYRO]
        v[:, ne + 5 :] = o[:, _WHEEL]
        x_prior = self._x[rows]
        d_ref = self._d_ref[rows]
        xdot_ref = self._xdot_ref[rows]
        budget = self._step_budget[rows]
        fresh = self._fresh[rows]
        for i in np.flatnonzero(fresh).tolist():
            x_prior[i] = one._initial_estimate(v[i, ne:], float(d[i]))
            d_ref[i] = min(max(float(d[i]), one._d_lo), one._d_hi)
            xdot_ref[i] = float(x_prior[i, _VEL[0]])
            budget[i] = one.max_step
        v[:, :ne] = x_prior
        x = np.matmul(m["Mx"], v[:, :, None])[:, :, 0]
        z = x[:, :_NZ]
        cmd = o[:, _CMD].copy()
        # the forward reference governor (LqrPolicy._shape_xdot), per row
        allowed = budget + one.max_accel * one.dt
        move = np.minimum(np.maximum(cmd[:, 0] - xdot_ref, -allowed), allowed)
        xdot_ref = xdot_ref + move
        budget = np.minimum(one.max_step, allowed - np.abs(move))
        cmd[:, 0] = xdot_ref
        c3 = cmd[:, 3]
        c3[((c3 > 0.0) & (d_ref >= one._d_hi)) | ((c3 < 0.0) & (d_ref <= one._d_lo))] = 0.0
        xi = self._xi[rows]
        xi[:, 3] = d_ref - d
        u = (np.matmul(m["Fc"], cmd[:, :, None]) - np.matmul(m["Kz"], z[:, :, None])
             - np.matmul(m["Kxi"], xi[:, :, None]))[:, :, 0]
        a = u * (1.0 / layout.WHEEL_SPEED_SCALE)
        free = np.max(np.abs(a), axis=1) <= 1.0  # anti-windup: integrate only while no target is clipped
        if free.any():
            xi[free, :3] = np.clip(xi[free, :3] + one.dt * (cmd[free, :3] - z[free][:, _VEL[:3]]),
                                   -INTEGRAL_LIMITS, INTEGRAL_LIMITS)
        a = np.clip(a, -1.0, 1.0)  # a no-op on the free rows
        self._xi[rows] = xi
        self._d_ref[rows] = np.minimum(np.maximum(d_ref + one.dt * c3, one._d_lo), one._d_hi)
        self._xdot_ref[rows] = xdot_ref
        self._step_budget[rows] = budget
        self._fresh[rows] = False
        self._x[rows] = (np.matmul(m["Ae"], x[:, :, None])
                         + np.matmul(m["Be"], (a * layout.WHEEL_SPEED_SCALE)[:, :, None]))[:, :, 0]
        return a


def load(params: RobotParams, dt: float, path: str | Path = SHIPPED_PATH, *,
         allow_param_mismatch: bool = False) -> LqrPolicy:
    """The policy from a gains file, checked against ``params`` and ``dt``."""
    gains = LqrGains.load(path)
    check(gains, params, dt, allow_param_mismatch=allow_param_mismatch, source=str(path))
    return LqrPolicy(gains)


def make(params: RobotParams, dt: float) -> LqrPolicy:
    """The shipped gains when they were made for ``params`` at ``dt``; otherwise a fresh design (needs MuJoCo)."""
    if SHIPPED_PATH.is_file():
        gains = LqrGains.load(SHIPPED_PATH)
        if gains.params_digest == params.digest() and abs(gains.dt - dt) < 1e-9:
            return LqrPolicy(gains, params)
    try:
        from policies import lqr_design  # noqa: PLC0415 (MuJoCo and SciPy: only when no shipped gains fit)
    except ImportError as exc:
        raise PolicyMismatchError(f"no LQR gains for robot {params.digest()} at dt {dt} s, and the design needs "
                                  f"MuJoCo and SciPy ({exc}); design them off the robot and load the file") from exc
    return LqrPolicy(lqr_design.cached_design(params, float(dt)), params)
