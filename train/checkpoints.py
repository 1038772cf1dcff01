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
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm


def _steps(p: Path) -> int:
    digits = re.findall(r"\d+", p.stem)
    return int(digits[-1]) if digits else -1


def checkpoint_dir(run: Path) -> Path:
    return Path(run) / "checkpoints"


def latest(run: Path) -> Path | None:
    """The newest complete checkpoint's model file of a run folder (None: none yet)."""
    ckpts = sorted(checkpoint_dir(run).glob("model_*.zip"), key=_steps)
    return ckpts[-1] if ckpts else None


def problem(model_zip: Path) -> str | None:
    """Why checkpoint ``model_zip`` cannot be resumed from (one phrase), or None when it looks intact: the model a
    readable zip whose members pass their CRC, its ``vecnormalize`` beside it and unpickling. (A kill cannot leave a
    cut checkpoint -- files are renamed when complete -- but a full disk, a copy cut short or a hand edit can.)"""
    try:
        with zipfile.ZipFile(model_zip) as z:
            bad = z.testzip()
            if bad is not None:
                return f"{model_zip.name}: member {bad} is corrupt"
            if "data" not in z.namelist():
                return f"{model_zip.name}: not an SB3 model (no 'data' member)"
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        return f"{model_zip.name}: not a readable zip ({exc})"
    vn = companion(model_zip, "vecnormalize")
    try:
        with open(vn, "rb") as f:
            pickle.load(f)
    except FileNotFoundError:
        return f"{vn.name} is missing"
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means the file is unusable
        return f"{vn.name}: unreadable ({type(exc).__name__})"
    return None


def latest_intact(run: Path) -> tuple[Path | None, list[str]]:
    """The newest checkpoint of a run that passes :func:`problem`, and one note per newer one skipped (None and the
    notes when no checkpoint is intact; None and no notes when there is none)."""
    notes: list[str] = []
    for ckpt in sorted(checkpoint_dir(run).glob("model_*.zip"), key=_steps, reverse=True):
        why = problem(ckpt)
        if why is None:
            return ckpt, notes
        notes.append(why)
    return None, notes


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
    """``{"timesteps", "wall_s"}`` of the newest save (empty if none or unreadable)."""
    p = checkpoint_dir(run) / "state.json"
    try:
        data = json.loads(p.read_text()) if p.is_file() else {}
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
