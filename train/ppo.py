"""Train a learned policy for ``ODD-v0`` with PPO (or SAC) from a YAML config; resumable.

    python -m train.ppo --config train/configs/ppo.yaml [--out runs/NAME]
    python -m train.ppo --resume runs/NAME            # after an interruption: continues from the last checkpoint

Read top to bottom: config -> run folder -> vectorised, randomised envs (:mod:`train.randomization`) with
observation normalisation (VecNormalize) -> the SB3 model -> callbacks (curriculum, progress bar, checkpoints, a
periodic benchmark metric for the training curve) -> learn -> final model, ONNX export and an eval summary.

A run folder holds ``config.yaml`` (the resolved config), ``meta.json`` (seed, git revision, host, wall-clock),
``checkpoints/model_<steps>.zip`` + ``vecnormalize_<steps>.pkl`` (every ``checkpoint_every`` steps; the
VecNormalize statistics travel with the model so a resume normalises as before), ``tb/`` (TensorBoard),
``curve.csv`` (wall-clock, steps, mean episode return, benchmark metric), ``final/`` (model + statistics),
``export/learned.onnx`` + ``learned.json`` and ``eval_summary.json``. A resume loses at most the steps since
the last checkpoint; the wall-clock in ``curve.csv`` and ``meta.json`` keeps counting from where it stopped.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

os.environ.setdefault("MUJOCO_GL", "osmesa")

ROOT = Path(__file__).resolve().parent.parent


# =============================================================================================
# 1. Config and run folder
# =============================================================================================
def load_config(path: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """The YAML config, with ``key.sub=value`` overrides (values parsed as YAML)."""
    cfg = yaml.safe_load(Path(path).read_text())
    for item in overrides or []:
        key, _, value = item.partition("=")
        node = cfg
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(value)
    return cfg


def git_revision() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return sha + ("-dirty" if dirty else "") if sha else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def latest_checkpoint(run: Path) -> Path | None:
    ckpts = sorted((run / "checkpoints").glob("model_*.zip"), key=lambda p: int(re.findall(r"\d+", p.stem)[-1]))
    return ckpts[-1] if ckpts else None


# =============================================================================================
# 2. Envs
# =============================================================================================
def make_vec_env(cfg: dict[str, Any], seed: int):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from train.randomization import EnvSpec, make_env_fn

    spec = EnvSpec.from_config(cfg["env"])
    fns = [make_env_fn(spec, seed * 1000 + i) for i in range(int(cfg["n_envs"]))]
    kind = cfg.get("vec_env", "dummy")
    if kind == "blocks":  # train/vec_env.py: n_workers processes x a block of envs each
        from train.vec_env import BlockSubprocVecEnv

        venv = BlockSubprocVecEnv(fns, n_workers=int(cfg.get("n_workers", 2)))
    elif kind == "subproc":
        venv = SubprocVecEnv(fns, start_method="fork")
    else:
        venv = DummyVecEnv(fns)
    return VecMonitor(venv)


# =============================================================================================
# 3. Model
# =============================================================================================
def make_model(cfg: dict[str, Any], venv, tb_dir: Path):
    import torch
    from stable_baselines3 import PPO, SAC

    a = cfg["algo_kwargs"] if cfg.get("algo", "ppo") == "ppo" else cfg["sac_kwargs"]
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[cfg["policy"]["activation"]]
    net = list(cfg["policy"]["hidden"])
    if cfg.get("algo", "ppo") == "ppo":
        pk = dict(net_arch=dict(pi=net, vf=list(cfg["policy"].get("vf_hidden", net))), activation_fn=act,
                  log_std_init=float(cfg["policy"].get("log_std_init", 0.0)), ortho_init=True)
        return PPO("MlpPolicy", venv, policy_kwargs=pk, tensorboard_log=str(tb_dir), seed=int(cfg["seed"]),
                   device="cpu", verbose=0, **a)
    pk = dict(net_arch=net, activation_fn=act)
    return SAC("MlpPolicy", venv, policy_kwargs=pk, tensorboard_log=str(tb_dir), seed=int(cfg["seed"]),
               device="cpu", verbose=0, **a)


# =============================================================================================
# 4. A benchmark metric during training (for the training curve)
# =============================================================================================
def quick_metric(model, vecnorm, env_cfg: dict[str, Any], scenarios: list[str]) -> dict[str, float]:
    """Deterministic policy on the nominal robot over ``scenarios``: mean linear-velocity RMSE (m/s,
    sqrt(rmse_xdot^2 + rmse_ydot^2) averaged over scenarios) and the number of falls."""
    from eval import metrics
    from eval import scenarios as sc
    from eval.runner import make_env, run_episode
    from train.randomization import EnvSpec

    env = make_env()
    spec = EnvSpec.from_config(env_cfg)
    amap = spec.action_map(env.params, env.dt)
    hold = spec.decimation

    class _P:
        def reset(self):
            amap.reset()
            self.k, self.u = 0, None

        def act(self, obs):
            if self.k % hold == 0:  # a new decision every `hold` env steps, as in training
                self.u = model.predict(vecnorm.normalize_obs(obs[None]), deterministic=True)[0][0]
            self.k += 1
            return amap(self.u, obs)

    errs, falls = [], 0
    for s in sc.get(scenarios):
        log = run_episode(env, _P(), s, 0)
        m = metrics.evaluate(log, s, env.dt, env.params.phase_resistance, env.params.back_emf_constant)
        errs.append(float(np.hypot(m["rmse_xdot"], m["rmse_ydot"])))
        falls += int(m["fell"])
    env.close()
    return {"lin_rmse": float(np.mean(errs)), "falls": falls}


# =============================================================================================
# 5. Callbacks: curriculum, progress bar, checkpoints, curve
# =============================================================================================
def make_callback(cfg, run: Path, total: int, wall_offset: float, start_steps: int):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class TrainCallback(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            self.bar = tqdm(total=total, initial=self.num_timesteps, unit="step", unit_scale=True,
                            desc="train", file=sys.stderr, mininterval=2.0, disable=not cfg.get("progress", True))
            every = int(cfg["checkpoint_every"])
            self.next_ckpt = (self.num_timesteps // every + 1) * every
            ev = int(cfg.get("eval_every", 0)) or total + 1
            self.next_eval = (self.num_timesteps // ev + 1) * ev
            self.last_n = self.num_timesteps
            self._set_progress()

        def wall(self) -> float:
            return wall_offset + time.perf_counter() - self.t0

        def _set_progress(self) -> None:
            self.training_env.env_method("set_progress", self.num_timesteps / total)

        def _on_rollout_start(self) -> None:
            self._set_progress()
            # where the run is (for a resume test and for a look from outside), not a checkpoint
            (run / "progress.json").write_text(json.dumps({"timesteps": self.num_timesteps, "wall_s": self.wall()}))

        def _on_step(self) -> bool:
            n = self.num_timesteps
            self.bar.update(n - self.last_n)
            self.last_n = n
            if n >= self.next_ckpt:
                self.save_checkpoint()
                self.next_ckpt += int(cfg["checkpoint_every"])
            if n >= self.next_eval:
                self.log_curve()
                self.next_eval += int(cfg["eval_every"])
            return True

        def save_checkpoint(self) -> None:
            d = run / "checkpoints"
            d.mkdir(exist_ok=True)
            n = self.num_timesteps
            self.model.get_vec_normalize_env().save(str(d / f"vecnormalize_{n}.pkl"))
            partial = d / f"partial_{n}.zip"  # a name the resume glob ("model_*.zip") never matches
            self.model.save(str(partial))
            os.replace(partial, d / f"model_{n}.zip")  # the model last: a complete pair
            (d / "state.json").write_text(json.dumps({"timesteps": n, "wall_s": self.wall()}))
            keep = int(cfg.get("keep_checkpoints", 3))
            ckpts = sorted(d.glob("model_*.zip"), key=lambda p: int(re.findall(r"\d+", p.stem)[-1]))
            for old in ckpts[:-keep]:
                old.unlink(missing_ok=True)
                (d / old.name.replace("model", "vecnormalize").replace(".zip", ".pkl")).unlink(missing_ok=True)

        def log_curve(self) -> None:
            buf = self.model.ep_info_buffer
            ret = float(np.mean([e["r"] for e in buf])) if buf else float("nan")
            length = float(np.mean([e["l"] for e in buf])) if buf else float("nan")
            q = quick_metric(self.model, self.model.get_vec_normalize_env(), cfg["env"],
                             cfg.get("eval_scenarios", ["a_square"]))
            self.logger.record("eval/lin_rmse", q["lin_rmse"])
            self.logger.record("eval/falls", q["falls"])
            self.logger.record("time/wall_s", self.wall())
            path = run / "curve.csv"
            new = not path.exists()
            with open(path, "a", newline="") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(["wall_s", "timesteps", "ep_return", "ep_len", "lin_rmse", "falls"])
                w.writerow([f"{self.wall():.1f}", self.num_timesteps, f"{ret:.2f}", f"{length:.0f}",
                            f"{q['lin_rmse']:.4f}", q["falls"]])
            self.bar.set_postfix(ret=f"{ret:.0f}", len=f"{length:.0f}", rmse=f"{q['lin_rmse']:.3f}")

        def _on_training_end(self) -> None:
            self.bar.close()

    return TrainCallback()


# =============================================================================================
# 6. Main
# =============================================================================================
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "train/configs/ppo.yaml")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default runs/ppo_<UTC time>)")
    ap.add_argument("--resume", type=Path, default=None, help="continue the run in this folder")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides, e.g. seed=3")
    ap.add_argument("--no-final-eval", action="store_true", help="skip the eval summary at the end")
    args = ap.parse_args(argv)

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecNormalize

    # --- config + run folder ------------------------------------------------------------------
    if args.resume is not None:
        run = args.resume
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        meta = json.loads((run / "meta.json").read_text())
        meta.setdefault("resumed", []).append({"at": _dt.datetime.now(_dt.timezone.utc).isoformat(),
                                               "git": git_revision()})
    else:
        cfg = load_config(args.config, args.set)
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d_%H%M%S")
        run = args.out or ROOT / "runs" / f"{cfg.get('algo', 'ppo')}_{stamp}"
        run.mkdir(parents=True, exist_ok=True)
        (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        meta = {"seed": int(cfg["seed"]), "git": git_revision(), "config_file": str(args.config),
                "started": _dt.datetime.now(_dt.timezone.utc).isoformat(), "host": platform.node(),
                "cpus": os.cpu_count(), "torch_threads": int(cfg.get("torch_threads", 1))}
    (run / "meta.json").write_text(json.dumps(meta, indent=2))
    torch.set_num_threads(int(cfg.get("torch_threads", 1)))
    total = int(cfg["total_timesteps"])

    # --- envs (+ normalisation) and model, fresh or from the last checkpoint ---------------------------
    venv = make_vec_env(cfg, int(cfg["seed"]) + (len(meta.get("resumed", [])) * 7919))
    ckpt = latest_checkpoint(run) if args.resume is not None else None
    algo = {"ppo": PPO, "sac": SAC}[cfg.get("algo", "ppo")]
    wall_offset, start = 0.0, 0
    if ckpt is not None:
        venv = VecNormalize.load(str(ckpt.with_name(ckpt.name.replace("model", "vecnormalize")
                                                    .replace(".zip", ".pkl"))), venv)
        venv.training = True
        model = algo.load(str(ckpt), env=venv, device="cpu", tensorboard_log=str(run / "tb"))
        state = json.loads((run / "checkpoints" / "state.json").read_text())
        start = int(model.num_timesteps)
        wall_offset = float(state["wall_s"]) if int(state["timesteps"]) == start else 0.0
        print(f"resuming {run} from {ckpt.name} ({start} steps, {wall_offset:.0f} s)", file=sys.stderr)
    else:
        n = cfg.get("normalize", {})
        venv = VecNormalize(venv, norm_obs=True, norm_reward=bool(n.get("reward", True)),
                            clip_obs=float(n.get("clip_obs", 10.0)), gamma=float(cfg["algo_kwargs"]["gamma"]))
        model = make_model(cfg, venv, run / "tb")

    # --- learn ----------------------------------------------------------------------------------
    cb = make_callback(cfg, run, total, wall_offset, start)
    t0 = time.perf_counter()
    model.learn(total_timesteps=max(0, total - start), callback=cb, reset_num_timesteps=ckpt is None,
                tb_log_name="run", progress_bar=False)
    train_wall = wall_offset + time.perf_counter() - t0
    final = run / "final"
    final.mkdir(exist_ok=True)
    model.save(str(final / "model.zip"))
    venv.save(str(final / "vecnormalize.pkl"))
    meta["train_wall_s"] = round(train_wall, 1)
    meta["timesteps"] = int(model.num_timesteps)
    meta["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
    (run / "meta.json").write_text(json.dumps(meta, indent=2))
    venv.close()
    print(f"trained {model.num_timesteps} steps in {train_wall:.0f} s -> {final}", file=sys.stderr)

    # --- export + eval summary --------------------------------------------------------------------------
    from train.export import export_run

    onnx_path, _ = export_run(run)
    if not args.no_final_eval:
        summary = eval_summary(onnx_path, cfg.get("final_eval", {}))
        (run / "eval_summary.json").write_text(json.dumps(summary, indent=2))
        print(json.dumps(summary, indent=2))
    return 0


def eval_summary(policy_path: Path, ecfg: dict[str, Any]) -> dict[str, Any]:
    """The exported policy vs the PID on the paper's scenarios (nominal robot) and a few randomised robots."""
    from eval import scenarios as sc
    from eval.runner import RunSpec, run_many
    from odd_gym.randomization import Randomization

    names = ecfg.get("scenarios", [s for s in sc.SCENARIOS if s != "stand"])
    seeds = int(ecfg.get("seeds", 3))
    out: dict[str, Any] = {"policy": str(policy_path), "scenarios": names}
    for pol in (str(policy_path), "pid"):
        key = "learned" if pol != "pid" else "pid"
        specs = [RunSpec(pol, s, 0) for s in sc.get(names)]
        res = run_many(specs, workers=int(ecfg.get("workers", 2)))
        lin = [float(np.hypot(r.metrics["rmse_xdot"], r.metrics["rmse_ydot"])) for r in res]
        rspecs = [RunSpec(pol, s, 1 + i, Randomization()) for s in sc.get(names) for i in range(seeds)]
        rres = run_many(rspecs, workers=int(ecfg.get("workers", 2))) if seeds else []
        out[key] = {
            "lin_rmse_mean": float(np.mean(lin)),
            "rmse_xdot_mean": float(np.mean([r.metrics["rmse_xdot"] for r in res])),
            "rmse_ydot_mean": float(np.mean([r.metrics["rmse_ydot"] for r in res])),
            "rmse_phidot_mean": float(np.mean([r.metrics["rmse_phidot"] for r in res])),
            "falls_nominal": int(sum(int(r.metrics["fell"]) for r in res)),
            "success_randomised": f"{sum(int(r.metrics['success']) for r in rres)}/{len(rres)}",
        }
    out["lin_rmse_ratio"] = out["learned"]["lin_rmse_mean"] / out["pid"]["lin_rmse_mean"]
    return out


if __name__ == "__main__":
    sys.exit(main())
