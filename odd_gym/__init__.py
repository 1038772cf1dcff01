"""ODD Gym: the ODD (Omni Differential Drive) balancing robot in MuJoCo, as a Gymnasium environment.

``import odd_gym`` registers the env ids (when Gymnasium is installed), each with a vector version
(``gym.make_vec``), without importing Gymnasium itself: at once if Gymnasium is already imported, else the moment
it is (the robot runtime imports ``odd_gym``'s plain modules and loads no Gymnasium):

* ``ODD-v1`` -- the fast "virtual" Mecanum contacts (training, the benchmark) with the faithful contact-solver
  settings (``solver="v1"``, the default: :mod:`odd_gym.model.solver`) and the reward that measures what the
  benchmark measures (:class:`odd_gym.config.MeasuredReward`, docs/reward.md);
* ``ODD-rollers-v1`` -- the same env on the explicit-roller contact model (``contact="rollers"``: validation,
  about 7x slower);
* ``ODD-v0``, ``ODD-rollers-v0`` -- the first release's physics (``solver="v0"``: pyramidal cones, whose virtual
  wheels creep) and exp-kernel reward (``EnvConfig.v0()``), kept so that results made on them can be reproduced.

The plain parts -- ``errors``, ``params``, ``layout``, ``conventions``, ``kinematics``, ``drive`` (the C620/M3508 laws
and constants), ``measurement`` (the encoder unwrap, the draw-wire rate) -- import neither MuJoCo, numba nor
Gymnasium, so the robot runtime uses them (``tests/test_layers.py`` keeps them so); ``build_model`` and ``OddEnv``
load MuJoCo on first use.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys
from typing import Any

from odd_gym.config import EnvConfig
from odd_gym.errors import ConfigError, InvalidActionError, InvalidParamsError, OddGymError, PolicyMismatchError
from odd_gym.params import RobotParams

__all__ = [
    "RobotParams",
    "use_headless_gl",
    "OddEnv",
    "build_model",
    "ENV_IDS",
    "OddGymError",
    "ConfigError",
    "InvalidParamsError",
    "InvalidActionError",
    "PolicyMismatchError",
]

__version__ = "0.1.0"  # the one version number (pyproject.toml reads it; tests/test_package.py)

#: Registered env ids -> the keyword arguments ``gym.make`` passes to :class:`odd_gym.env.OddEnv` (and
#: ``gym.make_vec`` to :class:`odd_gym.vector_env.OddVectorEnv`).
#: v1 is the current task: the faithful solver settings and :class:`odd_gym.config.MeasuredReward` (the reward the
#: benchmark's figures rank alike); v0 keeps the first release's solver and exp-kernel reward.
ENV_IDS: dict[str, dict[str, Any]] = {
    "ODD-v1": {},
    "ODD-rollers-v1": {"contact": "rollers"},
    "ODD-v0": {"solver": "v0", "config": EnvConfig.v0()},
    "ODD-rollers-v0": {"contact": "rollers", "solver": "v0", "config": EnvConfig.v0()},
}


def __getattr__(name: str) -> Any:
    # MuJoCo loads here, on first use, never on ``import odd_gym`` (the robot runtime has no MuJoCo).
    if name == "build_model":
        from odd_gym.model import build_model  # noqa: PLC0415 (MuJoCo on first use: import odd_gym stays numpy-only)

        return build_model
    if name == "OddEnv":
        from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo on first use: import odd_gym stays numpy-only)

        return OddEnv
    raise AttributeError(f"module 'odd_gym' has no attribute {name!r}")


def use_headless_gl() -> None:
    """Render offscreen with OSMesa unless the user chose a GL backend already (``MUJOCO_GL``). The one place that
    sets it: entry points that render call this before MuJoCo creates a GL context; tests/conftest.py does too."""
    gl = os.environ.setdefault("MUJOCO_GL", "osmesa")
    if gl in ("osmesa", "egl"):
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)


def _register() -> None:
    from gymnasium.envs.registration import register, registry  # noqa: PLC0415 (the sim extra)

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point="odd_gym.env:OddEnv", vector_entry_point="odd_gym.vector_env:OddVectorEnv",
                     max_episode_steps=2000, kwargs=dict(kwargs))


_GYM_REGISTRY = "gymnasium.envs.registration"


class _RegisterWhenGymnasiumLoads(importlib.abc.MetaPathFinder):
    """Registers the env ids right after Gymnasium's registry module is executed, then leaves ``sys.meta_path``:
    ``import odd_gym`` costs no Gymnasium import, and ``gym.make("ODD-v0")`` works whichever came first."""

    def find_spec(self, name, path, target=None):
        if name != _GYM_REGISTRY:
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        loader = getattr(spec, "loader", None)
        if spec is None or loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module):
            run(module)
            _register()

        loader.exec_module = exec_module
        return spec


if _GYM_REGISTRY in sys.modules:
    _register()
elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())
