"""``python -m train.reward_terms``: the per-term means of a model's reward on a training distribution."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from train import config as train_config  # noqa: E402
from train import reward_terms  # noqa: E402
from train.ppo import make_model  # noqa: E402
from train.vec_env import make_vec_env  # noqa: E402

CONFIGS = Path(train_config.__file__).parent / "configs"


def test_missing_model_is_one_line_exit_2(tmp_path, capsys):
    assert reward_terms.main([str(tmp_path / "nope.zip"), "--config", str(CONFIGS / "e2e_rl2.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not found" in err


@pytest.mark.parametrize("privileged", [pytest.param(False, marks=pytest.mark.integration), True])
def test_terms_add_up_to_the_reward(tmp_path, capsys, privileged):
    cfg = train_config.load(CONFIGS / "e2e_rl2.yaml", ["n_envs=2", "n_workers=1"])
    cfg = cfg.replace(ppo=dataclasses.replace(cfg.ppo, privileged_critic=privileged))
    venv = VecNormalize(make_vec_env(cfg, seed=1), norm_reward=False)
    venv.reset()
    model = make_model(cfg, venv, tmp_path / "tb")
    model.save(str(tmp_path / "model.zip"))
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    venv.close()
    row = reward_terms.measure(tmp_path / "model.zip", tmp_path / "vecnormalize.pkl", cfg, steps=20, seed=3)
    parts = sum(v for k, v in row.items() if k not in ("reward", "ends / robot-min"))
    assert row["reward"] == pytest.approx(parts, abs=1e-9)
    assert row["alive"] > 0 and row["energy"] <= 0 and row["ends / robot-min"] >= 0
    assert reward_terms.main([str(tmp_path / "model.zip"), "--config", str(CONFIGS / "e2e_rl2.yaml"),
                              "--robots", "2", "--steps", "5"]) == 0
    assert "track_xdot" in capsys.readouterr().out
