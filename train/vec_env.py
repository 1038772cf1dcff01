"""The training vector env as SB3 sees it: :func:`make_vec_env` (the one place it is built) and :func:`set_progress`.

Everything the training script needs from the vector env goes through these two functions: :func:`make_vec_env`
(an SB3 ``VecEnv`` of ``cfg.n_envs`` training robots: :class:`train.vec_train.TrainVecEnv`, all robots in one process
on the batched plant, for every action map, behind :class:`train.vec_adapter.Sb3VecEnv`) and :func:`set_progress`
(the curriculum's hook). There are no worker processes: a Ctrl-C reaches the training process, which stops and saves
(``train/ppo.py``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from train.vec_adapter import Sb3VecEnv
from train.vec_train import TrainVecEnv

if TYPE_CHECKING:
    from train.config import TrainConfig


def make_vec_env(cfg: TrainConfig, seed: int) -> VecEnv:
    """``cfg.n_envs`` training robots as an SB3 ``VecEnv``: :class:`train.vec_train.TrainVecEnv` (robot ``i`` seeded
    ``seed * 1000 + i``, ``cfg.n_workers`` physics threads) behind :class:`train.vec_adapter.Sb3VecEnv`, which
    reports the episodes itself."""
    privileged = cfg.algo == "ppo" and cfg.ppo.privileged_critic
    return Sb3VecEnv(TrainVecEnv(cfg.env, cfg.n_envs, seed=seed, nthread=cfg.n_workers, privileged=privileged),
                     seed=seed * 1000)


def set_progress(venv: VecEnv, progress: float) -> None:
    """Tell every env the training progress in [0, 1] (the curriculum scales command ranges and pushes by it)."""
    venv.env_method("set_progress", float(progress))
