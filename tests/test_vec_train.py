"""The vectorised training env (train/vec_train.py), the ik action map and its inputs, and the PID teacher
(train/teacher.py): the training features leave the env's own streams alone, the episode bookkeeping is SB3's, the
teacher driving the ik map is the tuned PID, and an exported ik policy acts as it did in training."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from odd_gym import layout
from odd_gym.env import OddEnv
from odd_gym.kinematics import wheel_rates
from odd_gym.params import RobotParams
from odd_gym.vector_env import OddVectorEnv
from policies import learned
from policies.action_map import INPUT_NAMES, ActionMapSpec
from policies.pid import CascadePid
from train.randomization import Curriculum, EnvSpec, ExtraReward, Pushes, TrainRandomization
from train.teacher import PidTeacher, Reflex, invert_cubic
from train.vec_train import TrainVecEnv

P = RobotParams.default()
IK = ActionMapSpec(base="ik", inputs=INPUT_NAMES)
S = layout.OBS_SLICES
PREV = S["prev_action"]
QUIET = dict(randomization=TrainRandomization(enabled=False), pushes=Pushes(enabled=False),
             curriculum=Curriculum(start=1.0))


def test_ik_map_is_its_formula_and_one_row_is_the_loaders_map():
    rng = np.random.default_rng(1)
    n, dt = 5, 0.005
    bm = IK.build_batch(P, dt, n)
    single = [IK.build(P, dt) for _ in range(n)]
    v = np.zeros(n)
    for _ in range(30):
        obs = rng.normal(0, 0.3, (n, layout.OBS_SIZE))
        obs[:, S["spacing"]] = rng.uniform(0.25, 0.45, (n, 1))
        u = rng.uniform(-1.3, 1.3, (n, 4))
        x = bm.inputs(obs)
        a = bm(u, obs)
        uc = np.clip(u, -1, 1)
        v = np.clip(v + 40.0 * uc[:, 0] * dt, -2.0, 2.0)
        for r in range(n):
            c = obs[r, S["command"]]
            body = [v[r], c[1] + 0.3 * uc[r, 1], c[2] + 1.0 * uc[r, 2], c[3] + 0.6 * uc[r, 3]]
            want = np.clip((wheel_rates(body, obs[r, S["spacing"].start], P.wheel_radius, P.wheel_spacing,
                                        P.roller_angles) - obs[r, S["gyro"].start + 1]) / layout.WHEEL_SPEED_SCALE,
                           -1, 1)
            np.testing.assert_allclose(a[r], want, atol=1e-12)
            np.testing.assert_allclose(single[r].inputs(obs[r]), x[r], atol=1e-12)
            np.testing.assert_allclose(single[r](u[r], obs[r]), a[r], atol=1e-12)
    assert x.shape == (n, layout.OBS_SIZE + 4)


@pytest.mark.parametrize("kw, words", [
    ({"base": "ik", "residual_scale": 0.1}, "neither"),
    ({"base": "ik", "ik_scale": (40.0, 0.3)}, "ik_scale"),
    ({"inputs": ("v_cmd",)}, "needs base: ik"),
    ({"inputs": ("speed",)}, "unknown inputs"),
    ({"base": "pid", "inputs": ("x_int",)}, "PID base"),
])
def test_bad_ik_settings_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        ActionMapSpec(**kw)


def test_ik_metadata_round_trip():
    spec = ActionMapSpec(base="ik", ik_scale=(30.0, 0.2, 0.5, 0.4), v_max=1.5, inputs=("x_int", "d_err"))
    assert ActionMapSpec.from_metadata(spec.to_metadata()) == spec
    assert spec.input_size == layout.OBS_SIZE + 2


def test_invert_cubic():
    u = np.linspace(-1.0, 1.0, 41)
    np.testing.assert_allclose(invert_cubic(0.3 * u + 2.2 * u**3, 0.3, 2.2), u, atol=1e-12)
    np.testing.assert_allclose(invert_cubic(0.3 * u, 0.3, 0.0), u, atol=1e-15)


@pytest.mark.parametrize("spec", [IK, ActionMapSpec(base="ik", ik_scale=(20.0, 0.3, 1.0, 0.3),
                                                    ik_cubic=(60.0, 0.0, 0.0, 2.2), inputs=INPUT_NAMES)])
def test_teacher_driving_the_ik_map_is_the_tuned_pid(spec):
    env = OddEnv()
    bm = spec.build_batch(P, env.dt, 1)
    teacher = PidTeacher(bm, P)
    pid = CascadePid(P, env.dt)
    obs, _ = env.reset(seed=3)
    env.unwrapped.set_command([0.3, 0.2, 0.5, 0.02])
    worst = 0.0
    for k in range(800):
        if k == 300:
            env.unwrapped.push([6.0, 3.0], 0.02)
        if k == 500:
            env.unwrapped.set_command([-0.4, -0.1, -0.8, -0.03])
        a_pid = pid.act(obs)
        x = bm.inputs(obs[None])
        a = bm(teacher.label(x), obs[None])[0]
        worst = max(worst, float(np.abs(a - a_pid).max()))
        obs, _, term, _, _ = env.step(a)
        assert not term
    assert worst < 1e-12


def test_reflex_acts_outside_its_dead_zones_only():
    spec = ActionMapSpec(base="ik", ik_scale=(20.0, 0.3, 1.0, 0.3), ik_cubic=(60.0, 0.0, 0.0, 2.2), inputs=INPUT_NAMES)
    bm = spec.build_batch(P, 0.005, 3)
    plain = PidTeacher(bm, P)
    reflex = PidTeacher(bm, P, reflex=Reflex(rate_gain=20.0, accel_gain=0.05, limit=2.0))
    obs = np.zeros((3, layout.OBS_SIZE))
    obs[:, S["spacing"]] = 0.32
    obs[:, S["accel"].start + 2] = 9.81
    obs[1, S["spacing_rate"]] = -0.5  # a squeeze: spread the groups
    obs[2, S["accel"].start + 1] = 40.0  # a lateral push seen by the accelerometer
    x = bm.inputs(obs)
    u0, u1 = plain.label(x), reflex.label(x)
    np.testing.assert_allclose(u1[0], u0[0])
    c = lambda u: 0.3 * u + 2.2 * u**3  # noqa: E731
    assert c(u1[1, 3]) - c(u0[1, 3]) == pytest.approx(min(2.0, 20.0 * 0.4), abs=1e-9)
    assert c(u1[2, 3]) - c(u0[2, 3]) == pytest.approx(0.05 * 35.0, abs=1e-9)


def _spec(**kw) -> EnvSpec:
    return dataclasses.replace(EnvSpec(action=ActionMapSpec()), **{**QUIET, **kw})


def test_quiet_train_env_is_the_vector_env():
    """No randomisation, no pushes, direct map: robot i is robot i of OddVectorEnv under the same actions."""
    n = 3
    tenv = TrainVecEnv(_spec(), n, seed=0, nthread=1)
    ref = OddVectorEnv(n, autoreset_mode="SameStep", max_episode_steps=None, nthread=1)
    x, _ = tenv.reset(seed=11)
    o, _ = ref.reset(seed=11)
    np.testing.assert_array_equal(x, o)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-0.05, 0.05, (n, 4))
        x, r, *_ = tenv.step(a)
        o, r_ref, *_ = ref.step(a)
        np.testing.assert_allclose(x, o, atol=1e-6)
        np.testing.assert_allclose(r, r_ref, atol=1e-12)


def test_pushes_and_robots_draw_from_their_own_streams():
    """The commands drawn (the env's own stream) are the same with and without pushes and randomised robots (the
    spacing rate's is zeroed near an end stop, which depends on the motion: left out)."""
    n, steps = 4, 900
    cmds = []
    for spec in (_spec(), _spec(randomization=TrainRandomization(resample_steps=100),
                                pushes=Pushes(rate=5.0, min_impulse=1.0, max_impulse=2.0))):
        tenv = TrainVecEnv(dataclasses.replace(spec, action=IK), n, seed=0, nthread=1)
        bm = tenv.amap
        teacher = PidTeacher(bm, P)
        x, _ = tenv.reset(seed=5)
        seen = []
        for _ in range(steps):
            x, _, term, trunc, info = tenv.step(teacher.label(x))
            if (term | trunc).any():
                teacher.reset(np.flatnonzero(term | trunc))
            seen.append(x[:, S["command"]].copy())
        cmds.append(np.array(seen))
        if spec.pushes.enabled:
            assert tenv.latency.dtype == bool
    np.testing.assert_array_equal(cmds[0][..., :3], cmds[1][..., :3])


def test_episode_ends_reset_at_once_with_terminal_inputs():
    spec = _spec(max_episode_steps=25, action=IK)
    tenv = TrainVecEnv(spec, 2, seed=0, nthread=1)
    x, _ = tenv.reset(seed=0)
    teacher = PidTeacher(tenv.amap, P)
    for _ in range(25):
        x, r, term, trunc, info = tenv.step(teacher.label(x))
    assert trunc.all() and not term.any() and info["_final_obs"].all()
    assert info["final_obs"][0].shape == x[0].shape and info["final_obs"][0][layout.OBS_SIZE] != 0.0
    np.testing.assert_array_equal(x[:, layout.OBS_SIZE], 0.0)  # v_cmd of the new episodes: the map was reset
    np.testing.assert_array_equal(x[:, PREV], 0.0)


def test_the_settled_drift_term_waits_for_calm():
    """``extra_reward.rel_settle_s``: after a reset (and a push or a new command) the relative drift term counts
    nothing for rel_settle_s seconds, then it does; the env's own reward is the same either way."""
    settle = 0.25
    xr = ExtraReward(lin_rel=1.0, rel_settle_s=settle)
    a_env = TrainVecEnv(_spec(extra_reward=xr), 2, seed=0, nthread=1)
    b_env = TrainVecEnv(_spec(), 2, seed=0, nthread=1)
    a_env.reset(seed=3)
    b_env.reset(seed=3)
    act = np.full((2, 4), 0.03)  # a wrong command: the speed error is never zero
    quiet = round(settle / a_env.dt)
    for k in range(quiet + 20):
        _, ra, *_ = a_env.step(act)
        _, rb, *_ = b_env.step(act)
        if k < quiet - 1:
            np.testing.assert_array_equal(ra, rb)
    assert (ra < rb).all()
    np.testing.assert_allclose(a_env._calm, (quiet + 19) * a_env.dt)  # the first step saw the episode's command


def test_decimation_holds_the_output_and_averages_the_reward():
    spec = _spec(decimation=3)
    tenv = TrainVecEnv(spec, 2, seed=0, nthread=1)
    ref = OddVectorEnv(2, autoreset_mode="SameStep", max_episode_steps=None, nthread=1)
    tenv.reset(seed=2)
    ref.reset(seed=2)
    a = np.full((2, 4), 0.02)
    x, r, *_ = tenv.step(a)
    rs = [ref.step(a)[1] for _ in range(3)]
    np.testing.assert_allclose(r, np.mean(rs, axis=0), atol=1e-12)


def test_sb3_ppo_runs_on_it_and_exported_policy_acts_as_in_training(tmp_path):
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO  # noqa: PLC0415 (the train extra, after its importorskip)
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415 (same)

    from train.export import export  # noqa: PLC0415 (loads torch: after its importorskip)
    from train.vec_adapter import Sb3VecEnv  # noqa: PLC0415 (loads SB3: same)

    spec = dataclasses.replace(EnvSpec(action=IK), **QUIET)
    venv = VecNormalize(Sb3VecEnv(TrainVecEnv(spec, 4, seed=0, nthread=1), seed=0), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu", seed=0,
                policy_kwargs={"net_arch": [32], "activation_fn": torch.nn.Tanh})
    model.learn(256)
    onnx_path, _ = export(model, venv, tmp_path, dt=0.005, spec=IK, params_digest=P.digest())
    pol = learned.load(onnx_path, P, 0.005)
    # one robot of the training env, driven by the SB3 model: the loaded policy gives the actions the env applied
    # (the next observation's previous action is the commanded one)
    tenv = TrainVecEnv(spec, 1, seed=0, nthread=1)
    x, _ = tenv.reset(seed=9)
    pol.reset()
    for _ in range(100):
        a_loaded = pol.act(x[0, :layout.OBS_SIZE])
        u = model.predict(venv.normalize_obs(x), deterministic=True)[0]
        x, _, term, trunc, _ = tenv.step(u)
        assert not (term | trunc).any()
        np.testing.assert_allclose(a_loaded, x[0, PREV], atol=2e-5)
    venv.close()


@pytest.mark.integration
def test_imitation_only_run_writes_and_exports_an_ik_policy(tmp_path):
    """``train.ppo`` with imitation and ``total_timesteps: 0``: DAgger rounds logged, the clone exported with the ik
    map and its inputs in the metadata, loadable without torch-side state."""
    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "run"
    args = [sys.executable, "-m", "train.ppo", "--config", str(root / "train/configs/e2e.yaml"), "--out", str(out),
            "--no-final-eval", "--set", "total_timesteps=0", "n_envs=4", "imitation.iterations=2",
            "imitation.steps=40", "imitation.gradient_steps=5", "imitation.batch_size=64", "policy.hidden=[16,16]",
            "eval_every=0", "progress=false"]
    r = subprocess.run(args, cwd=root, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, MUJOCO_GL="osmesa", OMP_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    rows = (out / "imitation.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("round,beta,samples")
    meta = json.loads((out / "export" / "learned.json").read_text())
    assert meta["base"] == "ik" and meta["inputs"] == list(INPUT_NAMES)
    assert meta["input_size"] == layout.OBS_SIZE + 4 and meta["provenance"]["timesteps"] == 0
    pol = learned.load(out / "export" / "learned.onnx", P, 0.005, runtime="numpy")
    pol.reset()
    a = pol.act(np.zeros(layout.OBS_SIZE, dtype=np.float32))
    assert a.shape == (4,) and np.all(np.abs(a) <= 1.0)
