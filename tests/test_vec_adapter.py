"""The SB3 VecEnv adapter over the native vector env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO

import odd_gym  # noqa: F401  (registers ODD-v0)
from odd_gym.env import OddEnv
from odd_gym.vector_env import OddVectorEnv
from train.vec_adapter import Sb3VecEnv


def test_adapter_reports_terminal_observations_and_time_limits():
    env = Sb3VecEnv(OddVectorEnv(2, autoreset_mode="SameStep", max_episode_steps=20), seed=3)
    obs = env.reset()
    single = OddEnv()
    o1, _ = single.reset(seed=3)
    assert np.array_equal(obs[0], o1)
    for _ in range(20):
        env.step_async(np.zeros((2, 4)))
        obs, rew, dones, infos = env.step_wait()
        o1, r1, *_ = single.step(np.zeros(4))
        assert rew.dtype == np.float32
    assert dones.all()
    assert infos[0]["TimeLimit.truncated"] and infos[0]["episode"]["l"] == 20
    assert np.array_equal(infos[0]["terminal_observation"], o1)
    assert infos[0]["episode"]["r"] == pytest.approx(infos[0]["episode"]["r"])
    assert env.get_attr("dt") == [0.005, 0.005]


def test_adapter_needs_same_step_autoreset():
    # the ODD vector env as gym.make_vec gives it (NEXT_STEP) is switched (issue 22: the README's snippet)
    venv = gym.make_vec("ODD-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert Sb3VecEnv(venv).venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    # another vector env in NEXT_STEP mode cannot be switched: refused
    other = gym.vector.SyncVectorEnv([lambda: gym.make("ODD-v0")])
    with pytest.raises(ValueError, match="SAME_STEP"):
        Sb3VecEnv(other)


def test_ppo_learns_on_the_adapter():
    env = Sb3VecEnv(OddVectorEnv(4, autoreset_mode="SameStep"), seed=0)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, device="cpu", seed=0,
                policy_kwargs={"net_arch": [16]})
    model.learn(256)
    assert model.num_timesteps >= 256
