"""Where a training return comes from: the per-step mean of each reward term for trained models on a training
distribution (``python -m train.reward_terms MODEL [MODEL ...] --config CFG [--set KEY=VALUE ...]``).

A reward is a measurement, and on the training distribution it measures something else than on the benchmark's
nominal robot: there the terms weigh the robots the randomisation draws (latency, delays, imperfections) and the
pushes' falls. This command runs each model deterministically on ``--robots`` training robots for ``--steps`` policy
steps of the config's env (:class:`train.vec_train.TrainVecEnv`, the same robots, commands and pushes for every
model: one seed) and prints, per model, the mean per robot-step of every term of the env's reward
(:attr:`odd_gym.task.OddTask.reward_term_names`: tracking, energy, end stop, alive, fall), the training-only extra
terms' total, and the episode ends (falls and slide end stops) per robot-minute. ``--set`` changes the distribution
(e.g. ``env.pushes.enabled=false``, ``env.randomization.enabled=false`` for the nominal robot,
``env.randomization.action_latency_p=1``), so a difference between two models can be placed: which robots, which
term.

MODEL: a run folder (its ``final/model.zip``, or with ``--checkpoint`` its newest checkpoint), a ``model.zip``
with its ``vecnormalize.pkl`` beside it (e.g. a run's ``bc/model.zip``: the clone). A model trained with a
privileged critic reads the privileged columns the env appends; a sensor-only one does not get them.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
from pathlib import Path

import numpy as np
import torch

from odd_gym.errors import ConfigError
from train import checkpoints
from train import config as train_config
from train.imitate import find_train_env
from train.ppo import ALGOS
from train.vec_env import make_vec_env


def model_files(arg: str, checkpoint: bool = False) -> tuple[Path, Path]:
    """(model.zip, vecnormalize.pkl) of a run folder or a model file; a one-line :class:`ConfigError` if absent."""
    p = Path(arg)
    if p.is_dir():
        model = checkpoints.latest(p) if checkpoint else p / "final" / "model.zip"
        if model is None:
            raise ConfigError(f"{arg}: no checkpoint in this run folder")
    else:
        model = p
    vn = checkpoints.companion(model, "vecnormalize")
    for f in (model, vn):
        if not f.is_file():
            raise ConfigError(f"{arg}: {f} not found (a run folder, or a model.zip with its vecnormalize.pkl "
                              "beside it)")
    return model, vn


def measure(model_zip: Path, vecnorm: Path, cfg: train_config.TrainConfig, steps: int,
            seed: int) -> dict[str, float]:
    """Mean per robot-step of each reward term, the extra terms and the whole reward; ends per robot-minute."""
    model = ALGOS[cfg.algo].load(str(model_zip), device="cpu")
    with open(vecnorm, "rb") as f:
        norm = pickle.load(f)  # the model's VecNormalize (its statistics), put over this config's env below
    width = int(np.asarray(norm.obs_rms.mean).shape[0])
    privileged = width > cfg.env.action.input_size
    cfg = cfg.replace(ppo=dataclasses.replace(cfg.ppo, privileged_critic=privileged))
    venv = make_vec_env(cfg, seed=seed)
    if int(venv.observation_space.shape[0]) != width:
        venv.close()
        raise ConfigError(f"{model_zip}: its statistics have {width} inputs, the config's env gives "
                          f"{venv.observation_space.shape[0]} (another action map or observation)")
    norm.set_venv(venv)
    norm.training, norm.norm_reward = False, False  # statistics as trained; the env's own rewards
    task = find_train_env(venv).venv.task
    acc = np.zeros(len(task.reward_term_names))
    total = 0.0
    ends = 0
    obs = norm.reset()
    for _ in range(steps):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, infos = norm.step(action)
        acc += task.reward_terms.sum(axis=0)
        total += float(reward.sum())
        ends += sum(1 for i, d in enumerate(done) if d and not infos[i].get("TimeLimit.truncated", False))
    norm.close()
    n = steps * cfg.n_envs
    out = {k: float(v / n) for k, v in zip(task.reward_term_names, acc, strict=True)}
    out["extra (training only)"] = total / n - float(acc.sum() / n)
    out["reward"] = total / n
    out["ends / robot-min"] = ends / (n * cfg.dt * cfg.env.decimation) * 60.0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m train.reward_terms", description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="+", metavar="MODEL", help="run folders or model.zip files")
    ap.add_argument("--config", help="the training config whose env is measured (default: the first run's)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--robots", type=int, default=64)
    ap.add_argument("--steps", type=int, default=3000, help="policy steps per robot (5 ms each)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--checkpoint", action="store_true", help="a run folder's newest checkpoint, not final/")
    args = ap.parse_args(argv)
    try:
        if args.robots < 1 or args.steps < 1:
            raise ConfigError(f"--robots and --steps must be >= 1, got {args.robots}, {args.steps}")
        files = [model_files(m, args.checkpoint) for m in args.models]
        src = args.config
        if src is None:
            first = Path(args.models[0])
            run = first if first.is_dir() else first.parent.parent
            src = run / "config.yaml"
            if not src.is_file():
                raise ConfigError(f"no --config given and {src} does not exist")
        cfg = train_config.load(src, [*args.overrides, f"n_envs={args.robots}"])
        torch.set_num_threads(1)
        rows = [measure(m, v, cfg, args.steps, args.seed) for m, v in files]
    except (ConfigError, ValueError, OSError) as e:
        print(f"train.reward_terms: {e}", file=sys.stderr)
        return 2
    width = max(len(m) for m in args.models)
    keys = list(rows[0])
    print(f"per robot-step means, {args.robots} robots x {args.steps} steps of {src}"
          + (f" with {' '.join(args.overrides)}" if args.overrides else ""))
    print(f"| {'model':<{width}} | " + " | ".join(keys) + " |")
    print("|" + "---|" * (len(keys) + 1))
    for m, r in zip(args.models, rows, strict=True):
        print(f"| {m:<{width}} | " + " | ".join(f"{r[k]:+.4f}" for k in keys) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
