"""Train a learned policy for ``ODD-v0`` with PPO or SAC from a typed YAML config; resumable, stops cleanly.

    python -m train.ppo --config train/configs/sac.yaml [--out runs/NAME] [--set seed=2 sac.gamma=0.98]
    python -m train.ppo --resume runs/NAME            # after Ctrl-C or a kill: continues from the last checkpoint

Read top to bottom: config (:mod:`train.config`: typed sections, unknown keys refused) -> run folder -> the vector
env (:func:`train.vec_env.make_vec_env`, the one place it is built) with observation normalisation (VecNormalize,
discounting with the running algorithm's gamma) -> the SB3 model -> callback (curriculum progress, progress bar,
checkpoints, a periodic benchmark metric for the training curve) -> learn -> final model, ONNX export and an eval
summary.

A run folder holds ``config.yaml`` (the resolved config: every value, defaults included), ``meta.json`` (seed, git
revision, the command line, host, wall-clock, resumes and stops), ``checkpoints/`` (:mod:`train.checkpoints`:
model, normalisation and, for SAC, the replay buffer, every ``checkpoint_every`` decisions), ``tb/`` (TensorBoard),
``curve.csv`` (wall-clock, steps, mean episode return, benchmark metric), ``final/`` (model + statistics),
``export/learned.onnx`` + ``learned.json`` and ``eval_summary.json``. A kill loses at most the steps since the last
checkpoint; Ctrl-C (or SIGTERM) loses none: the run stops at the next step, saves a checkpoint and prints the
command that resumes it (a second Ctrl-C aborts without saving). The wall-clock in ``curve.csv`` and ``meta.json``
keeps counting across resumes.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import os
import pickle
import platform
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm import tqdm

import odd_gym
import policies
from odd_gym.randomization import Randomization, sample
from odd_gym.tasks import metrics
from odd_gym.tasks import scenarios as sc
from odd_gym.tasks.episode import make_env, parallel_map, run_episode
from policies.action_map import NetworkPolicy
from train import checkpoints
from train import config as train_config
from train.asymmetric import AsymmetricPolicy
from train.config import FinalEval, TrainConfig, TrainConfigError
from train.export import export_run
from train.guided_ppo import GuidedPPO
from train.imitate import ActorFreeze, FrozenRunningMeanStd, actor_forward, find_train_env, imitate
from train.vec_env import make_vec_env, set_progress

odd_gym.use_headless_gl()

ROOT = Path(__file__).resolve().parent.parent
ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": GuidedPPO, "sac": SAC}
#: exit status of a run stopped by Ctrl-C (128 + SIGINT), saved or not.
EXIT_INTERRUPTED = 130


# =============================================================================================
# 1. Run folder
# =============================================================================================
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
    """The newest complete checkpoint of a run (:func:`train.checkpoints.latest`)."""
    return checkpoints.latest(run)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


# =============================================================================================
# 2. Normalisation and model
# =============================================================================================
def make_normalizer(cfg: TrainConfig, venv: VecEnv) -> VecNormalize:
    """Observation normalisation and return scaling; the return estimate is discounted with the *running*
    algorithm's gamma (``cfg.ppo.gamma`` or ``cfg.sac.gamma``)."""
    return VecNormalize(venv, norm_obs=True, norm_reward=cfg.normalize.reward, clip_obs=cfg.normalize.clip_obs,
                        gamma=cfg.algo_settings.gamma)


def make_model(cfg: TrainConfig, venv: VecEnv, tb_dir: Path) -> BaseAlgorithm:
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[cfg.policy.activation]
    net = list(cfg.policy.hidden)
    common = dict(tensorboard_log=str(tb_dir), seed=cfg.seed, device="cpu", verbose=0)
    if cfg.algo == "ppo":
        p = cfg.ppo
        per_output = isinstance(p.log_std_init, tuple)  # its length is the action's (TrainConfig checks it)
        pk: dict[str, Any] = dict(net_arch=dict(pi=net, vf=list(p.vf_hidden if p.vf_hidden is not None else net)),
                                  activation_fn=act, log_std_init=0.0 if per_output else p.log_std_init,
                                  ortho_init=True)
        policy: Any = "MlpPolicy"
        if p.privileged_critic:  # the critic sees the truth, the actor the sensors (train/asymmetric.py)
            policy, pk["actor_inputs"] = AsymmetricPolicy, cfg.env.action.input_size
        ppo = GuidedPPO(policy, venv, policy_kwargs=pk, **common, **p.algo_kwargs())
        if per_output:
            with torch.no_grad():
                ppo.policy.log_std.copy_(torch.as_tensor(p.log_std_init, dtype=ppo.policy.log_std.dtype))
        return ppo
    model = SAC("MlpPolicy", venv, policy_kwargs=dict(net_arch=net, activation_fn=act), **common,
                **cfg.sac.algo_kwargs())
    if cfg.sac.log_std_init is not None:
        with torch.no_grad():
            model.policy.actor.log_std.weight.zero_()
            model.policy.actor.log_std.bias.fill_(cfg.sac.log_std_init)
    return model


def init_actor(model: BaseAlgorithm, venv: VecNormalize, path: Path) -> None:
    """Start from the actor of another model of the same algorithm (``init_from``) and its observation statistics
    (kept frozen, :class:`train.imitate.FrozenRunningMeanStd`).

    A sensor-only clone also starts an asymmetric model (``ppo.privileged_critic``): its first layer fills the
    actor's sensor columns (the privileged ones, masked to zero by :class:`train.asymmetric.ActorInputs`, get zero
    weights), its statistics the sensor columns, frozen; the privileged columns' statistics, which only the critic
    reads, keep updating (:class:`train.imitate.FrozenRunningMeanStd` with ``free_from``)."""
    src = ALGOS["ppo" if isinstance(model, PPO) else "sac"].load(str(path), device="cpu")
    _, mine = actor_forward(model)
    _, theirs = actor_forward(src)
    width = int(theirs[0].shape[1])
    actor_inputs = getattr(model.policy, "actor_inputs", None)
    widened = (actor_inputs == width and len(mine) == len(theirs) and mine[0].shape[1] > width
               and mine[0].shape[0] == theirs[0].shape[0]
               and [p.shape for p in mine[1:]] == [p.shape for p in theirs[1:]])
    if [p.shape for p in mine] != [p.shape for p in theirs] and not widened:
        raise TrainConfigError(f"init_from {path}: its actor's layers {[tuple(p.shape) for p in theirs]} are not "
                               f"this config's {[tuple(p.shape) for p in mine]}")
    with torch.no_grad():
        for a, b in zip(mine, theirs, strict=True):
            if a.shape == b.shape:
                a.copy_(b)
            else:  # the first layer of an asymmetric actor: the sensor columns, zeros on the masked ones
                a.zero_()
                a[:, :width] = b
    vn = path.with_name(path.name.replace("model", "vecnormalize").replace(".zip", ".pkl"))
    with open(vn, "rb") as f:
        rms = pickle.load(f).obs_rms
    if widened:
        venv.obs_rms = FrozenRunningMeanStd.widened(rms, int(venv.obs_rms.mean.shape[0]))
    else:
        venv.obs_rms = FrozenRunningMeanStd.of(rms)


def run_imitation(model: BaseAlgorithm, venv: VecNormalize, cfg: TrainConfig, run: Path,
                  meta: dict[str, Any]) -> float:
    """The imitation phase (:func:`train.imitate.imitate`) at the full command ranges; saves its result as the
    checkpoint ``model_0`` and ``bc/`` (model + statistics); returns its wall-clock (s), which the run's counts."""
    t0 = time.perf_counter()
    tenv = find_train_env(venv)
    tenv.set_progress(1.0)

    def show(row: dict[str, float]) -> None:
        errs = " ".join(f"{row[k]:.4f}" for k in row if k.startswith("rmse_u"))
        print(f"imitation round {row['round']}: beta {row['beta']:.3f}, {row['samples']} samples, rmse [{errs}], "
              f"ends/min student {row['student_falls_per_min']:.2f} teacher {row['teacher_falls_per_min']:.2f}, "
              f"{row['wall_s']:.0f} s", file=sys.stderr)

    imitate(model, venv, cfg.imitation, run, cfg.seed, progress=show if cfg.progress else None,
            fit_threads=cfg.threads_for_updates)
    bc = run / "bc"
    bc.mkdir(exist_ok=True)
    model.save(str(bc / "model.zip"))
    venv.save(str(bc / "vecnormalize.pkl"))
    wall = time.perf_counter() - t0
    meta["imitation_wall_s"] = round(wall, 1)
    _write_json(run / "meta.json", meta)
    return wall


# =============================================================================================
# 3. A benchmark metric during training (for the training curve)
# =============================================================================================
def quick_metric(model: BaseAlgorithm, vecnorm: VecNormalize, cfg: TrainConfig) -> dict[str, float]:
    """Deterministic policy on the nominal robot over ``cfg.eval_scenarios``: mean linear-velocity RMSE (m/s,
    sqrt(rmse_xdot^2 + rmse_ydot^2) averaged over scenarios) and the number of falls. The policy is the exported
    one's structure (:class:`policies.action_map.NetworkPolicy`) around the SB3 network."""
    env = make_env()

    width = int(vecnorm.observation_space.shape[0])  # wider than the actor's input with a privileged critic

    def network(obs: np.ndarray) -> np.ndarray:
        x = np.zeros((1, width), dtype=np.float32)
        x[0, :obs.shape[0]] = obs  # the privileged columns stay 0: the actor zeroes them anyway
        return model.predict(vecnorm.normalize_obs(x), deterministic=True)[0][0]

    pol = NetworkPolicy(network, cfg.env.action.build(env.params, env.dt), cfg.env.decimation, env.dt)
    errs, falls = [], 0
    for s in sc.get(list(cfg.eval_scenarios)):
        log = run_episode(env, pol, s, 0)
        m = metrics.evaluate(log, s, env.dt, env.params.phase_resistance, env.params.back_emf_constant)
        errs.append(float(np.hypot(m["rmse_xdot"], m["rmse_ydot"])))
        falls += int(m["fell"])
    env.close()
    return {"lin_rmse": float(np.mean(errs)), "falls": falls}


# =============================================================================================
# 4. Stopping on Ctrl-C / SIGTERM, and the callback
# =============================================================================================
class StopRequest:
    """While installed: the first SIGINT or SIGTERM sets :attr:`requested` (training stops at the next step and
    saves); a second SIGINT raises KeyboardInterrupt (abort without saving)."""

    def __init__(self) -> None:
        self.requested: str | None = None
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = signal.Signals(signum).name
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


class TrainCallback(BaseCallback):
    """Curriculum progress, progress bar, checkpoints, training-curve points; stops on a :class:`StopRequest`."""

    def __init__(self, cfg: TrainConfig, run: Path, wall_offset: float, stop: StopRequest,
                 freeze: ActorFreeze | None = None) -> None:
        super().__init__()
        self.cfg, self.run, self.wall_offset, self.stop = cfg, run, wall_offset, stop
        self.freeze = freeze
        """after imitation: the actor stays frozen for the first ``imitation.critic_warmup`` decisions."""
        self.total = cfg.total_timesteps
        self.t0 = time.perf_counter()

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.bar = tqdm(total=self.total, initial=self.num_timesteps, unit="step", unit_scale=True, desc="train",
                        file=sys.stderr, mininterval=2.0, disable=not self.cfg.progress)
        every = self.cfg.checkpoint_every
        self.next_ckpt = (self.num_timesteps // every + 1) * every
        ev = self.cfg.eval_every or self.total + 1
        self.next_eval = (self.num_timesteps // ev + 1) * ev
        self.last_n = self.num_timesteps
        set_progress(self.training_env, self.num_timesteps / self.total)
        if self.freeze is not None and self.num_timesteps < self.cfg.imitation.critic_warmup:
            self.freeze.freeze()

    def wall(self) -> float:
        return self.wall_offset + time.perf_counter() - self.t0

    def _on_rollout_start(self) -> None:
        torch.set_num_threads(self.cfg.torch_threads)  # the envs' MuJoCo threads get the cores
        set_progress(self.training_env, self.num_timesteps / self.total)
        # where the run is (for a resume test and for a look from outside), not a checkpoint
        _write_json(self.run / "progress.json", {"timesteps": self.num_timesteps, "wall_s": self.wall()})

    def _on_step(self) -> bool:
        n = self.num_timesteps
        self.bar.update(n - self.last_n)
        self.last_n = n
        if self.freeze is not None and self.freeze.frozen and n >= self.cfg.imitation.critic_warmup:
            self.freeze.release()
        if n >= self.next_ckpt:
            self.save_checkpoint()
            self.next_ckpt += self.cfg.checkpoint_every
        if n >= self.next_eval:
            self.log_curve()
            self.next_eval += self.cfg.eval_every or float("inf")
        return self.stop.requested is None

    def _on_rollout_end(self) -> None:
        torch.set_num_threads(self.cfg.threads_for_updates)  # the update (PPO/SAC train) follows; the envs wait

    def save_checkpoint(self) -> Path:
        return checkpoints.save(self.model, self.run, self.wall(), self.cfg.keep_checkpoints,
                                self.cfg.keep_replay_buffers)

    def log_curve(self) -> None:
        buf = self.model.ep_info_buffer
        ret = float(np.mean([e["r"] for e in buf])) if buf else float("nan")
        length = float(np.mean([e["l"] for e in buf])) if buf else float("nan")
        q = quick_metric(self.model, self.model.get_vec_normalize_env(), self.cfg)
        self.logger.record("eval/lin_rmse", q["lin_rmse"])
        self.logger.record("eval/falls", q["falls"])
        self.logger.record("time/wall_s", self.wall())
        path = self.run / "curve.csv"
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


# =============================================================================================
# 5. A run
# =============================================================================================
def _resume_cmd(run: Path) -> str:
    return f"{Path(sys.executable).name} -m train.ppo --resume {run}"


class ResumeError(TrainConfigError):
    """A run folder that cannot be resumed (one line: what is wrong, what to do)."""


def read_meta(run: Path, cfg: TrainConfig) -> tuple[dict[str, Any], str | None]:
    """A run's ``meta.json`` and a note, or -- missing, cut or not an object -- a fresh one rebuilt from the config
    (the note says so; the unreadable file is kept as ``meta.json.broken``, so nothing is lost)."""
    path = run / "meta.json"
    try:
        meta = json.loads(path.read_text())
        if isinstance(meta, dict) and isinstance(meta.get("resumed", []), list):
            return meta, None
        why = "not a JSON object with a 'resumed' list"
    except FileNotFoundError:
        why = "missing"
    except (OSError, ValueError) as exc:
        why = f"unreadable ({type(exc).__name__})"
    meta = {"seed": cfg.seed, "git": git_revision(), "command": None, "config_file": None, "host": platform.node(),
            "cpus": os.cpu_count(), "torch_threads": cfg.torch_threads,
            "rebuilt": f"{_dt.datetime.now(_dt.timezone.utc).isoformat()}: meta.json was {why}"}
    return meta, f"{path} was {why}: rebuilt from config.yaml (earlier resumes and stops not known)"


def resume_checkpoint(run: Path, report: bool = True) -> Path | None:
    """The checkpoint a ``--resume`` continues from: the newest intact one (with ``report``, a line on stderr for
    each newer one skipped); None when the run has none yet. :class:`ResumeError` when it has some and none is
    intact."""
    ckpt, notes = checkpoints.latest_intact(run)
    for n in notes if report else ():
        print(f"train.ppo: skipping a damaged checkpoint: {n}", file=sys.stderr)
    if ckpt is None and notes:
        raise ResumeError(f"--resume {run}: no intact checkpoint ({len(notes)} damaged: {notes[0]}); nothing was "
                          "changed. Start a new run, or restore the checkpoints folder")
    return ckpt


def _commit_resume(run: Path, meta: dict[str, Any]) -> None:
    """Write a resumed run's ``meta.json``; an unreadable one it replaces is kept as ``meta.json.broken``."""
    if meta.pop("_broken", False) and (run / "meta.json").exists():
        os.replace(run / "meta.json", run / "meta.json.broken")
    _write_json(run / "meta.json", meta)


def command_line(argv: list[str]) -> str:
    """The training command that ``argv`` (the arguments after ``python -m train``) spells, as one shell line."""
    return shlex.join(["python", "-m", "train", *argv])


def train(cfg: TrainConfig, run: Path, *, resume: bool = False, config_file: str | None = None,
          final_eval: bool = True, command: str | None = None) -> int:
    """Train (or continue) the run in folder ``run``; 0 when done, :data:`EXIT_INTERRUPTED` when stopped.

    ``command``: the command line that started it (:func:`command_line`), recorded in ``meta.json`` and from there
    in the export's provenance. A resume continues from the newest intact checkpoint (:func:`resume_checkpoint`)
    and records itself in ``meta.json`` only once that checkpoint has loaded (a failed resume leaves the file as it
    was)."""
    run.mkdir(parents=True, exist_ok=True)
    ckpt = resume_checkpoint(run) if resume else None
    if resume:
        meta, note = read_meta(run, cfg)
        if note:
            print(f"train.ppo: {note}", file=sys.stderr)
            meta["_broken"] = True
        meta.setdefault("resumed", []).append({"at": _dt.datetime.now(_dt.timezone.utc).isoformat(),
                                               "git": git_revision(), "command": command})
    else:
        train_config.dump(cfg, run / "config.yaml")
        meta = {"seed": cfg.seed, "git": git_revision(), "command": command, "config_file": config_file,
                "started": _dt.datetime.now(_dt.timezone.utc).isoformat(), "host": platform.node(),
                "cpus": os.cpu_count(), "torch_threads": cfg.torch_threads}
        _write_json(run / "meta.json", meta)
    torch.set_num_threads(cfg.torch_threads)

    # --- envs (+ normalisation) and model, fresh or from the last checkpoint ---------------------------
    venv = make_vec_env(cfg, cfg.seed + len(meta.get("resumed", [])) * 7919)
    wall_offset, model = 0.0, None
    try:
        if ckpt is not None:
            venv = VecNormalize.load(str(checkpoints.companion(ckpt, "vecnormalize")), venv)
            venv.training = True
            model = ALGOS[cfg.algo].load(str(ckpt), env=venv, device="cpu", tensorboard_log=str(run / "tb"))
            buffer_note = ""
            if cfg.algo == "sac":
                rb = checkpoints.companion(ckpt, "replay")
                if rb.is_file():
                    model.load_replay_buffer(str(rb))
                    buffer_note = f", replay buffer {model.replay_buffer.size() * venv.num_envs} samples"
                else:
                    buffer_note = ", no replay buffer beside it: SAC restarts with an empty one"
            state = checkpoints.state(run)
            start = int(model.num_timesteps)
            wall_offset = float(state["wall_s"]) if state.get("timesteps") == start else 0.0
            print(f"resuming {run} from {ckpt.name} ({start} steps, {wall_offset:.0f} s{buffer_note})",
                  file=sys.stderr)
            _commit_resume(run, meta)  # the resume counts from here: the checkpoint has loaded
        else:
            if resume:
                print(f"no checkpoint in {run}: starting it from the beginning", file=sys.stderr)
                _commit_resume(run, meta)
            venv = make_normalizer(cfg, venv)
            model = make_model(cfg, venv, run / "tb")
            if cfg.init_from:
                init_actor(model, venv, Path(cfg.init_from))
            elif cfg.imitation.enabled:
                wall_offset = run_imitation(model, venv, cfg, run, meta)

        # --- learn, stopping cleanly on Ctrl-C / SIGTERM ----------------------------------------------------
        if isinstance(model, GuidedPPO) and model.bc_coef > 0:
            if ckpt is None:  # the RL phase starts here: the anchor is the actor as it is now (the clone)
                model.set_anchor()
            else:  # resumed: the clone the run started from, the decay where it was
                src = Path(cfg.init_from) if cfg.init_from else run / "bc" / "model.zip"
                model.set_anchor(GuidedPPO.load(str(src), device="cpu"), t0=model._anchor_t0)
        with StopRequest() as stop:
            warm = (cfg.imitation.enabled or cfg.init_from) and ckpt is None
            cb = TrainCallback(cfg, run, wall_offset, stop, ActorFreeze(model) if warm else None)
            if cfg.total_timesteps > 0:
                model.learn(total_timesteps=max(0, cfg.total_timesteps - int(model.num_timesteps)), callback=cb,
                            reset_num_timesteps=ckpt is None, tb_log_name="run", progress_bar=False)
            if stop.requested:
                path = cb.save_checkpoint()
                meta.setdefault("stopped", []).append({"signal": stop.requested, "timesteps": model.num_timesteps,
                                                       "wall_s": round(cb.wall(), 1)})
                _write_json(run / "meta.json", meta)
                what = "model, normalisation" + (", replay buffer" if cfg.algo == "sac" else "")
                print(f"stopped ({stop.requested}) at {model.num_timesteps} steps, saved {path} ({what}); "
                      f"resume: {_resume_cmd(run)}", file=sys.stderr)
                return EXIT_INTERRUPTED
        train_wall = cb.wall()
        final = run / "final"
        final.mkdir(exist_ok=True)
        model.save(str(final / "model.zip"))
        venv.save(str(final / "vecnormalize.pkl"))
    except KeyboardInterrupt:
        last = checkpoints.latest(run)
        where = f"the last checkpoint is {last.name}; resume: {_resume_cmd(run)}" if last else "no checkpoint yet"
        print(f"aborted without saving; {where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        venv.close()
    meta["train_wall_s"] = round(train_wall, 1)
    meta["timesteps"] = int(model.num_timesteps)
    meta["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
    _write_json(run / "meta.json", meta)
    phases = [f"imitation ({cfg.imitation.iterations} DAgger rounds)"] if cfg.imitation.enabled else []
    if model.num_timesteps or not phases:
        phases.append(f"{cfg.algo.upper()} {model.num_timesteps:,} decisions")
    print(f"trained: {' + '.join(phases)} in {train_wall:.0f} s -> {final}", file=sys.stderr)

    # --- export + eval summary --------------------------------------------------------------------------
    try:
        onnx_path, _ = export_run(run)
        if final_eval:
            summary = eval_summary(onnx_path, cfg.final_eval)
            (run / "eval_summary.json").write_text(json.dumps(summary, indent=2))
            print(json.dumps(summary, indent=2))
    except KeyboardInterrupt:
        print(f"interrupted after training: the model is in {final}; export it with "
              f"{Path(sys.executable).name} -m train.export {run}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _final_run(job: tuple[str, str, int, bool]) -> dict[str, Any]:
    """One run of the final evaluation: (policy name or path, scenario name, seed, randomised) -> its metrics. The
    policy is built for the default robot; a randomised robot is drawn from the seed (the benchmark's ranges)."""
    pol_name, scen_name, seed, randomised = job
    nominal = odd_gym.RobotParams.default()
    params, noise, _ = sample(seed, Randomization(), nominal) if randomised else (nominal, None, {})
    scen = sc.get(scen_name)[0]
    env = make_env(params, noise)
    try:
        log = run_episode(env, policies.make(pol_name, SimpleNamespace(params=nominal, dt=env.dt)), scen, seed)
    finally:
        env.close()
    return metrics.evaluate(log, scen, env.dt, params.phase_resistance, params.back_emf_constant)


def eval_summary(policy_path: Path, ecfg: FinalEval) -> dict[str, Any]:
    """The exported policy vs the PID on the paper's scenarios (nominal robot) and a few randomised robots (a quick
    look at the end of a run; the benchmark is ``python -m eval.benchmark``)."""
    names = list(ecfg.scenarios) if ecfg.scenarios is not None else [s for s in sc.SCENARIOS if s != "stand"]
    out: dict[str, Any] = {"policy": str(policy_path), "scenarios": names}
    for pol in (str(policy_path), "pid"):
        key = "learned" if pol != "pid" else "pid"
        res = parallel_map(_final_run, [(pol, n, 0, False) for n in names], workers=ecfg.workers)
        lin = [float(np.hypot(r["rmse_xdot"], r["rmse_ydot"])) for r in res]
        rjobs = [(pol, n, 1 + i, True) for n in names for i in range(ecfg.seeds)]
        rres = parallel_map(_final_run, rjobs, workers=ecfg.workers) if ecfg.seeds else []
        out[key] = {
            "lin_rmse_mean": float(np.mean(lin)),
            "rmse_xdot_mean": float(np.mean([r["rmse_xdot"] for r in res])),
            "rmse_ydot_mean": float(np.mean([r["rmse_ydot"] for r in res])),
            "rmse_phidot_mean": float(np.mean([r["rmse_phidot"] for r in res])),
            "falls_nominal": int(sum(int(r["fell"]) for r in res)),
            "success_randomised": f"{sum(int(r['success']) for r in rres)}/{len(rres)}",
        }
    out["lin_rmse_ratio"] = out["learned"]["lin_rmse_mean"] / out["pid"]["lin_rmse_mean"]
    return out


# =============================================================================================
# 6. Command line
# =============================================================================================
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "train/configs/ppo.yaml")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default runs/<algo>_<UTC time>)")
    ap.add_argument("--resume", type=Path, default=None, help="continue the run in this folder")
    ap.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE",
                    help="config overrides, e.g. seed=3 sac.gamma=0.98 env.action.base=null (repeatable)")
    ap.add_argument("--no-final-eval", action="store_true", help="skip the eval summary at the end")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    try:
        if args.out is not None and args.out.exists() and not args.out.is_dir():
            ap.error(f"--out {args.out} is a file, not a run folder")
        if args.resume is not None:
            if args.set:
                ap.error("--set with --resume: a run continues with the config it was started with")
            if args.out is not None:
                ap.error("--out with --resume: a run continues in its own folder")
            if not (args.resume / "config.yaml").is_file():
                ap.error(f"--resume {args.resume}: no config.yaml there (not a train.ppo run folder)")
            cfg, run = train_config.load_run(args.resume), args.resume
            resume_checkpoint(run, report=False)  # refuses here, before anything is built, when no checkpoint is intact
        else:
            cfg = train_config.load(args.config, args.set)
            stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d_%H%M%S")
            run = args.out or ROOT / "runs" / f"{cfg.algo}_{stamp}"
            if checkpoints.latest(run) is not None:
                ap.error(f"--out {run} holds a run already; continue it with --resume {run}, or pick another folder")
    except (TrainConfigError, OSError) as exc:
        print(f"train.ppo: {exc}", file=sys.stderr)
        return 2
    return train(cfg, run, resume=args.resume is not None, config_file=str(args.config),
                 final_eval=not args.no_final_eval, command=command_line(argv))


if __name__ == "__main__":
    sys.exit(main())
