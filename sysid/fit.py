"""The fit: RobotParams fields (and IMU biases) that make the replayed logs match the measured ones.

Two stages, each a nonlinear least-squares problem solved with SciPy's trust-region reflective method
(``scipy.optimize.least_squares``, bounds, ``x_scale``) on a forward-difference Jacobian computed as one batched
replay of k + 1 candidate robots (:mod:`sysid.replay`):

1. **motor** from the ``wheels_off`` log: ``torque_constant``, ``motor_coulomb_friction``,
   ``motor_viscous_friction``. Residual: replayed minus logged wheel speeds at every policy step (the ESC feedback
   two cycles behind the current that drives it), over :data:`SCALES` ``wheel``.
2. **ground** from the balancing runs (``stand``, ``d_ramps``, ``d_moves``, ``x_moves``, ``y_moves``, ``yaw_moves``),
   with the motor of stage 1: per-wheel radius offsets, roller angles, slide Coulomb friction, stiction, viscous
   friction and asymmetry, centering backlash, payload CoM height, the IMU's pitch and roll offsets and its yaw-rate
   bias (the roll- and pitch-rate biases are the logs' mean rates). Residual: replayed minus logged wheel speeds,
   spacing, tilt, gyro rates and currents, each low-passed over
   :data:`LOWPASS_S` (the closed-loop replay follows the log's slow motion; the sensor noise and the noise-driven
   jitter of the real run are not in it) and sampled every :data:`STRIDE` policy steps, over its :data:`SCALES`.

The uncertainty of each fitted value is the usual Gauss-Newton one: ``s^2 (J^T J)^-1`` at the optimum with
``s^2`` the residual variance (as ``mujoco.sysid.calculate_intervals`` computes it); a field whose interval is wide
is not identifiable from the runs given (the report says so).

Why not ``mujoco.sysid``: it rolls out MjModel controls open loop (``mujoco.rollout``) from given initial states.
Here the inputs pass through the C620/M3508 model and the speed loop first, and the balancing runs must be replayed
in closed loop (open loop, any model error topples the robot within a second). Its parameter bookkeeping and
reports do not carry over; its interval formula does (above).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from odd_gym import layout
from odd_gym.params import RobotParams
from sysid.logs import RunLog
from sysid.replay import ImuBias, replay_ground, replay_wheels_off

#: Scale (the low-passed noise of the default sensor models, measured on round trips) that each residual is
#: divided by.
SCALES = {"wheel": 0.03, "spacing": 3e-5, "tilt": 1e-3, "gyro": 3e-3, "current": 0.1, "wheel_off": 0.05}
#: s: boxcar low-pass of the ground residuals.
LOWPASS_S = 0.1
#: policy steps between ground residual samples.
STRIDE = 10
#: cycles between a current and the ESC speed feedback it shows up in (runtime + bus timing; docs/deploy.md).
WHEELS_OFF_LAG = 2


@dataclass(frozen=True)
class FitParam:
    """One fitted quantity: a RobotParams field (``name``, with ``[i]`` for a tuple element) or an IMU bias
    (``imu.pitch``, ``imu.roll``, ``imu.gyro_z``). ``step`` is the forward-difference step, ``scale`` its typical
    size (``x_scale``), ``lo``/``hi`` the bounds."""

    name: str
    unit: str
    step: float
    scale: float
    lo: float
    hi: float


MOTOR_PARAMS = (
    FitParam("torque_constant", "N m/A", 3e-3, 0.03, 0.1, 0.6),
    FitParam("motor_coulomb_friction", "N m", 2e-3, 0.02, 0.0, 1.0),
    FitParam("motor_viscous_friction", "N m s/rad", 5e-5, 5e-4, 0.0, 0.05),
)
#: The closed-loop replay is only piecewise smooth in the parameters (integer-rpm speed feedback, slides sticking and
#: slipping): a change of 1e-12 m in one wheel's radius moves the residual by |dr|^2 = 3-6 where 3e-4 m moves it by
#: ~400 (x_moves, d_ramps; a noiseless replay is worse: 24). Forward-difference steps of each quantity's typical size
#: keep that floor below ~10 % of a derivative (secant-like steps for the Gauss-Newton model).
GROUND_PARAMS = (
    *(FitParam(f"wheel_radius_offsets[{i}]", "m", 3e-4, 3e-4, -5e-3, 5e-3) for i in range(4)),
    *(FitParam(f"roller_angles[{i}]", "rad", 0.01, 0.01, -1.5, 1.5) for i in range(4)),
    FitParam("slide_friction", "N", 0.3, 0.5, 0.0, 20.0),
    FitParam("slide_stiction", "N", 0.5, 0.5, 0.0, 10.0),
    FitParam("slide_damping", "N s/m", 0.5, 1.0, 0.0, 50.0),
    FitParam("slide_asymmetry", "-", 0.1, 0.1, -0.9, 0.9),
    FitParam("centering_backlash", "m", 4e-4, 5e-4, 0.0, 5e-3),
    FitParam("payload_com_height", "m", 0.01, 0.02, 0.1, 0.8),
    FitParam("imu.pitch", "rad", 2e-3, 3e-3, -0.1, 0.1),
    FitParam("imu.roll", "rad", 2e-3, 3e-3, -0.1, 0.1),
    FitParam("imu.gyro_z", "rad/s", 2e-3, 3e-3, -0.1, 0.1),
)


def get_value(params: RobotParams, bias: ImuBias, name: str) -> float:
    """The current value of fitted quantity ``name``."""
    if name.startswith("imu."):
        key = name[4:]
        return float(bias.gyro[2]) if key == "gyro_z" else float(getattr(bias, key))
    if "[" in name:
        base, i = name[:-1].split("[")
        return float(getattr(params, base)[int(i)])
    return float(getattr(params, name))


def set_values(params: RobotParams, bias: ImuBias, names: Sequence[str], values: Sequence[float]
               ) -> tuple[RobotParams, ImuBias]:
    """``params`` and ``bias`` with the quantities ``names`` set to ``values``."""
    ch: dict = {}
    b = {"pitch": bias.pitch, "roll": bias.roll, "gyro": list(bias.gyro)}
    for name, v in zip(names, values, strict=True):
        v = float(v)
        if name.startswith("imu."):
            key = name[4:]
            if key == "gyro_z":
                b["gyro"][2] = v
            else:
                b[key] = v
        elif "[" in name:
            base, i = name[:-1].split("[")
            cur = list(ch.get(base, getattr(params, base)))
            cur[int(i)] = v
            ch[base] = tuple(cur)
        else:
            ch[name] = v
    return params.replace(**ch), ImuBias(b["pitch"], b["roll"], tuple(b["gyro"]))  # type: ignore[arg-type]


def _lowpass(x: np.ndarray, n: int) -> np.ndarray:
    """Boxcar mean over ``n`` samples along axis -2 (time), same length (edges use the samples there are)."""
    if n <= 1:
        return x
    c = np.cumsum(np.concatenate([np.zeros_like(x[..., :1, :]), x], axis=-2), axis=-2)
    t = x.shape[-2]
    hi = np.minimum(np.arange(t) + n // 2 + 1, t)
    lo = np.maximum(np.arange(t) - (n - 1) // 2, 0)
    return (c[..., hi, :] - c[..., lo, :]) / (hi - lo)[:, None]


#: Wheel patterns of the four body motions for mirror-symmetric +-45 deg rollers (rows: forward, sideways, turning,
#: spacing; wheels 1..4). Wheel speeds and currents are compared in these modes: the balancing's common mode is
#: noisy, the spacing mode carries the slide friction; each mode gets its own weight (:func:`channel_scales`).
MODES = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 1.0, -1.0], [-1.0, -1.0, 1.0, 1.0], [1.0, -1.0, -1.0, 1.0]]) / 4.0


def ground_signals(obs: np.ndarray, current: np.ndarray) -> dict[str, np.ndarray]:
    """The compared signals (time on axis -2) from observations ``(..., m, OBS_SIZE)`` and currents ``(..., m, 4)``:
    wheel speeds and currents in :data:`MODES`, spacing, tilt, gyro rates."""
    S = layout.OBS_SLICES
    return {"wheel": obs[..., S["wheel_speed"]] @ MODES.T, "spacing": obs[..., S["spacing"]],
            "tilt": obs[..., S["tilt"]], "gyro": obs[..., S["gyro"]], "current": current @ MODES.T}


def ground_residual(sim: dict[str, np.ndarray], meas: dict[str, np.ndarray], dt: float,
                    scales: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Stacked, low-passed residuals of each candidate over their channel scales: ``(N, n_res)``. ``scales``: per
    signal an array over its channels (default: :data:`SCALES`)."""
    n = max(1, int(round(LOWPASS_S / dt)))
    parts = []
    for key, s in sim.items():
        sc = SCALES[key] if scales is None else scales[key]
        diff = _lowpass(s - meas[key][None], n)[:, ::STRIDE] / sc
        parts.append(diff.reshape(diff.shape[0], -1))
    return np.concatenate(parts, axis=1)


def channel_scales(sim: dict[str, np.ndarray], meas: dict[str, np.ndarray], dt: float) -> dict[str, np.ndarray]:
    """Per channel: the RMS of the low-passed residual of candidate 0 (floored at 5 % of :data:`SCALES`): weights that
    give every channel unit variance at a first fit (the second pass of :func:`fit_ground` uses them)."""
    n = max(1, int(round(LOWPASS_S / dt)))
    out = {}
    for key, s in sim.items():
        rms = np.sqrt(np.mean(_lowpass(s[0] - meas[key], n) ** 2, axis=0))
        out[key] = np.maximum(rms, 0.05 * SCALES[key])
    return out


def wheels_off_residual(sim_c: np.ndarray, log: RunLog) -> np.ndarray:
    """``(N, n_res)``: replayed (per cycle, ``(N, n, 4)``) minus logged wheel speeds at the policy steps."""
    meas = log.field("wheel_speed")
    idx = np.arange(len(meas)) * log.policy_every - WHEELS_OFF_LAG
    ok = idx >= 0
    diff = (sim_c[:, idx[ok]] - meas[ok][None]) / SCALES["wheel_off"]
    return diff.reshape(diff.shape[0], -1)


@dataclass
class StageResult:
    """One stage's outcome: fitted values, their 1-sigma uncertainties, the cost before and after."""

    names: list[str]
    units: list[str]
    start: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    cost0: float
    cost: float
    nres: int
    evals: int
    wall_s: float
    message: str
    jac: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))


class Problem:
    """Residuals of candidate values of ``specs`` for a set of logs, with a batched forward-difference Jacobian."""

    def __init__(self, specs: Sequence[FitParam], residuals: Callable[[list[RobotParams], list[ImuBias]], np.ndarray],
                 params: RobotParams, bias: ImuBias) -> None:
        self.specs = list(specs)
        self.names = [s.name for s in self.specs]
        self.residuals = residuals
        self.params, self.bias = params, bias
        self.evals = 0
        self._cache: dict[bytes, np.ndarray] = {}
        self.correlation = 1.0
        """factor on the 1-sigma: sqrt(samples per independent sample) where the residual samples are correlated."""

    def candidates(self, xs: Sequence[np.ndarray]) -> tuple[list[RobotParams], list[ImuBias]]:
        ps, bs = [], []
        for x in xs:
            p, b = set_values(self.params, self.bias, self.names, x)
            ps.append(p)
            bs.append(b)
        return ps, bs

    def fun(self, x: np.ndarray) -> np.ndarray:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in self._cache:
            ps, bs = self.candidates([x])
            self._cache = {key: self.residuals(ps, bs)[0]}
            self.evals += 1
        return self._cache[key]

    def jac(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        xs = [x]
        steps = []
        for i, s in enumerate(self.specs):
            h = s.step if x[i] + s.step <= s.hi else -s.step
            xi = x.copy()
            xi[i] += h
            xs.append(xi)
            steps.append(h)
        ps, bs = self.candidates(xs)
        r = self.residuals(ps, bs)
        self.evals += 1
        self._cache = {x.tobytes(): r[0]}
        return ((r[1:] - r[0]) / np.asarray(steps)[:, None]).T


def solve(problem: Problem, max_nfev: int = 12, verbose: int = 0) -> StageResult:
    """Least squares from the problem's current values (scipy ``least_squares``, 'trf', bounds)."""
    t0 = time.perf_counter()
    x0 = np.array([get_value(problem.params, problem.bias, n) for n in problem.names])
    lo = np.array([s.lo for s in problem.specs])
    hi = np.array([s.hi for s in problem.specs])
    x0 = np.clip(x0, lo, hi)
    r0 = problem.fun(x0)
    # solved in scaled variables z = (x - x0) / scale, so that the step tolerance means the same for a radius offset
    # of 1e-4 m as for a friction of 3 N (SciPy's xtol is relative to |x| as a whole)
    sc = np.array([s.scale for s in problem.specs])

    def fun_z(z: np.ndarray) -> np.ndarray:
        return problem.fun(x0 + sc * z)

    def jac_z(z: np.ndarray) -> np.ndarray:
        return problem.jac(x0 + sc * z) * sc

    res = least_squares(fun_z, np.zeros_like(x0), jac=jac_z, bounds=((lo - x0) / sc, (hi - x0) / sc),
                        method="trf", max_nfev=max_nfev, verbose=verbose, xtol=1e-6, ftol=1e-6)
    x = x0 + sc * res.x
    jac = problem.jac(x)
    r = problem.fun(x)
    sigma = interval(r, jac) * problem.correlation
    return StageResult(problem.names, [s.unit for s in problem.specs], x0, x, sigma, float(r0 @ r0),
                       float(r @ r), r.size, problem.evals, time.perf_counter() - t0, str(res.message), jac)


def interval(r: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """1-sigma of each parameter: sqrt(diag(s^2 (J^T J)^-1)), s^2 = r.r / (n - p); inf where J^T J is singular
    along it (pseudo-inverse over eigenvalues above 1e-12 of the largest)."""
    n, p = jac.shape
    s2 = float(r @ r) / max(1, n - p)
    h = jac.T @ jac
    w, v = np.linalg.eigh(h)
    keep = w > 1e-12 * max(w.max(), 1e-300)
    inv = (v[:, keep] / w[keep]) @ v[:, keep].T
    d = np.diag(inv).copy()
    d[np.any(np.abs(v[:, ~keep]) > 1e-6, axis=1)] = math.inf
    return np.sqrt(s2 * d)


# ------------------------------------------------------------------------------------------------------------------
def fit_motor(log: RunLog, params: RobotParams, specs: Sequence[FitParam] = MOTOR_PARAMS,
              contact: str = "virtual", max_nfev: int = 10) -> tuple[RobotParams, StageResult]:
    """Stage 1 (module docstring): the motor from a ``wheels_off`` log."""

    def residuals(ps: list[RobotParams], bs: list[ImuBias]) -> np.ndarray:
        return wheels_off_residual(replay_wheels_off(ps, log, contact), log)

    prob = Problem(specs, residuals, params, ImuBias())
    res = solve(prob, max_nfev)
    p, _ = set_values(params, ImuBias(), res.names, res.value)
    return p, res


def gyro_xy_bias(logs: Sequence[RunLog]) -> tuple[float, float]:
    """rad/s: the roll- and pitch-rate biases as the mean logged rates over balancing runs (a balancing robot neither
    rolls nor pitches on average; the PID does not null these rates, so the mean reading is the bias)."""
    g = np.concatenate([lg.field("gyro") for lg in logs])
    return float(g[:, 0].mean()), float(g[:, 1].mean())


def fit_ground(logs: Sequence[RunLog], params: RobotParams, bias: ImuBias | None = None,
               specs: Sequence[FitParam] = GROUND_PARAMS, contact: str = "virtual",
               max_nfev: int = 10, passes: int = 2) -> tuple[RobotParams, ImuBias, StageResult]:
    """Stage 2 (module docstring): geometry, slides, centering, CoM height and IMU biases from balancing logs. The
    roll- and pitch-rate biases are set first from the logs' mean rates (:func:`gyro_xy_bias`). ``passes`` 2: a
    second fit from the first's result with every channel weighted by its own residual there
    (:func:`channel_scales`)."""
    gx, gy = gyro_xy_bias(logs)
    bias = bias if bias is not None else ImuBias()
    bias = ImuBias(bias.pitch, bias.roll, (gx, gy, bias.gyro[2]))
    meas = [ground_signals(lg.obs, lg.i_cmd_c[lg.policy_every - 1::lg.policy_every]) for lg in logs]
    weights: list[dict[str, np.ndarray] | None] = [None] * len(logs)

    def residuals(ps: list[RobotParams], bs: list[ImuBias]) -> np.ndarray:
        parts = []
        for i, (lg, me) in enumerate(zip(logs, meas, strict=True)):
            rep = replay_ground(ps, bs, lg, contact)
            sim = ground_signals(rep.obs, rep.current)
            if weights[i] == "measure":
                weights[i] = channel_scales(sim, me, lg.dt)
            parts.append(ground_residual(sim, me, lg.dt, weights[i]))
        return np.concatenate(parts, axis=1)

    res = None
    corr = math.sqrt(max(1.0, LOWPASS_S / (STRIDE * min(lg.dt for lg in logs))))
    for _ in range(passes):
        prob = Problem(specs, residuals, params, bias)
        prob.correlation = corr  # samples STRIDE steps apart share a low-pass window of LOWPASS_S
        r = solve(prob, max_nfev)
        if res is not None:  # the second pass starts where the first ended
            r.message = (f"pass 1: cost {res.cost0:.4g} -> {res.cost:.4g} ({res.message}); pass 2, every channel "
                         f"weighted by its pass-1 residual: {r.message}")
            r.start = res.start
            r.evals = prob.evals + res.evals
            r.wall_s += res.wall_s
        res = r
        params, bias = set_values(params, bias, res.names, res.value)
        weights[:] = ["measure"] * len(logs)  # type: ignore[list-item]
        prob.residuals(*prob.candidates([res.value]))  # sets every log's channel scales at the first pass's fit
    assert res is not None
    return params, bias, res
