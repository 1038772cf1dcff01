"""Network output -> normalised wheel command: the one definition that training, export and loading share.

A learned policy is a network ``u = net(obs)`` (``u`` in [-1, 1]^n) followed by an :class:`ActionMap` that turns
``u`` into the normalised ODD-v0 action (wheel-speed targets x ``odd_gym.layout.WHEEL_SPEED_SCALE``, shape (4,)):

* direct (``base: None``, ``residual_scale`` 0): ``a = u``;
* residual (``base: None``, ``residual_scale`` s > 0): ``a = clip(a_prev + s u, -1, 1)``, a *change* of the target,
  ``a_prev`` read from the observation (``layout.OBS_SLICES["prev_action"]``);
* PID base, ``correction: full`` (4 outputs) or ``forward`` (1 output, the same on all four wheels):
  ``a = clip(pid(obs) + s u, -1, 1)`` with the tuned cascade PID (:class:`policies.pid.CascadePid`);
* PID base, ``correction: loops`` (3 outputs): ``pid(obs, correction=loop_scale * u)``, the outputs added inside the
  PID's loops ([rad, m/s, m/s], :data:`policies.pid.CORRECTION_NAMES`) through a washout of ``washout_s`` s;
* ``base: ik`` (4 outputs, no PID): the command's inverse kinematics as feedforward with an integrated forward speed.
  The network outputs a forward acceleration and corrections of the other three body rates, ``c = ik_scale u +
  ik_cubic u^3`` ([m/s^2, m/s, rad/s, m/s]); the map keeps the commanded forward speed ``v`` (m/s, ``v += c_0 dt``,
  limited to +-``v_max``) and mixes ``[v, ydot_cmd + c_1, phidot_cmd + c_2, ddot_cmd + c_3]`` into wheel
  rates with :func:`odd_gym.kinematics.wheel_rates` at the measured spacing, relative to the pitching body (minus
  the gyro's pitch rate, as the encoders see them): a balancing robot on speed-servoed wheels leans by
  accelerating, so the network sets the acceleration and the map integrates it (a stateless network cannot hold
  a forward speed of its own).

Extra network inputs (``inputs``, for maps without a PID base): besides the observation the network may see a few
values the map keeps from the observations it has seen (the robot runtime feeds one observation per cycle, so they
live inside the runtime policy and the metadata names them, :data:`INPUT_NAMES`): ``v_cmd`` (m/s, the ``ik`` map's
forward speed before this period's update), ``x_int`` (m, the integral of the forward-speed error
``xdot_cmd - r (mean wheel rate + pitch rate)``, limited to +-:data:`X_INT_MAX`), ``yaw_int`` (rad, the integral of
``phidot_cmd - gyro_z``, +-:data:`YAW_INT_MAX`) and ``d_err`` (m, the integrated spacing reference
``d_ref = d_0 + int ddot_cmd``, kept :data:`policies.pid.D_REF_MARGIN` inside the slides' range, minus the measured
d). They are the integrals a tracking controller needs and a stateless network cannot form.

The training env (:mod:`train.vec_train`, :class:`BatchMap`: all robots at once) applies it after SB3's action,
``train/export.py`` writes the network alone into the ONNX graph and :meth:`ActionMapSpec.to_metadata` beside it,
and :mod:`policies.learned` rebuilds the same map from the metadata (:meth:`ActionMapSpec.from_metadata`).
:class:`NetworkPolicy` holds each decision for ``decimation`` control periods (the map, and a PID base, still act
every period), for the loader and for training-time evaluation alike. Pure numpy, and the PID base's kernels
(:mod:`policies.pid`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym import layout, loader
from odd_gym.errors import ConfigError, PolicyMismatchError
from odd_gym.kinematics import wheel_rates
from odd_gym.params import RobotParams
from policies.pid import (
    CORRECTION_NAMES,
    CORRECTION_WASHOUT_S,
    D_REF_MARGIN,
    PITCH_REF_MAX,
    TUNED_GAINS_PATH,
    YAW_ERR_MAX,
    CascadePid,
)

BASES = (None, "pid", "ik")
CORRECTIONS = ("full", "forward", "loops")
#: default scales of the ``loops`` correction's outputs: rad of pitch reference, m/s of ydot_B, m/s of ddot.
LOOP_SCALE = (0.15, 0.3, 0.3)
PREV = layout.OBS_SLICES["prev_action"]
#: default scales of the ``ik`` map's outputs: m/s^2 of forward acceleration, m/s of ydot_B, rad/s of phidot_B, m/s
#: of ddot.
IK_SCALE = (40.0, 0.3, 1.0, 0.6)
#: The extra network inputs a map without a PID base keeps (see the module docstring), in their canonical order.
INPUT_NAMES = ("v_cmd", "x_int", "yaw_int", "d_err")
#: m: limit of the ``x_int`` input (integral of the forward-speed error).
X_INT_MAX = 1.0
#: rad: limit of the ``yaw_int`` input (integral of the yaw-rate error; the PID's limit).
YAW_INT_MAX = YAW_ERR_MAX
_S = layout.OBS_SLICES
#: -: the largest ``residual_scale``: the width of the normalised action range [-1, 1] (a correction, or one step of
#: the residual parameterisation, larger than the whole range only saturates the wheels: bang-bang).
RESIDUAL_SCALE_MAX = 2.0


def _finite(name: str, values: tuple[float, ...] | float) -> None:
    vals = values if isinstance(values, tuple) else (values,)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
        raise ValueError(f"{name} must be finite, got {values!r}")


def wheel_rate_per_unit(params: RobotParams) -> np.ndarray:
    """rad/s at the wheel per unit of each body rate [xdot_B m/s, ydot_B m/s, phidot_B rad/s, ddot m/s]: the largest
    |wheel rate| :func:`odd_gym.kinematics.wheel_rates` mixes from it over the spacing range [d_min, d_max]."""
    d = np.array([params.d_min, params.d_max], dtype=np.float64)
    out = np.zeros(4)
    for k in range(4):
        body = np.zeros((2, 4))
        body[:, k] = 1.0
        w = wheel_rates(body, d, float(params.wheel_radius), float(params.wheel_spacing),
                        np.asarray(params.roller_angles, dtype=np.float64))
        out[k] = float(np.abs(w).max())
    return out


def pid_gains_sha256(path: str | Path = TUNED_GAINS_PATH) -> str:
    """SHA-256 of the PID gains file a ``base: pid`` map is built on (recorded in, and checked against, metadata)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class ActionMapSpec:
    """What the map does (see the module docstring); the ``env.action`` section of a training config."""

    base: str | None = None
    """None (the network alone) or ``"pid"`` (a correction of the tuned cascade PID)."""
    correction: str = "full"
    """with a PID base: ``full`` (4 outputs), ``forward`` (1, common mode) or ``loops`` (3, inside the PID)."""
    residual_scale: float = 0.0
    """normalised wheel speed per unit of output: the correction range (PID base, full/forward) or, without a
    base and > 0, the step of the residual parameterisation; 0 without a base: direct targets."""
    loop_scale: tuple[float, ...] = LOOP_SCALE
    """``loops``: [rad, m/s, m/s] that an output of +-1 adds to the pitch reference, ydot_B and ddot."""
    washout_s: float = CORRECTION_WASHOUT_S
    """s: ``loops``: time constant of the high-pass on the correction (it holds no steady offset)."""
    ik_scale: tuple[float, ...] = IK_SCALE
    """``ik``: [m/s^2, m/s, rad/s, m/s] that an output of +-1 means: forward acceleration, then corrections of the
    commanded ydot_B, phidot_B and ddot."""
    ik_cubic: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    """``ik``: cubic terms: an output u means ``ik_scale * u + ik_cubic * u^3`` (fine resolution near zero, a wide
    range at the ends: e.g. the spacing rate of a reflex against a lateral push, m/s, next to the mm/s of tracking)."""
    v_max: float = 2.0
    """m/s: ``ik``: limit of the integrated forward speed (2.0: the PID's balance-loop output limit)."""
    inputs: tuple[str, ...] = ()
    """extra network inputs after the observation (:data:`INPUT_NAMES`; not with a PID base)."""

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {self.base!r}")
        if self.correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {CORRECTIONS}, got {self.correction!r}")
        if self.correction != "full" and self.base != "pid":
            raise ValueError(f"correction {self.correction!r} needs base: pid")
        _finite("residual_scale", self.residual_scale)
        if not 0 <= self.residual_scale <= RESIDUAL_SCALE_MAX:
            raise ValueError(f"residual_scale must lie in [0, {RESIDUAL_SCALE_MAX}] (the width of the normalised "
                             f"action range), got {self.residual_scale!r}")
        object.__setattr__(self, "loop_scale", tuple(float(v) for v in self.loop_scale))
        _finite("loop_scale", self.loop_scale)
        _finite("washout_s", self.washout_s)
        _finite("v_max", self.v_max)
        if self.correction == "loops" and len(self.loop_scale) != len(CORRECTION_NAMES):
            raise ValueError(f"loop_scale needs {len(CORRECTION_NAMES)} values {CORRECTION_NAMES}, "
                             f"got {self.loop_scale!r}")
        if not self.washout_s > 0:
            raise ValueError(f"washout_s must be > 0 s, got {self.washout_s!r}")
        object.__setattr__(self, "ik_scale", tuple(float(v) for v in self.ik_scale))
        object.__setattr__(self, "inputs", tuple(str(v) for v in self.inputs))
        if self.base == "ik":
            if self.correction != "full" or self.residual_scale != 0:
                raise ValueError("base: ik takes neither a correction nor a residual_scale")
            if len(self.ik_scale) != 4 or not all(v >= 0 for v in self.ik_scale) or not self.ik_scale[0] > 0:
                raise ValueError(f"ik_scale needs 4 values >= 0 (the first > 0), got {self.ik_scale!r}")
            object.__setattr__(self, "ik_cubic", tuple(float(v) for v in self.ik_cubic))
            _finite("ik_scale", self.ik_scale)
            _finite("ik_cubic", self.ik_cubic)
            if len(self.ik_cubic) != 4 or not all(v >= 0 for v in self.ik_cubic):
                raise ValueError(f"ik_cubic needs 4 values >= 0, got {self.ik_cubic!r}")
            if not self.v_max > 0:
                raise ValueError(f"v_max must be > 0 m/s, got {self.v_max!r}")
        unknown = [n for n in self.inputs if n not in INPUT_NAMES]
        if unknown:
            raise ValueError(f"unknown inputs {unknown}; known: {', '.join(INPUT_NAMES)}")
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"inputs repeat a name: {list(self.inputs)}")
        if self.inputs and self.base == "pid":
            raise ValueError("inputs: a PID base feeds the network the observation only")
        if "v_cmd" in self.inputs and self.base != "ik":
            raise ValueError("input v_cmd needs base: ik")

    def range_problems(self, params: RobotParams, dt: float) -> list[str]:
        """What this map asks beyond what the robot can do (one phrase each; [] if nothing), for ``params``' robot at
        the control period ``dt`` (s). An output of +-1 may ask at most the whole normalised wheel-speed range
        (+-``layout.WHEEL_SPEED_SCALE`` rad/s at the wheel) in one decision, a larger scale only saturates the wheels
        and makes the map bang-bang:

        * ``loops``: the pitch-reference share <= :data:`policies.pid.PITCH_REF_MAX` (the PID's own limit of the
          corrected reference); the ydot and ddot shares mixed into wheel rates <= the range;
        * ``ik``: ``ik_scale + ik_cubic`` (the largest correction) mixed into wheel rates <= the range, the forward
          acceleration over one period (``dt``); ``v_max`` mixed into wheel rates <= the range.

        :meth:`__post_init__` already refused non-finite values and ``residual_scale`` above
        :data:`RESIDUAL_SCALE_MAX`."""
        out: list[str] = []
        per = wheel_rate_per_unit(params)
        top = float(layout.WHEEL_SPEED_SCALE)
        if self.correction == "loops":
            if abs(self.loop_scale[0]) > PITCH_REF_MAX:
                out.append(f"loop_scale pitch_ref {self.loop_scale[0]} rad exceeds the PID's pitch-reference limit "
                           f"{PITCH_REF_MAX} rad")
            for k, name in ((1, "ydot"), (2, "ddot")):
                ask = abs(self.loop_scale[k]) * per[1 if k == 1 else 3]
                if ask > top:
                    out.append(f"loop_scale {name} {self.loop_scale[k]} m/s asks {ask:.0f} rad/s at the wheels, more "
                               f"than the action range {top:g} rad/s")
        if self.base == "ik":
            names = ("forward acceleration (m/s^2 x dt)", "ydot (m/s)", "phidot (rad/s)", "ddot (m/s)")
            for k in range(4):
                c = self.ik_scale[k] + self.ik_cubic[k]
                step = c * float(dt) if k == 0 else c
                if step * per[k] > top:
                    out.append(f"ik_scale + ik_cubic {names[k]} {c:g} asks {step * per[k]:.0f} rad/s at the wheels in "
                               f"one decision, more than the action range {top:g} rad/s")
            if self.v_max * per[0] > top:
                out.append(f"v_max {self.v_max} m/s asks {self.v_max * per[0]:.0f} rad/s at the wheels, more than the "
                           f"action range {top:g} rad/s (v_max <= {top / per[0]:.2f} m/s)")
        return out

    @property
    def output_size(self) -> int:
        """Number of network outputs the map takes."""
        return {"full": layout.ACTION_SIZE, "forward": 1, "loops": len(CORRECTION_NAMES)}[self.correction]

    @property
    def input_size(self) -> int:
        """Number of network inputs: the observation, then :attr:`inputs`."""
        return layout.OBS_SIZE + len(self.inputs)

    def build_batch(self, params: RobotParams, dt: float, n: int) -> BatchMap:
        """The map for ``n`` robots at once: what the vectorised training env runs (a PID base is built for
        ``params``: pass the nominal robot)."""
        return BatchMap(self, params, dt, n)

    def build(self, params: RobotParams, dt: float) -> ActionMap:
        """The stateful map for a robot (a PID base is built for ``params``: pass the nominal robot)."""
        return ActionMap(self, params, dt)

    def to_metadata(self) -> dict[str, Any]:
        """The fields of an exported policy's metadata that describe this map."""
        loops = self.correction == "loops"
        return {
            "base": self.base,
            "correction": self.correction,
            "residual_scale": float(self.residual_scale),
            "output_size": self.output_size,
            "loop_scale": list(self.loop_scale) if loops else None,
            "correction_names": list(CORRECTION_NAMES) if loops else None,
            "correction_washout_s": float(self.washout_s) if loops else None,
            "base_gains_sha256": pid_gains_sha256() if self.base == "pid" else None,
            "ik_scale": list(self.ik_scale) if self.base == "ik" else None,
            "ik_cubic": list(self.ik_cubic) if self.base == "ik" else None,
            "v_max": float(self.v_max) if self.base == "ik" else None,
            "inputs": list(self.inputs),
            "input_size": self.input_size,
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], source: str = "policy") -> ActionMapSpec:
        """The map an exported policy was trained with; :class:`PolicyMismatchError` if it cannot be rebuilt here
        (unknown base or correction, other PID gains or loop inputs; a malformed scale or input list: the line of
        :func:`odd_gym.loader.build`, the loader of every config, re-raised)."""
        base, correction = meta.get("base"), meta.get("correction", "full")
        if base not in BASES:
            raise PolicyMismatchError(f"{source}: unknown base policy {base!r}")
        if correction not in CORRECTIONS:
            raise PolicyMismatchError(f"{source}: unknown correction {correction!r}")
        if base == "pid":
            sha = pid_gains_sha256()
            if meta.get("base_gains_sha256") != sha:
                old = str(meta.get("base_gains_sha256"))[:12]
                raise PolicyMismatchError(f"{source} was trained on top of PID gains {old}, policies/pid_gains.yaml "
                                          f"is now {sha[:12]}: retrain (python -m train.ppo)")
        if correction == "loops":
            names = meta.get("correction_names")
            if not isinstance(names, list) or names != list(CORRECTION_NAMES):
                raise PolicyMismatchError(f"{source}: a loops correction {meta.get('correction_names')} needs a "
                                          f"PID base with the loop inputs {list(CORRECTION_NAMES)}")
            w = meta.get("correction_washout_s")
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not w > 0:
                raise PolicyMismatchError(f"{source}: a loops correction needs correction_washout_s > 0 s, "
                                          f"got {w!r}")
        # the scales a map uses must be given; an absent (or null) residual_scale, ik_cubic (older ik policies) or
        # inputs takes the field's default
        kw: dict[str, Any] = {"base": base, "correction": correction}
        optional = ("residual_scale", "inputs", *(("ik_cubic",) if base == "ik" else ()))
        kw.update({k: meta[k] for k in optional if meta.get(k) is not None})
        if correction == "loops":
            kw.update(loop_scale=meta.get("loop_scale"), washout_s=meta["correction_washout_s"])
        if base == "ik":
            kw.update(ik_scale=meta.get("ik_scale"), v_max=meta.get("v_max"))
        try:
            spec = loader.build(cls, kw, source=source)
        except ConfigError as exc:
            raise PolicyMismatchError(str(exc)) from None
        n = meta.get("output_size", spec.output_size)
        if n != spec.output_size:
            raise PolicyMismatchError(f"{source}: output_size {n} != the {spec.output_size} outputs a "
                                      f"{correction!r} correction takes")
        n_in = meta.get("input_size", layout.OBS_SIZE)
        if n_in != spec.input_size:
            raise PolicyMismatchError(f"{source}: input_size {n_in} != the observation plus the inputs "
                                      f"{list(spec.inputs)} ({spec.input_size})")
        return spec


class ActionMap:
    """Network output ``u`` (shape (output_size,), clipped to [-1, 1]) -> normalised ODD-v0 action (shape (4,));
    stateful (call :meth:`reset` with the episode), one call per control period: :class:`BatchMap` for one robot."""

    def __init__(self, spec: ActionMapSpec, params: RobotParams, dt: float) -> None:
        self.spec = spec
        self.size = spec.output_size
        self._batch = BatchMap(spec, params, dt, 1)

    def reset(self) -> None:
        self._batch.reset()

    def inputs(self, obs: np.ndarray) -> np.ndarray:
        """The network's input for this observation (the observation, then the map's :attr:`ActionMapSpec.inputs`,
        whose integrals this call advances): call it once per control period, before :meth:`__call__`."""
        if not self.spec.inputs:
            return np.asarray(obs, dtype=np.float64).reshape(-1)
        return self._batch.inputs(np.asarray(obs, dtype=np.float64).reshape(1, -1))[0]

    def __call__(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        if u.shape != (self.size,):
            raise ValueError(f"network output must have {self.size} values, got shape {u.shape}")
        return self._batch(u[None], np.asarray(obs, dtype=np.float64).reshape(1, -1))[0]


class BatchMap:
    """Every map (direct, residual, PID base, ``ik``) and its extra inputs, for ``n`` robots at once: ``u``
    (n, output_size) and observations (n, OBS_SIZE) -> normalised actions (n, 4). :class:`ActionMap` runs it with
    n = 1 (the loader); the vectorised training env with one row per robot. Built for the nominal robot; a PID base
    is one :class:`~policies.pid.CascadePid` of ``n`` robots."""

    def __init__(self, spec: ActionMapSpec, params: RobotParams, dt: float, n: int) -> None:
        self.spec, self.n, self.dt = spec, int(n), float(dt)
        self.pid = (CascadePid(params, dt, correction_washout_s=spec.washout_s, n=self.n) if spec.base == "pid"
                    else None)
        """the PID base (None without one)."""
        self._loop_scale = np.asarray(spec.loop_scale, dtype=np.float64)
        self.size = spec.output_size
        self.r, self.w = float(params.wheel_radius), float(params.wheel_spacing)
        self.alpha = np.asarray(params.roller_angles, dtype=np.float64)
        self.d_lo, self.d_hi = params.d_min + D_REF_MARGIN, params.d_max - D_REF_MARGIN
        self.scale = np.asarray(spec.ik_scale, dtype=np.float64)
        self.cubic = np.asarray(spec.ik_cubic, dtype=np.float64)
        self._cols = [INPUT_NAMES.index(name) for name in spec.inputs]
        self.v = np.zeros(self.n)
        """m/s: the ``ik`` map's integrated forward speed."""
        self.x_int = np.zeros(self.n)
        self.yaw_int = np.zeros(self.n)
        self.d_ref = np.full(self.n, np.nan)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Start new episodes of ``rows`` (all robots when None): every state back to zero, d_ref unset."""
        sel = slice(None) if rows is None else rows
        if self.pid is not None:
            self.pid.reset(rows)
        self.v[sel] = 0.0
        self.x_int[sel] = 0.0
        self.yaw_int[sel] = 0.0
        self.d_ref[sel] = np.nan

    def inputs(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(m, input_size): observations ``obs`` (m, OBS_SIZE) of robots ``rows`` (all when None), then the extra
        inputs, whose integrals this call advances by one control period."""
        obs = np.asarray(obs, dtype=np.float64)
        if not self._cols:
            return obs.copy()
        sel = slice(None) if rows is None else rows
        dt = self.dt
        cmd = obs[:, _S["command"]]
        pitch_rate = obs[:, _S["gyro"].start + 1]
        v_meas = self.r * (obs[:, _S["wheel_speed"]].mean(axis=1) + pitch_rate)
        self.x_int[sel] = np.clip(self.x_int[sel] + (cmd[:, 0] - v_meas) * dt, -X_INT_MAX, X_INT_MAX)
        self.yaw_int[sel] = np.clip(self.yaw_int[sel] + (cmd[:, 2] - obs[:, _S["gyro"].start + 2]) * dt,
                                    -YAW_INT_MAX, YAW_INT_MAX)
        d = obs[:, _S["spacing"].start]
        d_ref = self.d_ref[sel]
        d_ref = np.where(np.isnan(d_ref), d, d_ref)
        self.d_ref[sel] = np.clip(d_ref + cmd[:, 3] * dt, self.d_lo, self.d_hi)
        extra = np.stack([self.v[sel], self.x_int[sel], self.yaw_int[sel], self.d_ref[sel] - d], axis=1)
        return np.concatenate([obs, extra[:, self._cols]], axis=1)

    def __call__(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != self.size:
            raise ValueError(f"network output must have {self.size} values per robot, got shape {u.shape}")
        u = np.clip(u, -1.0, 1.0)
        obs = np.asarray(obs, dtype=np.float64)
        s = self.spec
        if self.pid is not None:
            if s.correction == "loops":
                return self.pid.act_batch(obs, correction=self._loop_scale * u)
            if s.correction == "forward":
                u = np.repeat(u, layout.ACTION_SIZE, axis=1)
            return np.clip(self.pid.act_batch(obs) + s.residual_scale * u, -1.0, 1.0)
        if s.base == "ik":
            c = self.scale * u + self.cubic * u**3
            self.v = np.clip(self.v + c[:, 0] * self.dt, -s.v_max, s.v_max)
            cmd = obs[:, _S["command"]]
            body = np.stack([self.v, cmd[:, 1] + c[:, 1], cmd[:, 2] + c[:, 2], cmd[:, 3] + c[:, 3]], axis=1)
            d = obs[:, _S["spacing"].start]
            target = wheel_rates(body, d, self.r, self.w, self.alpha) - obs[:, _S["gyro"].start + 1][:, None]
            return np.clip(target / layout.WHEEL_SPEED_SCALE, -1.0, 1.0)
        if s.residual_scale > 0:
            return np.clip(obs[:, PREV] + s.residual_scale * u, -1.0, 1.0)
        return u


class NetworkPolicy:
    """A :class:`policies.base.Policy` from a network and an :class:`ActionMap`: the network (``network(x) -> u``,
    x = :meth:`ActionMap.inputs` of the observation, shape (input_size,)) is evaluated every ``decimation``-th call
    and its output held in between; the map (and its inputs' integrals) act on every call."""

    def __init__(self, network: Callable[[np.ndarray], np.ndarray], action_map: ActionMap, decimation: int,
                 dt: float, action_mode: str = "speed", obs_version: str = layout.OBS_VERSION) -> None:
        if int(decimation) < 1:
            raise ValueError(f"decimation must be >= 1, got {decimation!r}")
        self.network, self.action_map, self.decimation = network, action_map, int(decimation)
        self.dt, self.action_mode, self.obs_version = float(dt), action_mode, obs_version
        self._k: int = 0
        self._u: np.ndarray | None = None

    def reset(self) -> None:
        """A new decision count and a reset map (the network itself is stateless)."""
        self._k, self._u = 0, None
        self.action_map.reset()

    def act(self, observation: np.ndarray) -> np.ndarray:
        x = self.action_map.inputs(observation)  # every period: the map's integrals follow every observation
        u = self._u
        if self._k % self.decimation == 0 or u is None:
            u = self._u = np.asarray(self.network(x), dtype=np.float64).reshape(-1)
        self._k += 1
        return self.action_map(u, observation)


class NetworkBatch:
    """:class:`NetworkPolicy` (decimation 1) for ``n`` robots at once: ``network_batch`` (network inputs (n,
    input_size) float32 -> outputs (n, output_size)) and a :class:`BatchMap` of ``n`` rows. Row ``i`` of
    :meth:`act_batch` is what a one-robot :class:`NetworkPolicy` fed robot ``i``'s observations returns, as far as
    the network answers a row alike alone and in a batch (the map is row by row; ``tests/test_episode.py`` checks
    the shipped graph under onnxruntime to the last bit)."""

    def __init__(self, network_batch: Callable[[np.ndarray], np.ndarray], spec: ActionMapSpec,
                 params: RobotParams, dt: float, n: int) -> None:
        self.network_batch, self.n = network_batch, int(n)
        self.map = spec.build_batch(params, dt, self.n)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Start new episodes of ``rows`` (all robots when None)."""
        self.map.reset(rows)

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """Normalised actions (n, 4) for the observations (n, OBS_SIZE) of all robots."""
        x = self.map.inputs(observations)
        u = np.asarray(self.network_batch(np.asarray(x, dtype=np.float32)), dtype=np.float64)
        return self.map(u, observations)
