"""The physics backend behind :class:`odd_gym.plant.Plant`: N MuJoCo simulations stepped per call.

The plant needs few things of the physics: per-robot state arrays it can read and write (``qpos``, ``qvel``,
``ctrl``, ``xfrc_applied``), derived arrays it reads after a step (``xquat``, ``xmat``, ``site_xpos``,
``sensordata``), reset/forward/step on a set of robots, a model per robot, and an ``MjData`` of one robot for
rendering. :class:`PhysicsBackend` names exactly that; :class:`MujocoBatchBackend` implements it with
``mujoco.batch.Batch`` (MuJoCo's thread pool over many simulations of one model; results bit-identical to a loop
over one ``MjData`` per robot at any thread count). A GPU backend (MuJoCo Warp, MJX) would implement the same
interface over device arrays; ``docs/model.md`` says what those support of this model.

Arrays are shaped ``(N, ...)`` with N the number of robots. As with ``mj_step``, derived fields describe the state
before the last substep of a :meth:`~PhysicsBackend.step`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from odd_gym._jit import kernel


@kernel
def _unstable(warning: np.ndarray, lo: int, hi: int, out: np.ndarray) -> None:
    """``out[r]``: a warning counter ``lo..hi`` of simulation r is non-zero (``warning``: (N, nwarn, 2) int32,
    ``mjWarningStat`` = lastinfo, number)."""
    for r in range(warning.shape[0]):
        bad = False
        for k in range(lo, hi + 1):
            if warning[r, k, 1] != 0:
                bad = True
        out[r] = bad


class PhysicsBackend(Protocol):
    """What :class:`odd_gym.plant.Plant` needs of a physics engine; see the module docstring."""

    nsim: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xfrc_applied: np.ndarray
    xquat: np.ndarray
    xmat: np.ndarray
    site_xpos: np.ndarray
    sensordata: np.ndarray
    time: np.ndarray

    def reset(self, ids: Sequence[int] | np.ndarray) -> None:
        """Reset robots ``ids`` to the model defaults (``mj_resetData``), computing nothing."""

    def forward(self, ids: Sequence[int] | np.ndarray) -> None:
        """``mj_forward`` for robots ``ids`` (derived fields follow the state)."""

    def step(self, nstep: int = 1) -> None:
        """``nstep`` calls of ``mj_step`` on every robot."""

    def set_model(self, robot: int, model: mujoco.MjModel) -> None:
        """Run robot ``robot`` on ``model`` (same sizes as the others) from its next call on."""

    def unstable(self, out: np.ndarray) -> np.ndarray:
        """Into bool ``out`` ``(N,)``: the robots whose simulation MuJoCo found unstable (NaN, inf or huge ``qpos``,
        ``qvel`` or ``qacc``; it then resets that simulation to the model's defaults) since their last reset."""

    def model(self, robot: int) -> mujoco.MjModel:
        """The model robot ``robot`` runs on."""

    def data(self, robot: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Robot ``robot``'s state in an ``MjData`` with its derived fields computed (for rendering)."""


class MujocoBatchBackend:
    """:class:`PhysicsBackend` on ``mujoco.batch.Batch`` (CPU, ``nthread`` threads including the caller's)."""

    def __init__(self, model: mujoco.MjModel, nsim: int, nthread: int = 1) -> None:
        if nsim < 1:
            raise ValueError(f"nsim must be >= 1, got {nsim}")
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        self.nsim = int(nsim)
        self.nthread = int(min(nthread, nsim))
        self._base = model
        self._models: list[mujoco.MjModel] = [model] * self.nsim
        self._own_models = False
        self._bind()

    def _bind(self) -> None:
        self._b = mj_batch.Batch(self._base, nsim=self.nsim, nthread=self.nthread)
        if self._own_models:
            self._b.set_models(self._models)
        b = self._b
        self.qpos = b.bind("qpos")
        self.qvel = b.bind("qvel")
        self.ctrl = b.bind("ctrl")
        self.xfrc_applied = b.bind("xfrc_applied")
        self.time = b.bind("time")
        self.xquat = b.bind("xquat")
        self.xmat = b.bind("xmat")
        self.site_xpos = b.bind("site_xpos")
        self.sensordata = b.bind("sensordata")
        self._none = int(mujoco.mjtStage.mjSTAGE_NONE)
        self._acc = int(mujoco.mjtStage.mjSTAGE_ACC)
        self._raw = b._b  # the C++ batch: skips the Python wrapper's argument checks in the hot loop
        w = mujoco.mjtWarning
        lo, hi = int(w.mjWARN_BADQPOS), int(w.mjWARN_BADQACC)
        assert int(w.mjWARN_BADQVEL) == lo + 1 and hi == lo + 2
        self._warning, self._bad = b.warning, (lo, hi)  # live counters (mjWarningStat: lastinfo, number)
        self._all = np.arange(self.nsim, dtype=np.int32)

    # A batch lives in C++: pickling (and so copy.deepcopy) keeps the models and each robot's integration state
    # (``mjSTATE_INTEGRATION``: time, qpos, qvel, act, warm start, controls, applied forces) and rebuilds the batch;
    # the derived fields are recomputed (``mj_forward``), and the next step continues bit for bit.
    def __getstate__(self) -> dict:
        return {"nsim": self.nsim, "nthread": self.nthread, "base": self._base, "models": self._models,
                "own": self._own_models, "state": np.array(self._b.state, copy=True)}

    def __setstate__(self, st: dict) -> None:
        self.nsim, self.nthread, self._base = st["nsim"], st["nthread"], st["base"]
        self._models, self._own_models = list(st["models"]), st["own"]
        self._bind()
        self._b.state[:] = st["state"]
        self.forward(self._all)

    def reset(self, ids: Sequence[int] | np.ndarray) -> None:
        self._b.reset(np.asarray(ids, dtype=np.int32), stage=self._none)

    def forward(self, ids: Sequence[int] | np.ndarray) -> None:
        self._b.forward(np.asarray(ids, dtype=np.int32), stage=self._acc)

    def step(self, nstep: int = 1) -> None:
        nfail = self._raw.step(None, int(nstep), self._none)
        if nfail:
            self._b._check(None, nfail)  # raises mujoco.batch.SimulationError with the messages

    def set_model(self, robot: int, model: mujoco.MjModel) -> None:
        for name in ("nq", "nv", "nu", "nbody", "nsite", "nsensordata", "ngeom"):
            if getattr(model, name) != getattr(self._base, name):
                raise ValueError(f"set_model: the model's {name} ({getattr(model, name)}) differs from the batch's "
                                 f"({getattr(self._base, name)})")
        self._models[robot] = model
        self._b.set_models(self._models)
        self._own_models = True

    def model(self, robot: int) -> mujoco.MjModel:
        return self._models[robot]

    def unstable(self, out: np.ndarray) -> np.ndarray:
        _unstable(self._warning, self._bad[0], self._bad[1], out)
        return out

    def data(self, robot: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        m = self._models[robot]
        d = self._b.get_data(robot, data if data is not None else mujoco.MjData(m))
        mujoco.mj_forward(m, d)
        return d
