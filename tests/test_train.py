"""train.ppo: a tiny run writes its folder (config, seed, git revision, checkpoints, final model, export); a run
killed after a checkpoint resumes from it and loses at most one checkpoint interval."""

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

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parent.parent
TINY = ["n_envs=4", "vec_env=dummy", "algo_kwargs.n_steps=64", "algo_kwargs.batch_size=128",
        "algo_kwargs.n_epochs=2", "policy.hidden=[32,32]", "policy.vf_hidden=[32,32]", "eval_every=0",
        "progress=false", "final_eval.seeds=0"]


def _train(out: Path, *extra: str, resume: bool = False, **kw) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL="osmesa", OMP_NUM_THREADS="1")
    args = ([sys.executable, "-m", "train.ppo", "--resume", str(out), "--no-final-eval"] if resume else
            [sys.executable, "-m", "train.ppo", "--config", str(ROOT / "train/configs/ppo.yaml"), "--out", str(out),
             "--no-final-eval", "--set", *TINY, *extra])
    return subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _steps(p: Path) -> int:
    return int(p.stem.split("_")[-1])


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
    from train.ppo import latest_checkpoint

    d = tmp_path / "checkpoints"
    d.mkdir()
    for name in ("model_1024.zip", "model_2048.zip", "partial_3072.zip", "vecnormalize_3072.pkl"):
        (d / name).write_bytes(b"x")
    assert latest_checkpoint(tmp_path) == d / "model_2048.zip"


def test_decision_holds_for_decimation_env_steps():
    """TrainEnv(decimation=k): one step() advances the env k steps (the reward is their mean); 0 is refused."""
    from train.randomization import Pushes, TrainEnv, TrainRandomization

    kw = dict(seed=0, base="pid", correction="loops", randomization=TrainRandomization(enabled=False),
              pushes=Pushes(enabled=False))
    env = TrainEnv(decimation=3, **kw)
    env.reset(seed=0)
    t0 = env.env.task.time[0]
    env.step(np.zeros(3))
    assert env._steps == 3 and abs(env.env.task.time[0] - t0 - 3 * env.env.dt) < 1e-9
    with pytest.raises(ValueError, match="decimation"):
        TrainEnv(decimation=0, **kw)
