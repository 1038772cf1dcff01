"""train.ppo: a tiny run writes its folder (config, seed, git revision, checkpoints, final model, export); a run
killed after a checkpoint resumes from it and loses at most one checkpoint interval; Ctrl-C saves (SAC: with the
replay buffer) and says how to resume; a config typo is refused before anything trains; VecNormalize discounts
with the running algorithm's gamma."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from policies.action_map import ActionMapSpec  # noqa: E402
from train import checkpoints  # noqa: E402
from train import config as train_config  # noqa: E402
from train.ppo import StopRequest, TrainCallback, latest_checkpoint, make_model, make_normalizer  # noqa: E402
from train.randomization import EnvSpec, Pushes, TrainRandomization  # noqa: E402
from train.vec_adapter import Sb3VecEnv  # noqa: E402
from train.vec_env import make_vec_env  # noqa: E402
from train.vec_train import TrainVecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TINY = ["n_envs=4", "ppo.n_steps=64", "ppo.batch_size=128",
        "ppo.n_epochs=2", "policy.hidden=[32,32]", "ppo.vf_hidden=[32,32]", "eval_every=0",
        "progress=false", "final_eval.seeds=0"]
TINY_SAC = ["n_envs=2", "policy.hidden=[32,32]", "eval_every=0", "progress=false",
            "sac.buffer_size=20000", "sac.batch_size=64", "sac.learning_starts=100", "sac.train_freq=4",
            "sac.gradient_steps=1", "final_eval.seeds=0"]


def _train(out: Path, *extra: str, resume: bool = False, config: str = "ppo", tiny: list[str] = TINY,
           **kw) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL="osmesa", OMP_NUM_THREADS="1")
    args = ([sys.executable, "-m", "train.ppo", "--resume", str(out), "--no-final-eval"] if resume else
            [sys.executable, "-m", "train.ppo", "--config", str(ROOT / f"train/configs/{config}.yaml"), "--out",
             str(out), "--no-final-eval", "--set", *tiny, *extra])
    return subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _steps(p: Path) -> int:
    return int(p.stem.split("_")[-1])


@pytest.mark.integration
def test_tiny_run_writes_its_folder(tmp_path):
    out = tmp_path / "run"
    p = _train(out, "total_timesteps=2048", "checkpoint_every=1024")
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-3000:]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 1 and meta["git"] and meta["timesteps"] >= 2048 and meta["train_wall_s"] > 0
    assert (out / "config.yaml").is_file() and (out / "tb").is_dir()
    assert sorted(_steps(c) for c in (out / "checkpoints").glob("model_*.zip")) == [1024, 2048]
    assert (out / "checkpoints" / "vecnormalize_1024.pkl").is_file()
    assert (out / "final" / "model.zip").is_file() and (out / "final" / "vecnormalize.pkl").is_file()
    meta_x = json.loads((out / "export" / "learned.json").read_text())
    assert meta_x["provenance"]["seed"] == 1 and (out / "export" / "learned.onnx").is_file()
    written = train_config.load_run(out)  # the resolved config, typed, every value
    assert written == train_config.load(ROOT / "train/configs/ppo.yaml", [*TINY, "total_timesteps=2048",
                                                                          "checkpoint_every=1024"])
    assert "sac" not in yaml.safe_load((out / "config.yaml").read_text())  # only the running algorithm's section


@pytest.mark.integration
def test_kill_and_resume_loses_at_most_one_interval(tmp_path):
    out = tmp_path / "run"
    interval, total = 1024, 8192
    p = _train(out, f"total_timesteps={total}", f"checkpoint_every={interval}", start_new_session=True)
    deadline = time.time() + 240
    try:
        while not list((out / "checkpoints").glob("model_*.zip")):
            assert p.poll() is None, p.communicate()[1][-3000:]
            assert time.time() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        time.sleep(1.5)  # let it run on past the first checkpoint
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # its own session: the process and nothing else
        p.wait(timeout=30)
    reached = json.loads((out / "progress.json").read_text())["timesteps"]
    assert reached < total, "the run finished before it was killed; make it longer"
    last = max(_steps(c) for c in (out / "checkpoints").glob("model_*.zip"))
    assert reached - last <= interval, (reached, last)

    r = _train(out, resume=True)
    _, err = r.communicate(timeout=240)
    assert r.returncode == 0, err[-3000:]
    assert f"from model_{last}.zip ({last} steps" in err
    meta = json.loads((out / "meta.json").read_text())
    assert meta["timesteps"] >= total and len(meta["resumed"]) == 1
    assert (out / "export" / "learned.onnx").is_file()


def test_resume_ignores_a_checkpoint_cut_off_while_saving(tmp_path):
    """A kill during ``model.save`` leaves a partial file; resume must take the last complete one."""
    d = tmp_path / "checkpoints"
    d.mkdir()
    for name in ("model_1024.zip", "model_2048.zip", "partial_3072.zip", "vecnormalize_3072.pkl"):
        (d / name).write_bytes(b"x")
    assert latest_checkpoint(tmp_path) == d / "model_2048.zip"


def test_decision_holds_for_decimation_env_steps():
    """TrainVecEnv(decimation=k), PID base: one step() advances the env k steps (the reward is their mean); 0 is
    refused."""
    kw = dict(action=ActionMapSpec(base="pid", correction="loops"), randomization=TrainRandomization(enabled=False),
              pushes=Pushes(enabled=False))
    env = TrainVecEnv(EnvSpec(decimation=3, **kw), 1, seed=0, nthread=1)
    env.reset(seed=0)
    t0 = env.venv.task.time[0]
    env.step(np.zeros((1, 3)))
    assert env._steps[0] == 3 and abs(env.venv.task.time[0] - t0 - 3 * env.dt) < 1e-9
    with pytest.raises(ValueError, match="decimation"):
        EnvSpec(decimation=0, **kw)


@pytest.mark.integration
def test_python_m_train_is_the_training_command():
    """``python -m train`` (named for what it does: imitation, PPO or SAC) is ``python -m train.ppo``."""
    r = subprocess.run([sys.executable, "-m", "train", "--help"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("usage: python -m train ") and "--config" in r.stdout and "--resume" in r.stdout


@pytest.mark.integration
def test_a_config_typo_is_refused_before_training(tmp_path):
    """``--set total_timestep=20000`` (a missing s) used to train the full run silently."""
    out = tmp_path / "run"
    p = _train(out, "total_timestep=20000")
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2
    assert err.strip().splitlines() == [
        "train.ppo: --set total_timestep=20000: total_timestep: unknown key; did you mean 'total_timesteps'?"]
    assert not out.exists()


def test_vecnormalize_discounts_with_the_running_algorithms_gamma():
    for algo in ("ppo", "sac"):
        cfg = train_config.load(ROOT / f"train/configs/{algo}.yaml", ["n_envs=1"])
        assert cfg.ppo.gamma != cfg.sac.gamma  # 0.995 vs 0.99: the test can tell them apart
        vn = make_normalizer(cfg, make_vec_env(cfg, 0))
        assert vn.gamma == cfg.algo_settings.gamma == (cfg.ppo.gamma if algo == "ppo" else cfg.sac.gamma)
        vn.close()


def _wait_for_steps(p: subprocess.Popen, out: Path, steps: int, timeout: float = 240) -> None:
    deadline = time.time() + timeout
    while True:
        assert p.poll() is None, p.communicate()[1][-3000:]
        assert time.time() < deadline, f"not {steps} steps within {timeout} s"
        try:
            if json.loads((out / "progress.json").read_text())["timesteps"] >= steps:
                return
        except (FileNotFoundError, json.JSONDecodeError):
            pass
        time.sleep(0.2)


@pytest.mark.integration
def test_ctrl_c_saves_sac_with_its_replay_buffer_and_resume_loads_it(tmp_path):
    """SIGINT to the whole process group (what Ctrl-C in a terminal does): the run stops at the next step, saves
    model + normalisation + replay buffer, prints one line with the resume command and exits 130 -- no traceback.
    The resumed run starts from exactly that step with the buffer's samples (all but the step in flight)."""
    out = tmp_path / "run"
    p = _train(out, "total_timesteps=100000", "checkpoint_every=100000", config="sac", tiny=TINY_SAC,
               start_new_session=True)
    try:
        _wait_for_steps(p, out, 300)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "resume: " in lines[0] and f"--resume {out}" in lines[0], err
    ckpt = max((out / "checkpoints").glob("model_*.zip"), key=_steps)
    n = _steps(ckpt)
    assert n >= 300 and (out / "checkpoints" / f"vecnormalize_{n}.pkl").is_file()
    assert (out / "checkpoints" / f"replay_{n}.pkl").is_file()
    assert not list((out / "checkpoints").glob("partial_*"))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["stopped"][0] == {"signal": "SIGINT", "timesteps": n, "wall_s": meta["stopped"][0]["wall_s"]}

    cfg_path = out / "config.yaml"  # finish soon after the stop (a resume keeps the run's config otherwise)
    cfg = yaml.safe_load(cfg_path.read_text())
    cfg["total_timesteps"] = n + 64
    cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    r = _train(out, resume=True)
    _, err = r.communicate(timeout=240)
    assert r.returncode == 0, err[-3000:]
    # SB3 stops before storing the transition of the step in flight: the buffer holds all but those 2 (n_envs)
    assert f"from model_{n}.zip ({n} steps" in err and f"replay buffer {n - 2} samples" in err, err[-2000:]
    assert json.loads((out / "meta.json").read_text())["timesteps"] >= n + 64


def test_checkpoints_keep_the_newest_replay_buffers_only(tmp_path):
    """checkpoints.save: companions first under partial_* names, the model last; old checkpoints pruned to
    ``keep``, replay buffers to ``keep_replay``."""
    venv = VecNormalize(Sb3VecEnv(TrainVecEnv(EnvSpec(), 1, seed=0, nthread=1), seed=0))
    model = SAC("MlpPolicy", venv, buffer_size=500, learning_starts=10**6, policy_kwargs=dict(net_arch=[8]),
                device="cpu")
    for n in (100, 200, 300):
        model.num_timesteps = n
        checkpoints.save(model, tmp_path, wall_s=float(n), keep=2, keep_replay=1)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["model_200.zip", "model_300.zip", "replay_300.pkl", "state.json", "vecnormalize_200.pkl",
                     "vecnormalize_300.pkl"]
    assert checkpoints.state(tmp_path) == {"timesteps": 300, "wall_s": 300.0}
    assert checkpoints.latest(tmp_path).name == "model_300.zip"
    venv.close()


@pytest.mark.integration
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_updates_run_on_update_threads_and_collection_on_torch_threads(tmp_path, algo):
    """``update_threads``: the network updates (``train``) get the cores while the envs wait; collection keeps
    ``torch_threads`` so torch does not compete with the envs' MuJoCo threads."""
    tiny = TINY if algo == "ppo" else TINY_SAC
    cfg = train_config.load(ROOT / f"train/configs/{algo}.yaml",
                            [*tiny, "torch_threads=1", "update_threads=2", "total_timesteps=400",
                             "checkpoint_every=100000"])
    assert cfg.threads_for_updates == 2
    assert train_config.load(ROOT / "train/configs/ppo.yaml", ["torch_threads=1"]).threads_for_updates == 1
    with pytest.raises(train_config.TrainConfigError, match="update_threads"):
        train_config.load(ROOT / "train/configs/ppo.yaml", ["update_threads=-1"])
    before = torch.get_num_threads()
    venv = make_normalizer(cfg, make_vec_env(cfg, 0))
    model = make_model(cfg, venv, tmp_path / "tb")
    seen: dict[str, set[int]] = {"train": set(), "collect": set()}
    inner_train, inner_step = model.train, venv.step_wait

    def train(*a, **k):
        seen["train"].add(torch.get_num_threads())
        return inner_train(*a, **k)

    def step_wait():
        seen["collect"].add(torch.get_num_threads())
        return inner_step()

    model.train, venv.step_wait = train, step_wait
    try:
        with StopRequest() as stop:
            model.learn(cfg.total_timesteps, callback=TrainCallback(cfg, tmp_path, 0.0, stop))
    finally:
        venv.close()
        torch.set_num_threads(before)
    assert seen == {"train": {2}, "collect": {1}}
