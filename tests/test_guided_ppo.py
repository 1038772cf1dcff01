"""train.guided_ppo.GuidedPPO: the anchor term pulls the actor back to the clone, decays, and is PPO at 0."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from train.guided_ppo import GuidedPPO


def _model(bc_coef: float, decay: int = 10_000, bc_final: float = 0.0) -> GuidedPPO:
    env = gym.make("Pendulum-v1")
    return GuidedPPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=4, learning_rate=3e-3, seed=0,
                     device="cpu", bc_coef=bc_coef, bc_decay_steps=decay, bc_final=bc_final, target_kl=None,
                     policy_kwargs=dict(net_arch=[16, 16]))


def _drift(model: GuidedPPO, obs: torch.Tensor, before: torch.Tensor) -> float:
    with torch.no_grad():
        return float(((model._actor_mean(obs) - before) ** 2).sum(dim=1).mean())


@pytest.mark.integration
def test_the_anchor_keeps_the_actor_near_the_clone():
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (256, 3)), dtype=torch.float32)
    drift = {}
    for bc in (0.0, 100.0):
        m = _model(bc)
        m.set_anchor()
        with torch.no_grad():
            before = m._actor_mean(obs).clone()
        m.learn(512)
        drift[bc] = _drift(m, obs, before)
        if bc:
            assert m.logger.name_to_value["train/bc_coef"] > 0
    assert drift[100.0] < 0.1 * drift[0.0], drift


def test_the_anchor_weight_decays_linearly_to_zero():
    m = _model(10.0, decay=1000)
    m.set_anchor()
    assert m.current_bc_coef() == pytest.approx(10.0)
    m.num_timesteps = 500
    assert m.current_bc_coef() == pytest.approx(5.0)
    m.num_timesteps = 5000
    assert m.current_bc_coef() == 0.0


def test_the_anchor_weight_decays_to_its_floor_and_stays():
    m = _model(10.0, decay=1000, bc_final=2.0)
    m.set_anchor()
    m.num_timesteps = 500
    assert m.current_bc_coef() == pytest.approx(6.0)
    m.num_timesteps = 5000
    assert m.current_bc_coef() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="bc_final"):
        _model(1.0, bc_final=2.0)


def test_no_anchor_term_without_an_anchor_and_refuses_bad_settings(tmp_path):
    m = _model(10.0)
    assert m.current_bc_coef() == 0.0  # no anchor set: plain PPO
    m.set_anchor()
    m.save(tmp_path / "m.zip")  # the frozen anchor is not saved ...
    back = GuidedPPO.load(tmp_path / "m.zip", device="cpu")
    assert back.bc_coef == 10.0 and back._anchor is None  # ... and a resumed run sets it again (train.ppo)
    with pytest.raises(ValueError):
        _model(-1.0)
