"""Network output -> normalised wheel command: the one definition that training, export and loading share.

A learned policy is a network ``u = net(obs)`` (``u`` in [-1, 1]^n) followed by an :class:`ActionMap` that turns
``u`` into the normalised ODD-v0 action (wheel-speed targets x ``odd_gym.layout.WHEEL_SPEED_SCALE``, shape (4,)):

* direct (``base: None``, ``residual_scale`` 0): ``a = u``;
* residual (``base: None``, ``residual_scale`` s > 0): ``a = clip(a_prev + s u, -1, 1)``, a *change* of the target,
  ``a_prev`` read from the observation (``layout.OBS_SLICES["prev_action"]``);
* PID base, ``correction: full`` (4 outputs) or ``forward`` (1 output, the same on all four wheels):
  ``a = clip(pid(obs) + s u, -1, 1)`` with the tuned cascade PID (:class:`policies.pid.CascadePid`);
* PID base, ``correction: loops`` (3 outputs): ``pid(obs, correction=loop_scale * u)``, the outputs added inside the
  PID's loops ([rad, m/s, m/s], :data:`policies.pid.CORRECTION_NAMES`) through a washout of ``washout_s`` s.

The training env (:mod:`train.randomization`) applies it after SB3's action, ``train/export.py`` writes the network
alone into the ONNX graph and :meth:`ActionMapSpec.to_metadata` beside it, and :mod:`policies.learned` rebuilds the
same map from the metadata (:meth:`ActionMapSpec.from_metadata`). :class:`NetworkPolicy` holds each decision for
``decimation`` control periods (the map, and a PID base, still act every period), for the loader and for training-time
evaluation alike. Pure numpy.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams
from policies.pid import CORRECTION_NAMES, CORRECTION_WASHOUT_S, TUNED_GAINS_PATH, CascadePid

BASES = (None, "pid")
CORRECTIONS = ("full", "forward", "loops")
#: default scales of the ``loops`` correction's outputs: rad of pitch reference, m/s of ydot_B, m/s of ddot.
LOOP_SCALE = (0.15, 0.3, 0.3)
PREV = layout.OBS_SLICES["prev_action"]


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

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {self.base!r}")
        if self.correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {CORRECTIONS}, got {self.correction!r}")
        if self.correction != "full" and self.base != "pid":
            raise ValueError(f"correction {self.correction!r} needs base: pid")
        if not self.residual_scale >= 0:
            raise ValueError(f"residual_scale must be >= 0, got {self.residual_scale!r}")
        object.__setattr__(self, "loop_scale", tuple(float(v) for v in self.loop_scale))
        if self.correction == "loops" and len(self.loop_scale) != len(CORRECTION_NAMES):
            raise ValueError(f"loop_scale needs {len(CORRECTION_NAMES)} values {CORRECTION_NAMES}, "
                             f"got {self.loop_scale!r}")
        if not self.washout_s > 0:
            raise ValueError(f"washout_s must be > 0 s, got {self.washout_s!r}")

    @property
    def output_size(self) -> int:
        """Number of network outputs the map takes."""
        return {"full": layout.ACTION_SIZE, "forward": 1, "loops": len(CORRECTION_NAMES)}[self.correction]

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
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], source: str = "policy") -> ActionMapSpec:
        """The map an exported policy was trained with; :class:`PolicyMismatchError` if it cannot be rebuilt here
        (unknown base or correction, other PID gains or loop inputs, a malformed scale)."""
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
        kw: dict[str, Any] = {"base": base, "correction": correction,
                              "residual_scale": float(meta.get("residual_scale") or 0.0)}
        if correction == "loops":
            if list(meta.get("correction_names") or []) != list(CORRECTION_NAMES):
                raise PolicyMismatchError(f"{source}: a loops correction {meta.get('correction_names')} needs a "
                                          f"PID base with the loop inputs {list(CORRECTION_NAMES)}")
            w = meta.get("correction_washout_s")
            if not isinstance(w, (int, float)) or not w > 0:
                raise PolicyMismatchError(f"{source}: a loops correction needs correction_washout_s > 0 s, "
                                          f"got {w!r}")
            kw["loop_scale"], kw["washout_s"] = tuple(meta.get("loop_scale") or ()), float(w)
        try:
            spec = cls(**kw)
        except (TypeError, ValueError) as exc:
            raise PolicyMismatchError(f"{source}: {exc}") from exc
        n = meta.get("output_size", spec.output_size)
        if n != spec.output_size:
            raise PolicyMismatchError(f"{source}: output_size {n} != the {spec.output_size} outputs a "
                                      f"{correction!r} correction takes")
        return spec


class ActionMap:
    """Network output ``u`` (shape (output_size,), clipped to [-1, 1]) -> normalised ODD-v0 action (shape (4,));
    stateful with a PID base (call :meth:`reset` with the episode), one call per control period."""

    def __init__(self, spec: ActionMapSpec, params: RobotParams, dt: float) -> None:
        self.spec = spec
        self.size = spec.output_size
        self.pid = CascadePid(params, dt, correction_washout_s=spec.washout_s) if spec.base == "pid" else None
        self._loop_scale = np.asarray(spec.loop_scale, dtype=np.float64)

    def reset(self) -> None:
        if self.pid is not None:
            self.pid.reset()

    def __call__(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        if u.shape != (self.size,):
            raise ValueError(f"network output must have {self.size} values, got shape {u.shape}")
        u = np.clip(u, -1.0, 1.0)
        s = self.spec
        if s.correction == "loops":
            return self.pid.act(obs, correction=self._loop_scale * u)
        if s.correction == "forward":
            u = np.repeat(u, layout.ACTION_SIZE)
        if self.pid is not None:
            return np.clip(self.pid.act(obs) + s.residual_scale * u, -1.0, 1.0)
        if s.residual_scale > 0:
            return np.clip(np.asarray(obs, dtype=np.float64)[PREV] + s.residual_scale * u, -1.0, 1.0)
        return u


class NetworkPolicy:
    """A :class:`policies.base.Policy` from a network and an :class:`ActionMap`: the network (``network(obs) -> u``,
    obs shape (OBS_SIZE,)) is evaluated every ``decimation``-th call and its output held in between; the map acts on
    every call."""

    def __init__(self, network: Callable[[np.ndarray], np.ndarray], action_map: ActionMap, decimation: int,
                 dt: float, action_mode: str = "speed", obs_version: str = layout.OBS_VERSION) -> None:
        if int(decimation) < 1:
            raise ValueError(f"decimation must be >= 1, got {decimation!r}")
        self.network, self.action_map, self.decimation = network, action_map, int(decimation)
        self.dt, self.action_mode, self.obs_version = float(dt), action_mode, obs_version
        self._k, self._u = 0, None

    def reset(self) -> None:
        """A new decision count and a reset PID base (the network itself is stateless)."""
        self._k, self._u = 0, None
        self.action_map.reset()

    def act(self, observation: np.ndarray) -> np.ndarray:
        if self._k % self.decimation == 0 or self._u is None:
            self._u = np.asarray(self.network(observation), dtype=np.float64).reshape(-1)
        self._k += 1
        return self.action_map(self._u, observation)
