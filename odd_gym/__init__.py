"""ODD Gym: the ODD (Omni Differential Drive) balancing robot in MuJoCo, as a Gymnasium environment.

``import odd_gym`` registers ``ODD-v0``. The pure-numpy parts (parameters, kinematics, actuator and
sensor models, observation layout) import without MuJoCo, so the robot runtime can use them;
``build_model`` and the env load MuJoCo on first use.
"""

from __future__ import annotations

from typing import Any

from odd_gym.errors import InvalidActionError, InvalidParamsError, OddGymError, PolicyMismatchError
from odd_gym.params import RobotParams

__all__ = [
    "RobotParams",
    "build_model",
    "OddGymError",
    "InvalidParamsError",
    "InvalidActionError",
    "PolicyMismatchError",
]

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name == "build_model":
        from odd_gym.model import build_model

        return build_model
    raise AttributeError(f"module 'odd_gym' has no attribute {name!r}")


def _register() -> None:
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # the robot runtime installs without gymnasium
        return
    if "ODD-v0" not in registry:
        register(id="ODD-v0", entry_point="odd_gym.env:OddEnv", vector_entry_point="odd_gym.vector_env:OddVectorEnv",
                 max_episode_steps=2000)


_register()
