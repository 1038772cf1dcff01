"""train/config.py: the typed training config -- unknown keys refused at every level with a did-you-mean, values
type-checked, defaults in the dataclasses, written back and read again to the same config, old layouts read."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from eval import teacher as eval_teacher
from policies.action_map import ActionMapSpec
from policies.learned import RESIDUAL_PATH, metadata_path
from train import config as C
from train import ppo as train_ppo
from train.randomization import EnvSpec, ExtraReward
from train.vec_train import TrainVecEnv

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "train/configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_committed_configs_load_and_round_trip(path, tmp_path):
    cfg = C.load(path)
    C.dump(cfg, tmp_path / "config.yaml")
    assert C.load(tmp_path / "config.yaml") == cfg
    written = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert ("sac" in written) == (cfg.algo == "sac") and ("ppo" in written) == (cfg.algo == "ppo")


@pytest.mark.parametrize("override, message", [
    ("total_timestep=20000", "total_timestep: unknown key; did you mean 'total_timesteps'?"),
    ("sac.gama=0.9", "--set sac.gama=0.9: sac.gama: unknown key; did you mean 'gamma'?"),
    ("env.pushes.rat=1", "--set env.pushes.rat=1: env.pushes.rat: unknown key; did you mean 'rate'?"),
    ("env.config.reward.efort=1", "env.config.reward.efort: unknown key; did you mean 'effort'?"),
    ("seed.x=1", "--set seed.x=1: seed is a value, not a section"),
    ("seed", "expected KEY=VALUE"),
    ("seed=abc", "seed: expected an integer, got str 'abc'"),
    ("total_timesteps=1.5", "total_timesteps: expected an integer, got float 1.5"),
    ("progress=3", "--set progress=3: progress: expected true or false, got int 3"),
    ("algo=sacc", "algo: must be one of ['ppo', 'sac'], got 'sacc' (did you mean 'sac'?)"),
    ("policy.hidden=64", "policy.hidden: expected a list"),
    ("policy.hidden=[64,x]", "policy.hidden[1]: expected an integer"),
    ("env.randomization.motor_friction_scale=[1]", "expected 2 values, got 1"),
    ("env.action.base=lqr", "env.action: base must be one of (None, 'pid', 'ik'), got 'lqr'"),
    ("n_envs=0", "n_envs must be >= 1"),
    ("ppo.lr_final=-1e-5", "lr_final must be >= 0"),
    ("env.config.policy_dt=-1", "env.config: policy_dt must be > 0"),
])
def test_bad_overrides_are_refused_with_one_line(override, message):
    with pytest.raises(C.TrainConfigError) as exc:
        C.load(ROOT / "train/configs/sac.yaml", [override])
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_unknown_keys_in_the_file_are_refused_at_every_level(tmp_path):
    for raw, where in [({"total_timestep": 1}, "total_timestep"), ({"sac": {"gama": 0.9}}, "sac.gama"),
                       ({"env": {"action": {"bse": "pid"}}}, "env.action.bse"),
                       ({"env": {"config": {"commands": {"xdot_mx": 1}}}}, "env.config.commands.xdot_mx")]:
        (tmp_path / "c.yaml").write_text(yaml.safe_dump(raw))
        with pytest.raises(C.TrainConfigError, match=f"^training config {tmp_path / 'c.yaml'}: {where}: unknown key; "
                                                      "did you mean"):
            C.load(tmp_path / "c.yaml")


def test_defaults_live_in_the_dataclasses_and_overrides_are_typed():
    cfg = C.from_dict({}, ["algo=sac", "sac.gamma=0.98", "env.action.base=pid", "env.action.correction=loops",
                           "policy.hidden=[64, 64]", "sac.ent_coef=0.1"])
    assert cfg.sac.gamma == 0.98 and cfg.algo_settings is cfg.sac and cfg.sac.ent_coef == 0.1
    assert cfg.env.action == ActionMapSpec(base="pid", correction="loops") and cfg.policy.hidden == (64, 64)
    assert cfg.ppo == C.PpoSettings() and cfg.dt == 0.005
    assert C.from_dict({"sac": {"learning_starts": 1000.0}}).sac.learning_starts == 1000  # an integral float


def test_lr_final_decays_the_learning_rate_linearly_over_the_run():
    kw = C.PpoSettings(learning_rate=1e-4, lr_final=1e-5).algo_kwargs()
    lr = kw["learning_rate"]  # SB3 calls it with the progress remaining, 1 at the start, 0 at total_timesteps
    assert lr(1.0) == pytest.approx(1e-4) and lr(0.5) == pytest.approx(5.5e-5) and lr(0.0) == pytest.approx(1e-5)
    assert C.PpoSettings(learning_rate=1e-4).algo_kwargs()["learning_rate"] == 1e-4  # None: constant


def test_the_extended_randomisation_draws_the_built_robots_imperfections():
    """``env.randomization.extended``: roller angles, wheel radii and slide friction vary between drawn robots."""
    cfg = C.load(ROOT / "train/configs/e2e_rl2.yaml", ["n_envs=4"])
    assert cfg.env.randomization.extended
    env = TrainVecEnv(cfg.env, 4, seed=5, nthread=1)
    assert "roller_angle_offset" in env.ranges.imperfections() and "slide_friction_scale" in env.ranges.imperfections()
    env.reset(seed=5)
    drawn = [p for p in env.venv.task.plant.params if p != env.nominal]
    env.close()
    assert drawn, "every robot nominal (nominal_p is 0.1: 4 nominal robots in a row is a 1e-4 event)"
    off = np.array([np.subtract(p.roller_angles, env.nominal.roller_angles) for p in drawn])
    assert np.ptp(off) > 0 and np.all(np.abs(off) <= np.radians(1.0) + 1e-12)


def test_the_residual_policys_config_in_the_old_layout_reads_as_the_committed_sac_config(capsys):
    """The provenance in policies/shipped/residual.json was written before the config was typed (algo_kwargs,
    sac_kwargs, the action keys directly under env, dt at the top)."""
    old = json.loads(metadata_path(RESIDUAL_PATH).read_text())["provenance"]["config"]
    # equal in everything a SAC run uses (the unused PPO section of the old file differs from the defaults)
    assert C.to_dict(C.from_dict(old, source="shipped")) == C.to_dict(C.load(ROOT / "train/configs/sac.yaml"))
    note = capsys.readouterr().err
    assert note.count("\n") == 1 and "algo_kwargs -> ppo" in note and "env.base -> env.action.base" in note
    assert "vec_env dropped (retired)" in note
    with pytest.raises(C.TrainConfigError, match="both set"):
        C.from_dict({"sac_kwargs": {"gamma": 0.9}, "sac": {"gamma": 0.9}})


@pytest.mark.parametrize("main", [train_ppo.main, eval_teacher.main], ids=["train.ppo", "eval.teacher"])
def test_a_repeated_set_keeps_every_item(main, capsys):
    """``--set a=1 --set b=2`` is ``--set a=1 b=2``: the first item is not dropped (it was, silently: a
    ``--set seed=2 --set x=y`` run trained seed 1). Both items here are refused, the first one is reported."""
    assert main(["--config", str(ROOT / "train/configs/e2e.yaml"),
                 "--set", "total_timestep=1", "--set", "sac.gama=0.9"]) == 2
    assert "total_timestep: unknown key" in capsys.readouterr().err


def test_extra_reward_penalty_terms():
    """``env.extra_reward``'s tracking terms, by hand: the quadratic ones and the speed error relative to the
    commanded speed (a standing drift against the floor); bad weights are refused."""
    vel = np.array([[0.1, 0.0, 0.2, 0.01], [1.1, 0.0, 0.0, 0.0]])
    cmd = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    xr = ExtraReward(lin_sq=2.0, yaw_sq=0.5, d_sq=10.0)
    np.testing.assert_allclose(xr.penalty(vel, cmd), [2 * 0.01 + 0.5 * 0.04 + 10 * 1e-4, 2 * 0.01])
    rel = ExtraReward(lin_rel=1.0, rel_floor=0.05)
    # the same 0.1 m/s error costs (0.1 / 0.05)^2 = 4 standing and (0.1 / 1.05)^2 at 1 m/s
    np.testing.assert_allclose(rel.penalty(vel, cmd), [4.0, (0.1 / 1.05) ** 2])
    assert rel.tracking and not ExtraReward(du_sq=1.0).tracking
    # settled only: robot 0 calm for 0.5 s of the 1 s asked (its lean is not drift), robot 1 for 2 s; a ceiling
    settled = ExtraReward(lin_rel=1.0, rel_floor=0.05, rel_settle_s=1.0, rel_cap=3.0)
    np.testing.assert_allclose(settled.penalty(vel, cmd, np.array([0.5, 2.0])), [0.0, (0.1 / 1.05) ** 2])
    np.testing.assert_allclose(settled.penalty(vel, cmd, np.array([1.0, 2.0])), [3.0, (0.1 / 1.05) ** 2])
    with pytest.raises(ValueError, match="rel_floor"):
        ExtraReward(rel_floor=0.0)
    with pytest.raises(ValueError, match="lin_rel"):
        ExtraReward(lin_rel=-1.0)
    # the position drift: 5 x (0.2 m)^2 on robot 0; refused without the map's x_int; refused on a map without it
    pos = ExtraReward(pos_sq=5.0)
    np.testing.assert_allclose(pos.penalty(vel, cmd, x_int=np.array([0.2, 0.0])), [0.2, 0.0])
    with pytest.raises(ValueError, match="x_int"):
        pos.penalty(vel, cmd)
    with pytest.raises(ValueError, match="x_int"):
        EnvSpec(extra_reward=pos)
    for bad in ({"rel_settle_s": -1.0}, {"rel_settle_s": math.inf}, {"rel_cap": 0.0}, {"rel_cap": math.nan},
                {"rel_cap": math.inf}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ExtraReward(**bad)
