"""Checkpoints of a training run: the model, its normalisation statistics and (off-policy) its replay buffer.

A checkpoint at ``n`` decisions is ``checkpoints/model_<n>.zip`` + ``vecnormalize_<n>.pkl`` (+ ``replay_<n>.pkl``
for SAC) + ``state.json`` (steps and wall-clock). Every file is written under a ``partial_*`` name, which the resume
glob (``model_*.zip``) never matches and the pruning never keeps, and renamed (``os.replace``, atomic on one file
system) when complete; the model is renamed last, so a ``model_<n>.zip`` always has its companions beside it and a
kill at any point leaves the previous checkpoint as the newest one. A replay buffer is large (~190 MB for 1 M samples
of 64 envs), so only the newest ``keep_replay`` checkpoints keep theirs.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm


def _steps(p: Path) -> int:
    return int(re.findall(r"\d+", p.stem)[-1])


def checkpoint_dir(run: Path) -> Path:
    return Path(run) / "checkpoints"


def latest(run: Path) -> Path | None:
    """The newest complete checkpoint's model file of a run folder (None: none yet)."""
    ckpts = sorted(checkpoint_dir(run).glob("model_*.zip"), key=_steps)
    return ckpts[-1] if ckpts else None


def companion(model_zip: Path, kind: str) -> Path:
    """``vecnormalize`` or ``replay`` file of a checkpoint's ``model_<n>.zip`` (also ``final/model.zip``)."""
    return model_zip.with_name(model_zip.name.replace("model", kind, 1).replace(".zip", ".pkl"))


def _atomic(path: Path, write) -> None:
    tmp = path.with_name("partial_" + path.name)
    write(tmp)
    os.replace(tmp, path)


def save(model: BaseAlgorithm, run: Path, wall_s: float, keep: int, keep_replay: int = 1) -> Path:
    """Save a checkpoint at ``model.num_timesteps``; prune old ones; return the model file's path."""
    d = checkpoint_dir(run)
    d.mkdir(parents=True, exist_ok=True)
    n = int(model.num_timesteps)
    final = d / f"model_{n}.zip"
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        _atomic(companion(final, "vecnormalize"), lambda p: vecnorm.save(str(p)))
    if isinstance(model, OffPolicyAlgorithm) and keep_replay > 0:
        _atomic(companion(final, "replay"), lambda p: model.save_replay_buffer(str(p)))
    _atomic(final, lambda p: model.save(str(p)))  # last: the marker of a complete checkpoint
    _atomic(d / "state.json", lambda p: p.write_text(json.dumps({"timesteps": n, "wall_s": wall_s})))
    ckpts = sorted(d.glob("model_*.zip"), key=_steps)
    for old in ckpts[: max(0, len(ckpts) - keep)]:
        for p in (old, companion(old, "vecnormalize"), companion(old, "replay")):
            p.unlink(missing_ok=True)
    for old in ckpts[: max(0, len(ckpts) - keep_replay)]:
        companion(old, "replay").unlink(missing_ok=True)
    for p in d.glob("partial_*"):  # left by a kill during an earlier save
        p.unlink(missing_ok=True)
    return final


def state(run: Path) -> dict[str, Any]:
    """``{"timesteps", "wall_s"}`` of the newest save (empty if none)."""
    p = checkpoint_dir(run) / "state.json"
    return json.loads(p.read_text()) if p.is_file() else {}
