"""Exported learned policies: parity with the SB3 policy, metadata checks, no torch on the robot side, and the
shipped policy still loading and balancing on the current env."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import odd_gym  # noqa: F401  (registers ODD-v1)
import policies  # noqa: E402
from odd_gym import layout  # noqa: E402
from odd_gym.errors import PolicyMismatchError  # noqa: E402
from odd_gym.params import RobotParams  # noqa: E402
from policies import learned  # noqa: E402
from policies.action_map import ActionMapSpec  # noqa: E402
from policies.pid import CascadePid  # noqa: E402
from train.randomization import EnvSpec

ROOT = Path(__file__).resolve().parent.parent
PREV = layout.OBS_SLICES["prev_action"]


def _train_env(spec):
    """One robot of the training env as an SB3 VecEnv (the spaces SB3 builds a model for)."""
    from train.vec_adapter import Sb3VecEnv  # noqa: PLC0415 (SB3, torch: the fixtures skip without torch)
    from train.vec_train import TrainVecEnv  # noqa: PLC0415 (SB3, torch: the fixtures skip without torch)

    return Sb3VecEnv(TrainVecEnv(spec, 1, seed=0, nthread=1), seed=0)


def _observations(n_random: int = 3000, seed: int = 0) -> np.ndarray:
    """Observations from ODD-v0 rollouts (random actions) plus wide random vectors."""
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo: the robot-side tests here run without it)

    rng = np.random.default_rng(seed)
    env = OddEnv()
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(1000):
        obs, _, term, _, _ = env.step(rng.uniform(-0.3, 0.3, 4))
        rows.append(obs)
        if term:
            obs, _ = env.reset()
    env.close()
    wide = rng.normal(0, 1, (n_random, layout.OBS_SIZE)) * rng.choice([0.1, 1.0, 5.0, 30.0], (n_random, 1))
    wide[:, PREV] = rng.uniform(-1.2, 1.2, (n_random, 4))
    return np.concatenate([np.array(rows), wide]).astype(np.float32)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """An SB3 PPO + VecNormalize with non-trivial weights and statistics, exported with train/export.py."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO  # noqa: PLC0415 (SB3: after the importorskip of torch)
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415 (SB3: after the importorskip)

    from train.export import export  # noqa: PLC0415 (torch, SB3, onnx: after the importorskip)

    torch.manual_seed(0)
    spec = ActionMapSpec(residual_scale=0.05)
    venv = VecNormalize(_train_env(EnvSpec(action=spec)), norm_reward=False)
    model = PPO("MlpPolicy", venv, policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
                                                      activation_fn=torch.nn.Tanh), device="cpu", seed=0)
    with torch.no_grad():  # larger weights than the init, so the test exercises saturation too
        for p in model.policy.parameters():
            p.mul_(3.0)
    obs = _observations()
    venv.obs_rms.mean = obs[:1000].mean(0).astype(np.float64)
    venv.obs_rms.var = obs[:1000].var(0).astype(np.float64) + 1e-3
    out = tmp_path_factory.mktemp("export")
    onnx_path, json_path = export(model, venv, out, dt=0.005, spec=spec, params_digest=RobotParams.default().digest())
    yield SimpleNamespace(model=model, venv=venv, onnx=onnx_path, json=json_path, obs=obs)
    venv.close()


@pytest.fixture(scope="module")
def exported_pid(exported, tmp_path_factory):
    """The same network exported as a correction on top of the tuned PID (``base: pid``)."""
    from train.export import export  # noqa: PLC0415 (torch, SB3, onnx: after the importorskip)

    out = tmp_path_factory.mktemp("export_pid")
    onnx_path, json_path = export(exported.model, exported.venv, out, dt=0.005,
                                  spec=ActionMapSpec(base="pid", residual_scale=0.2),
                                  params_digest=RobotParams.default().digest())
    return SimpleNamespace(onnx=onnx_path, json=json_path)


def test_pid_base_parity_and_composition(exported, exported_pid):
    params = RobotParams.default()
    pol = learned.load(exported_pid.onnx, params, 0.005)
    u, _ = exported.model.predict(exported.venv.normalize_obs(exported.obs), deterministic=True)
    corr = 0.2 * np.clip(u, -1, 1)
    assert np.max(np.abs(pol.act_batch(exported.obs) - np.clip(u, -1, 1))) <= 1e-5  # the graph: the network only
    ref_pid = CascadePid(params, 0.005)
    pol.reset()
    for i in range(0, 1000, 7):  # consecutive env observations: the PID's state evolves the same in both
        want = np.clip(ref_pid.act(exported.obs[i]) + corr[i], -1, 1)
        assert np.max(np.abs(pol.act(exported.obs[i]) - want)) <= 1e-5


def test_forward_correction_parity(exported, tmp_path):
    """A one-output network (``correction: forward``): the graph spreads ``s * u`` over the four wheels."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO  # noqa: PLC0415 (SB3: after the importorskip of torch)
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415 (SB3: after the importorskip)

    from train.export import export  # noqa: PLC0415 (torch, SB3, onnx: after the importorskip)

    torch.manual_seed(1)
    spec = ActionMapSpec(base="pid", residual_scale=0.2, correction="forward")
    venv = VecNormalize(_train_env(EnvSpec(action=spec)), norm_reward=False)
    venv.obs_rms = exported.venv.obs_rms
    model = PPO("MlpPolicy", venv, policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[32, 32])), device="cpu")
    with torch.no_grad():
        for p in model.policy.parameters():
            p.mul_(3.0)
    onnx_path, json_path = export(model, venv, tmp_path, dt=0.005, spec=spec,
                                  params_digest=RobotParams.default().digest())
    assert json.loads(json_path.read_text())["correction"] == "forward"
    u, _ = model.predict(venv.normalize_obs(exported.obs), deterministic=True)
    u = np.clip(u, -1, 1)
    for runtime in ("onnxruntime", "numpy"):
        pol = learned.load(onnx_path, RobotParams.default(), 0.005, runtime=runtime)
        assert np.max(np.abs(pol.act_batch(exported.obs) - u)) <= 1e-5
        ref_pid = CascadePid(RobotParams.default(), 0.005)
        pol.reset()
        for i in range(0, 1000, 7):  # the map spreads s * u over the four wheels, on top of the PID
            want = np.clip(ref_pid.act(exported.obs[i]) + 0.2 * u[i, 0], -1, 1)
            assert np.max(np.abs(pol.act(exported.obs[i]) - want)) <= 1e-5
    venv.close()


@pytest.fixture(scope="module")
def exported_loops(exported, tmp_path_factory):
    """A three-output network (``correction: loops``) exported with its loop scales."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO  # noqa: PLC0415 (SB3: after the importorskip of torch)
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415 (SB3: after the importorskip)

    from train.export import export  # noqa: PLC0415 (torch, SB3, onnx: after the importorskip)

    torch.manual_seed(2)
    spec = ActionMapSpec(base="pid", correction="loops", loop_scale=(0.15, 0.3, 0.3))
    venv = VecNormalize(_train_env(EnvSpec(action=spec)), norm_reward=False)
    venv.obs_rms = exported.venv.obs_rms
    model = PPO("MlpPolicy", venv, policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[32, 32])), device="cpu")
    with torch.no_grad():
        for p in model.policy.parameters():
            p.mul_(3.0)
    out = tmp_path_factory.mktemp("export_loops")
    onnx_path, json_path = export(model, venv, out, dt=0.005, params_digest=RobotParams.default().digest(),
                                  spec=spec)
    yield SimpleNamespace(model=model, venv=venv, onnx=onnx_path, json=json_path)
    venv.close()


def test_loops_correction_parity_and_composition(exported, exported_loops):
    """The graph outputs clip(u); the loader's map passes loop_scale * u ([rad, m/s, m/s]) into the PID's loops,
    the same as the training env's map."""
    from train.vec_train import TrainVecEnv  # noqa: PLC0415 (SB3, torch: the fixtures skip without torch)

    params = RobotParams.default()
    meta = json.loads(exported_loops.json.read_text())
    assert meta["correction"] == "loops" and meta["loop_scale"] == [0.15, 0.3, 0.3]
    u, _ = exported_loops.model.predict(exported_loops.venv.normalize_obs(exported.obs), deterministic=True)
    want = np.array([0.15, 0.3, 0.3]) * np.clip(u, -1, 1)
    for runtime in ("onnxruntime", "numpy"):
        pol = learned.load(exported_loops.onnx, params, 0.005, runtime=runtime)
        assert np.max(np.abs(pol.act_batch(exported.obs) - np.clip(u, -1, 1))) <= 1e-5
    env = TrainVecEnv(EnvSpec(action=ActionMapSpec(base="pid", correction="loops")), 1, seed=0, nthread=1)
    ref_pid, amap = CascadePid(params, 0.005), env.amap  # the training env's own map (one row)
    pol.reset()
    for i in range(0, 1000, 7):  # consecutive env observations: the PID's state evolves the same in all three
        a = pol.act(exported.obs[i])
        np.testing.assert_allclose(a, ref_pid.act(exported.obs[i], correction=want[i]), atol=1e-5)
        np.testing.assert_allclose(a, amap(u[i:i + 1], exported.obs[i:i + 1])[0], atol=1e-5)


def test_loops_correction_refuses_other_loop_inputs(exported_loops, tmp_path):
    meta = json.loads(exported_loops.json.read_text())
    meta["correction_names"] = ["pitch_ref", "xdot", "ddot"]
    shutil.copy(exported_loops.onnx, tmp_path / "p.onnx")
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="loop inputs"):
        learned.load(tmp_path / "p.onnx", RobotParams.default(), 0.005)


def test_pid_base_refuses_other_gains(exported_pid, tmp_path):
    dst = tmp_path / "p.onnx"
    shutil.copy(exported_pid.onnx, dst)
    meta = json.loads(exported_pid.json.read_text())
    meta["base_gains_sha256"] = "0" * 64
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="PID gains"):
        policies.make(str(dst), SimpleNamespace(params=RobotParams.default(), dt=0.005))


def _sb3_action(model, venv, obs: np.ndarray, residual_scale: float) -> tuple[np.ndarray, np.ndarray]:
    u, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    u = np.clip(u, -1, 1)
    return u, np.clip(obs[:, PREV] + residual_scale * u, -1, 1)


@pytest.mark.parametrize("runtime", ["onnxruntime", "numpy"])
def test_parity_with_sb3(exported, runtime):
    pol = learned.load(exported.onnx, RobotParams.default(), 0.005, runtime=runtime)
    u, ref = _sb3_action(exported.model, exported.venv, exported.obs, 0.05)
    got = pol.act_batch(exported.obs)
    assert got.shape == ref.shape == (len(exported.obs), 4)
    assert np.max(np.abs(got - u)) <= 1e-5
    # the single-observation path of the Policy protocol too
    for i in range(0, len(exported.obs), 397):
        assert np.max(np.abs(pol.act(exported.obs[i]) - ref[i])) <= 1e-5


def _edited(exported, tmp_path, **changes) -> Path:
    dst = tmp_path / "p.onnx"
    shutil.copy(exported.onnx, dst)
    meta = json.loads(exported.json.read_text())
    meta.update(changes)
    (tmp_path / "p.json").write_text(json.dumps(meta))
    return dst


@pytest.mark.parametrize("changes, words", [
    ({"obs_version": "odd-obs-v0"}, "observation version"),
    ({"obs_size": 21}, "observation size"),
    ({"dt": 0.01}, "control period"),
    ({"action_mode": "current"}, "action mode"),
    ({"params_digest": "0123456789abcdef"}, "robot parameters"),
])
def test_mismatch_is_refused(exported, tmp_path, changes, words):
    path = _edited(exported, tmp_path, **changes)
    env = SimpleNamespace(params=RobotParams.default(), dt=0.005)
    with pytest.raises(PolicyMismatchError, match=words):
        policies.make(str(path), env)


def test_other_robot_refused_unless_allowed(exported):
    heavy = RobotParams.default().replace(payload_mass=4.0)
    env = SimpleNamespace(params=heavy, dt=0.005)
    with pytest.raises(PolicyMismatchError, match="allow_param_mismatch"):
        policies.make(str(exported.onnx), env)
    with pytest.warns(UserWarning, match="allowed"):
        pol = policies.make(str(exported.onnx), env, allow_param_mismatch=True)
    assert pol.act(exported.obs[0]).shape == (4,)
    with pytest.raises(PolicyMismatchError):  # the wrong control period is never allowed
        policies.make(str(exported.onnx), SimpleNamespace(params=heavy, dt=0.01), allow_param_mismatch=True)


def test_missing_metadata_refused(exported, tmp_path):
    dst = tmp_path / "lonely.onnx"
    shutil.copy(exported.onnx, dst)
    with pytest.raises(PolicyMismatchError, match="metadata"):
        policies.make(str(dst), SimpleNamespace(params=RobotParams.default(), dt=0.005))


def test_loading_imports_no_torch():
    code = (
        "import sys, policies, policies.learned\n"
        "from types import SimpleNamespace\n"
        "from odd_gym.params import RobotParams\n"
        "p = policies.make('learned', SimpleNamespace(params=RobotParams.default(), dt=0.005))\n"
        "import numpy as np; p.act(np.zeros(22, np.float32))\n"
        "bad = [m for m in ('torch', 'stable_baselines3', 'mujoco') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------------------------------------
# The shipped policy
# ---------------------------------------------------------------------------------------------
def test_residual_policy_gives_the_recorded_actions():
    """``tests/data/residual_actions.npz``: 2 closed-loop episodes x 500 steps (a stand and a drive, each with a push
    at step 150) recorded on 2026-12-15 with the residual policy (shipped as ``learned`` until the end-to-end one
    replaced it; now ``policies/shipped/residual.onnx``) as it was before the action map got one owner (format
    odd-policy-v1, the loops tail inside the graph). The upgraded file (v2: the network only, the map in
    policies/action_map.py) must give the same actions on the same observation sequence, with either runtime."""
    rec = np.load(ROOT / "tests/data/residual_actions.npz")
    pid = CascadePid(RobotParams.default(), 0.005)
    for runtime in ("onnxruntime", "numpy"):
        pol = learned.load(learned.RESIDUAL_PATH, RobotParams.default(), 0.005, runtime=runtime)
        got, pid_a = [], []
        for i, o in enumerate(rec["obs"]):
            if i == 0 or rec["episode"][i] != rec["episode"][i - 1]:
                pol.reset()
                pid.reset()
            got.append(pol.act(o))
            pid_a.append(pid.act(o))
        np.testing.assert_allclose(np.array(got), rec["action"], atol=1e-6, rtol=0)
    assert np.max(np.abs(np.array(pid_a) - rec["action"])) > 0.1  # the correction matters on this sequence


def test_shipped_policy_gives_the_recorded_actions():
    """``tests/data/learned_actions.npz``: 2 closed-loop episodes x 500 steps of the shipped end-to-end policy (a
    stand with a 12 N s push along +y at step 150, a drive of all four commands with a 10 N s push along +x),
    recorded on 2026-12-15 with onnxruntime by ``tools/record_policy_actions.py``. The same observation sequence
    must give the same actions with either runtime: the graph, and the state the policy keeps (the ik map's forward
    speed and its extra inputs)."""
    rec = np.load(ROOT / "tests/data/learned_actions.npz")
    for runtime in ("onnxruntime", "numpy"):
        pol = learned.load(learned.SHIPPED_PATH, RobotParams.default(), 0.005, runtime=runtime)
        got = []
        for i, o in enumerate(rec["obs"]):
            if i == 0 or rec["episode"][i] != rec["episode"][i - 1]:
                pol.reset()
            got.append(pol.act(o))
        np.testing.assert_allclose(np.array(got), rec["action"], atol=1e-5, rtol=0)
    meta = learned.load_metadata(learned.SHIPPED_PATH)
    assert meta["base"] == "ik" and meta["input_size"] == layout.OBS_SIZE + len(meta["inputs"])


def test_v1_file_is_refused_with_the_upgrade_command_and_upgrades_to_the_same_actions(exported_loops, tmp_path):
    """A v1 file (the map's stateless tail inside the graph, output "action") is refused with the command that
    upgrades it; ``train.export.upgrade_v1`` strips the tail and gives the same actions through the shared map."""
    import onnx  # noqa: PLC0415 (onnx: the train extra, the fixture skips without torch)
    from onnx import helper, numpy_helper  # noqa: PLC0415 (onnx: the fixture skips without torch)

    from train.export import upgrade_v1  # noqa: PLC0415 (torch, SB3, onnx: the fixture skips without torch)

    meta = json.loads(exported_loops.json.read_text())
    model = onnx.load(str(exported_loops.onnx))  # make a v1 file: append the v1 builder's loops tail
    model.graph.initializer.append(numpy_helper.from_array(np.array([[0.15, 0.3, 0.3]], np.float32), "loop_scale"))
    model.graph.node.append(helper.make_node("Mul", ["u", "loop_scale"], ["action"]))
    del model.graph.output[:]
    model.graph.output.append(helper.make_tensor_value_info("action", onnx.TensorProto.FLOAT, ["N", 3]))
    onnx.save(model, str(tmp_path / "old.onnx"))
    (tmp_path / "old.json").write_text(json.dumps(dict(meta, format="odd-policy-v1", output="action")))
    with pytest.raises(PolicyMismatchError, match="python -m train.export --upgrade"):
        learned.load(tmp_path / "old.onnx", RobotParams.default(), 0.005)
    onnx_path, _ = upgrade_v1(tmp_path / "old.onnx", tmp_path / "new")
    new = learned.load(onnx_path, RobotParams.default(), 0.005, runtime="numpy")
    ref = learned.load(exported_loops.onnx, RobotParams.default(), 0.005, runtime="numpy")
    obs = _observations(n_random=0)[:200]
    for o in obs:
        np.testing.assert_allclose(new.act(o), ref.act(o), atol=1e-7)


def test_graph_output_width_must_match_the_map(exported_loops, tmp_path):
    meta = json.loads(exported_loops.json.read_text())
    shutil.copy(exported_loops.onnx, tmp_path / "p.onnx")
    (tmp_path / "p.json").write_text(json.dumps(dict(meta, base=None, correction="full", output_size=4,
                                                     loop_scale=None, correction_names=None)))
    with pytest.raises(PolicyMismatchError, match="3 outputs"):
        learned.load(tmp_path / "p.onnx", RobotParams.default(), 0.005)


@pytest.mark.parametrize("path", [learned.SHIPPED_PATH, learned.SCRATCH_PATH], ids=["learned", "scratch"])
def test_shipped_metadata_matches_current_env(path):
    meta = learned.load_metadata(path)
    assert meta["obs_version"] == layout.OBS_VERSION
    assert meta["obs_names"] == list(layout.OBS_NAMES)
    assert meta["params_digest"] == RobotParams.default().digest()
    assert meta["provenance"]["seed"] is not None and meta["provenance"]["git"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == meta["onnx_sha256"]


@pytest.mark.parametrize("name", ["learned", "scratch"])
def test_shipped_policy_balances(name):
    """Loads through policies.make(name, env) and stands, then drives, for a few seconds without falling."""
    import gymnasium as gym  # noqa: PLC0415 (the sim extra: the robot-side tests here run without it)

    env = gym.make("ODD-v1")
    pol = policies.make(name, env)
    assert name in policies.NAMES
    for seed, cmd in ((0, [0.0, 0.0, 0.0, 0.0]), (1, [0.3, 0.0, 0.0, 0.0]), (2, [0.0, 0.2, 0.5, 0.0])):
        obs, _ = env.reset(seed=seed, options={"command": np.array(cmd), "pitch": 0.03})
        pol.reset()
        pitches = []
        for _ in range(600):  # 3 s
            obs, _, terminated, truncated, info = env.step(pol.act(obs))
            assert not terminated, f"fell at t={info['time']:.2f} s with command {cmd}"
            pitches.append(info["pitch"])
        assert np.sqrt(np.mean(np.square(pitches[200:]))) < 0.1
        if cmd[0]:
            assert abs(info["body_velocity"][0] - cmd[0]) < 0.15
    env.close()


def test_decimation_holds_the_graph_output(exported_loops, tmp_path):
    """metadata ``decimation`` k: the graph runs on every k-th call, its output is held between (the PID still acts
    every call), and reset() starts a new count."""
    meta = json.loads(exported_loops.json.read_text())
    meta["decimation"] = 3
    shutil.copy(exported_loops.onnx, tmp_path / "p.onnx")
    (tmp_path / "p.json").write_text(json.dumps(meta))
    pol = learned.load(tmp_path / "p.onnx", RobotParams.default(), 0.005, runtime="numpy")
    calls = []
    real = pol.act_batch
    pol.act_batch = lambda o: calls.append(1) or real(o)
    obs = _observations(n_random=0)[:7]
    for o in obs:
        pol.act(o)
    assert len(calls) == 3  # calls 0, 3, 6
    pol.reset()
    pol.act(obs[0])
    assert len(calls) == 4
    meta["decimation"] = 0
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="decimation"):
        learned.load(tmp_path / "p.onnx", RobotParams.default(), 0.005)
