"""Stable-Baselines3 ``VecEnv`` over a Gymnasium vector env (``gym.make_vec("ODD-v0", ...)``): no sub-processes.

The vector env runs in ``SAME_STEP`` autoreset mode, which is SB3's convention: a robot whose episode ended is reset
within the step, and its last observation goes to ``infos[i]["terminal_observation"]``; a time-limit end is flagged
``infos[i]["TimeLimit.truncated"]`` so SB3 bootstraps the value there. Episode return and length are reported as
``infos[i]["episode"] = {"r", "l", "t"}`` (what ``VecMonitor`` / ``Monitor`` give), so SB3's ``ep_rew_mean`` works
without another wrapper.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn


class Sb3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``venv``, a Gymnasium ``VectorEnv`` in ``SAME_STEP`` autoreset mode. The ODD vector env
    as ``gym.make_vec`` gives it (``NEXT_STEP``, Gymnasium's default) is switched to ``SAME_STEP`` here
    (``OddVectorEnv.set_autoreset_mode``); or make it so: ``gym.make_vec("ODD-v0", num_envs=64,
    vectorization_mode="vector_entry_point", autoreset_mode="SameStep")``."""

    def __init__(self, venv: VectorEnv, seed: int | None = None) -> None:
        mode = venv.metadata.get("autoreset_mode")
        target = getattr(venv, "unwrapped", venv)
        if mode != AutoresetMode.SAME_STEP and hasattr(target, "set_autoreset_mode"):
            target.set_autoreset_mode(AutoresetMode.SAME_STEP)
            mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"Sb3VecEnv needs a vector env in SAME_STEP autoreset mode, got {mode} (for ODD-v0: "
                             "gym.make_vec(..., vectorization_mode='vector_entry_point', autoreset_mode='SameStep'))")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._seed = seed
        self._ep_return = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    def reset(self) -> np.ndarray:
        seed = self._seeds[0] if self._seeds[0] is not None else self._seed
        obs, _ = self.venv.reset(seed=seed)
        self._seed = None
        self._reset_seeds()
        self._ep_return[:] = 0.0
        self._ep_len[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        self._ep_return += rewards
        self._ep_len += 1
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final = infos["final_obs"]
            for i in np.flatnonzero(dones).tolist():
                out[i] = {
                    "terminal_observation": final[i],
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "episode": {"r": float(self._ep_return[i]), "l": int(self._ep_len[i]),
                                "t": round(time.time() - self._t0, 6)},
                }
                if "fell" in infos:
                    out[i]["fell"] = bool(infos["final_info"]["fell"][i])
            self._ep_return[dones] = 0.0
            self._ep_len[dones] = 0
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    # The robots live in one object: attribute access and method calls go to the vector env itself.
    def _n(self, indices: VecEnvIndices) -> int:
        return len(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * self._n(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * self._n(indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * self._n(indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
