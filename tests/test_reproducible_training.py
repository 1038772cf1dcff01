"""Training is reproducible: the same config and seed on the same machine give the same exported policy, bit for bit
(the ``.onnx`` file, not only its weights), whatever the MuJoCo batch threads (``n_workers``) and Python's hash seed;
another seed gives other weights (so the check can fail). The run's command line and commit are in the export's
provenance. docs/training.md, "Reproducibility"."""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
onnx = pytest.importorskip("onnx")
from onnx import numpy_helper  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: the shipped config (e2e.yaml: DAgger, then PPO) made tiny: 2 DAgger rounds, then 2 PPO rollouts of 4 robots x 128
#: decisions, the actor frozen for the first one only (the critic warm-up), so PPO moves the exported weights too.
TINY = ["n_envs=4", "imitation.iterations=2", "imitation.steps=100", "imitation.gradient_steps=20",
        "imitation.batch_size=256", "imitation.critic_warmup=512", "total_timesteps=1024", "ppo.n_steps=128",
        "ppo.batch_size=256", "ppo.n_epochs=2", "policy.hidden=[32,32]", "eval_every=0", "progress=false",
        "checkpoint_every=1000000"]


def _train(out: Path, *extra: str, hash_seed: str) -> tuple[bytes, dict]:
    args = ["--config", "train/configs/e2e.yaml", "--out", str(out), "--no-final-eval", "--set", *TINY, *extra]
    env = dict(os.environ, MUJOCO_GL="osmesa", PYTHONHASHSEED=hash_seed)
    p = subprocess.run([sys.executable, "-m", "train", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    meta = json.loads((out / "export" / "learned.json").read_text())
    assert meta["provenance"]["command"] == shlex.join(["python", "-m", "train", *args])
    return (out / "export" / "learned.onnx").read_bytes(), meta


def _weights(blob: bytes) -> dict[str, np.ndarray]:
    return {t.name: numpy_helper.to_array(t) for t in onnx.load_from_string(blob).graph.initializer}


@pytest.mark.integration
def test_same_config_and_seed_give_the_same_policy_bit_for_bit(tmp_path):
    a, meta_a = _train(tmp_path / "a", "n_workers=2", hash_seed="1")
    b, meta_b = _train(tmp_path / "b", "n_workers=1", hash_seed="2")
    c, _ = _train(tmp_path / "c", "n_workers=2", "seed=2", hash_seed="1")
    wa, wb, wc = _weights(a), _weights(b), _weights(c)
    assert sorted(wa) == sorted(wb) and all(np.array_equal(wa[k], wb[k]) for k in wa)  # the weights ...
    assert hashlib.sha256(a).hexdigest() == hashlib.sha256(b).hexdigest() == meta_a["onnx_sha256"]  # ... the file
    assert meta_b["onnx_sha256"] == meta_a["onnx_sha256"]
    assert not np.array_equal(wa["W0"], wc["W0"]) and not np.array_equal(wa["obs_mean"], wc["obs_mean"])
    # what differs between the two runs is in the JSON sidecar only: the run's name and its wall-clock
    pa, pb = meta_a["provenance"], meta_b["provenance"]
    assert pa["git"] and pa["git"] == pb["git"] and pa["resumes"] == 0
    assert {k for k in pa if pa[k] != pb[k]} <= {"run", "command", "config", "train_wall_s"}
    assert {k for k in meta_a if meta_a[k] != meta_b[k]} == {"provenance"}
