"""The asymmetric actor-critic (train/asymmetric.py): the training env appends the plant's truth and the drawn robot
to the network input; the actor ignores those columns, the critic uses them; the export keeps the sensor-only
input, and the exported graph acts as the SB3 actor does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from odd_gym.plant import T_D, T_PITCH  # noqa: E402
from policies.learned import OnnxPolicy  # noqa: E402, F401  (the robot-side loader imports with the train extra)
from train import config as train_config  # noqa: E402
from train.asymmetric import PRIVILEGED, PRIVILEGED_TRUTH, AsymmetricPolicy  # noqa: E402
from train.export import export  # noqa: E402
from train.imitate import actor_forward  # noqa: E402
from train.ppo import init_actor, make_model  # noqa: E402
from train.vec_env import make_vec_env  # noqa: E402

CONFIGS = Path(train_config.__file__).parent / "configs"


def _cfg(**ppo) -> train_config.TrainConfig:
    """scratch.yaml on 4 robots, 1 thread, with a privileged critic and the ``ppo`` settings given."""
    cfg = train_config.load(CONFIGS / "scratch.yaml")
    ppo = {"privileged_critic": True, **ppo}
    return cfg.replace(n_envs=4, n_workers=1, ppo=dataclasses.replace(cfg.ppo, **ppo))


def test_privileged_columns_are_the_plants_truth_and_the_drawn_robot():
    assert len(PRIVILEGED_TRUTH) == T_D + 1 - T_PITCH  # the names cover the truth columns the env appends
    cfg = _cfg()
    venv = make_vec_env(cfg, seed=3)
    k = cfg.env.action.input_size
    assert venv.observation_space.shape == (k + len(PRIVILEGED),)
    venv.reset()
    tenv = venv.venv
    for _ in range(5):
        x, *_ = venv.step(np.zeros((4, cfg.env.action.output_size), dtype=np.float32))
    truth = tenv.venv.task.plant.truth
    np.testing.assert_allclose(x[:, k:k + T_D + 1 - T_PITCH], truth[:, T_PITCH:T_D + 1].astype(np.float32))
    robot = x[:, k + T_D + 1 - T_PITCH:]
    np.testing.assert_array_equal(robot[:, -1], tenv.latency.astype(np.float32))
    assert np.all(robot[:, 0] > 0) and np.all(robot[:, 2] > 0)  # payload scale, ground friction


@pytest.mark.integration
def test_the_actor_ignores_the_privileged_columns_and_the_critic_uses_them(tmp_path):
    import onnxruntime as ort  # noqa: PLC0415 (onnxruntime: the robot extra, for this test only)

    cfg = _cfg(n_steps=16, batch_size=32)
    venv = VecNormalize(make_vec_env(cfg, seed=1), norm_reward=False)
    model = make_model(cfg, venv, tmp_path / "tb")
    assert isinstance(model.policy, AsymmetricPolicy)
    model.learn(64)  # one update: the actor's weights on the privileged columns get no gradient
    k = cfg.env.action.input_size
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8, k + len(PRIVILEGED))).astype(np.float32)
    other = obs.copy()
    other[:, k:] = rng.normal(size=(8, len(PRIVILEGED)))
    with torch.no_grad():
        a1 = model.policy.get_distribution(torch.as_tensor(obs)).distribution.mean
        a2 = model.policy.get_distribution(torch.as_tensor(other)).distribution.mean
        v1 = model.policy.predict_values(torch.as_tensor(obs))
        v2 = model.policy.predict_values(torch.as_tensor(other))
    torch.testing.assert_close(a1, a2)
    assert not torch.allclose(v1, v2)
    onnx_path, _ = export(model, venv, tmp_path / "export", spec=cfg.env.action, params_digest="x")
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    assert sess.get_inputs()[0].shape[-1] == k
    raw = rng.normal(size=(8, k)).astype(np.float32)
    padded = np.concatenate([raw, np.zeros((8, len(PRIVILEGED)), np.float32)], axis=1)
    with torch.no_grad():
        want = model.policy.get_distribution(torch.as_tensor(venv.normalize_obs(padded))).distribution.mean
    got = np.stack([sess.run(None, {sess.get_inputs()[0].name: raw[i:i + 1]})[0][0] for i in range(8)])
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-4, atol=1e-5)
    venv.close()


def test_a_privileged_critic_is_ppos():
    cfg = train_config.load(CONFIGS / "sac.yaml")
    with pytest.raises(ValueError, match="privileged_critic"):
        cfg.replace(ppo=dataclasses.replace(cfg.ppo, privileged_critic=True))


def test_the_imitation_fit_sees_the_actors_columns_only():
    """DAgger fits the actor through ``actor_forward``: with a privileged critic it must mask as the policy does."""
    cfg = _cfg()
    venv = VecNormalize(make_vec_env(cfg, seed=1), norm_reward=False)
    model = make_model(cfg, venv, Path("/nonexistent/tb"))
    fwd, _ = actor_forward(model)
    k = cfg.env.action.input_size
    x = torch.randn(5, k + len(PRIVILEGED))
    y = x.clone()
    y[:, k:] = torch.randn(5, len(PRIVILEGED))
    with torch.no_grad():
        torch.testing.assert_close(fwd(x), fwd(y))
        torch.testing.assert_close(fwd(x), model.policy.get_distribution(x).distribution.mean)
    venv.close()


def test_a_sensor_only_clone_starts_an_asymmetric_model(tmp_path):
    """``init_from`` a sensor-only model (e2e.yaml's clone) into a privileged-critic one (e2e_rl2.yaml): the actor
    acts exactly as the clone, its statistics on the sensor columns stay the clone's, the privileged ones update."""
    plain = _cfg(privileged_critic=False)
    src_env = VecNormalize(make_vec_env(plain, seed=2), norm_reward=False)
    src_env.reset()
    for _ in range(3):
        src_env.step(np.zeros((4, plain.env.action.output_size), dtype=np.float32))
    src = make_model(plain, src_env, tmp_path / "tb")
    src.save(str(tmp_path / "model.zip"))
    src_env.save(str(tmp_path / "vecnormalize.pkl"))
    k = plain.env.action.input_size
    cfg = _cfg()
    venv = VecNormalize(make_vec_env(cfg, seed=1), norm_reward=False)
    model = make_model(cfg, venv, tmp_path / "tb")
    init_actor(model, venv, tmp_path / "model.zip")
    x = torch.randn(6, k + len(PRIVILEGED))
    with torch.no_grad():
        torch.testing.assert_close(model.policy.get_distribution(x).distribution.mean,
                                   src.policy.get_distribution(x[:, :k]).distribution.mean)
    np.testing.assert_array_equal(venv.obs_rms.mean[:k], src_env.obs_rms.mean)
    venv.reset()
    venv.step(np.zeros((4, cfg.env.action.output_size), dtype=np.float32))
    np.testing.assert_array_equal(venv.obs_rms.mean[:k], src_env.obs_rms.mean)  # frozen
    np.testing.assert_array_equal(venv.obs_rms.var[:k], src_env.obs_rms.var)
    assert np.all(venv.obs_rms.mean[k:] != 0.0) or np.any(venv.obs_rms.var[k:] != 1.0)  # the critic's update
    src_env.close()
    venv.close()


def test_log_std_init_per_output_sets_each_outputs_std_and_refuses_a_wrong_length(tmp_path):
    """``ppo.log_std_init`` as a list: one initial log std per action output (the ``ik`` map's forward acceleration
    explored wider than its corrections); a list that does not match the action is refused before training."""
    stds = (-2.0, -3.5, -3.0, -4.0)
    cfg = _cfg(log_std_init=stds)
    venv = VecNormalize(make_vec_env(cfg, seed=1), norm_reward=False)
    model = make_model(cfg, venv, tmp_path / "tb")
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), stds)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.zeros(1, venv.observation_space.shape[0])).distribution
    np.testing.assert_allclose(dist.stddev.numpy()[0], np.exp(stds), rtol=1e-6)
    with pytest.raises(ValueError, match="3 values for 4 action outputs"):
        make_model(_cfg(log_std_init=(-2.0, -3.0, -3.0)), venv, tmp_path / "tb2")
    venv.close()
    with pytest.raises(ValueError, match="non-empty list"):
        _cfg(log_std_init=())
