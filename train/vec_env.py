"""The training vector env: :func:`make_vec_env` (the one place it is built) and :class:`BlockSubprocVecEnv`.

Everything the training script needs from the vector env goes through two functions here: :func:`make_vec_env`
(an SB3 ``VecEnv`` of ``cfg.n_envs`` training robots) and :func:`set_progress` (the curriculum's hook). Policies
without a PID base train on the native vector env (:class:`train.vec_train.TrainVecEnv`: all robots in one
process on the batched plant); those with the PID base (stateful, one per robot) on ``BlockSubprocVecEnv``, whose
worker processes ignore SIGINT: a Ctrl-C reaches the training process, which stops and saves (``train/ppo.py``),
while its workers keep serving it until it closes them.

``BlockSubprocVecEnv``: a vectorised env for few cores: ``n_workers`` processes, each stepping a *block* of envs in
turn.

SB3's SubprocVecEnv runs one env per process (16 envs on 2 cores: 16 processes and 16 pipe round trips per
step); DummyVecEnv runs them all in the main process (one core for the envs). Here 2 workers x 8 envs step in
parallel on the 2 cores with one round trip per worker per step, while the main process runs the network.
Same auto-reset semantics as SB3 (``terminal_observation`` in the info of a finished env).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv

from train.randomization import make_env_fn
from train.vec_adapter import Sb3VecEnv
from train.vec_train import TrainVecEnv

if TYPE_CHECKING:
    from train.config import TrainConfig


def make_vec_env(cfg: TrainConfig, seed: int) -> VecEnv:
    """``cfg.n_envs`` training robots as an SB3 ``VecEnv``.

    Without a PID base (``env.action.base`` null or ``ik``): :class:`train.vec_train.TrainVecEnv` (the native
    vector env, one process, robot ``i`` seeded ``seed * 1000 + i``, ``cfg.n_workers`` physics threads) behind
    :class:`train.vec_adapter.Sb3VecEnv`, which reports the episodes itself. With a PID base (stateful, per robot):
    ``cfg.n_envs`` :class:`train.randomization.TrainEnv` (env ``i`` seeded ``seed * 1000 + i``) vectorised as
    ``cfg.vec_env`` says, wrapped in ``VecMonitor``."""
    if cfg.env.action.base != "pid":
        return Sb3VecEnv(TrainVecEnv(cfg.env, cfg.n_envs, seed=seed, nthread=cfg.n_workers), seed=seed * 1000)
    fns = [make_env_fn(cfg.env, seed * 1000 + i) for i in range(cfg.n_envs)]
    if cfg.vec_env == "blocks":
        venv: VecEnv = BlockSubprocVecEnv(fns, n_workers=cfg.n_workers)
    elif cfg.vec_env == "subproc":
        venv = SubprocVecEnv([_IgnoreSigint(fn) for fn in fns], start_method="fork")
    else:
        venv = DummyVecEnv(fns)
    return VecMonitor(venv)


def set_progress(venv: VecEnv, progress: float) -> None:
    """Tell every env the training progress in [0, 1] (the curriculum scales command ranges and pushes by it)."""
    venv.env_method("set_progress", float(progress))


class _IgnoreSigint:
    """An env factory that, called in a worker process, makes the worker ignore SIGINT first."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn

    def __call__(self) -> Any:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self.fn()


def _worker(remote, parent_remote, fns_wrapper) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the training process handles Ctrl-C and closes us
    parent_remote.close()
    envs = [fn() for fn in fns_wrapper.var]
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                obs, rews, dones, infos = [], [], [], []
                for env, a in zip(envs, data, strict=True):
                    o, r, term, trunc, info = env.step(a)
                    done = term or trunc
                    info["TimeLimit.truncated"] = trunc and not term
                    if done:
                        info["terminal_observation"] = o
                        o, _ = env.reset()
                    obs.append(o)
                    rews.append(r)
                    dones.append(done)
                    infos.append(info)
                remote.send((np.stack(obs), np.array(rews), np.array(dones), infos))
            elif cmd == "reset":
                remote.send(np.stack([env.reset(seed=s)[0] for env, s in zip(envs, data, strict=True)]))
            elif cmd == "env_method":
                name, args, kwargs = data
                remote.send([getattr(env, name)(*args, **kwargs) for env in envs])
            elif cmd == "get_attr":
                remote.send([getattr(env, data) for env in envs])
            elif cmd == "set_attr":
                for env in envs:
                    setattr(env, data[0], data[1])
                remote.send(None)
            elif cmd == "close":
                for env in envs:
                    env.close()
                remote.close()
                break
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        pass


class BlockSubprocVecEnv(VecEnv):
    """``len(env_fns)`` envs on ``n_workers`` processes (contiguous blocks)."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]], n_workers: int = 2, start_method: str = "fork"):
        n = len(env_fns)
        n_workers = max(1, min(n_workers, n))
        self.blocks = np.array_split(np.arange(n), n_workers)
        ctx = mp.get_context(start_method)
        self.remotes, self.processes = [], []
        for blk in self.blocks:
            remote, work_remote = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(work_remote, remote,
                                                  CloudpickleWrapper([env_fns[i] for i in blk])), daemon=True)
            p.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(p)
        probe = env_fns[0]()
        super().__init__(n, probe.observation_space, probe.action_space)
        probe.close()
        self._seeds: list[int | None] = [None] * n
        self.closed = False

    def step_async(self, actions: np.ndarray) -> None:
        for remote, blk in zip(self.remotes, self.blocks, strict=True):
            remote.send(("step", actions[blk]))

    def step_wait(self):
        res = [r.recv() for r in self.remotes]
        obs = np.concatenate([x[0] for x in res])
        rews = np.concatenate([x[1] for x in res]).astype(np.float32)
        dones = np.concatenate([x[2] for x in res])
        infos = [i for x in res for i in x[3]]
        return obs, rews, dones, infos

    def reset(self):
        for remote, blk in zip(self.remotes, self.blocks, strict=True):
            remote.send(("reset", [self._seeds[i] for i in blk]))
        obs = np.concatenate([r.recv() for r in self.remotes])
        self._seeds = [None] * self.num_envs
        return obs

    def seed(self, seed: int | None = None):
        self._seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        return self._seeds

    def close(self) -> None:
        if self.closed:
            return
        for r in self.remotes:
            try:
                r.send(("close", None))
            except (BrokenPipeError, EOFError, OSError):  # a worker that died already
                pass
        for p in self.processes:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        self.closed = True

    def _targets(self, indices):
        idx = self._get_indices(indices)
        return [(w, [j for j, i in enumerate(blk) if i in idx]) for w, blk in enumerate(self.blocks)]

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        out = []
        for w, sel in self._targets(indices):
            self.remotes[w].send(("env_method", (method_name, method_args, method_kwargs)))
            res = self.remotes[w].recv()
            out += [res[j] for j in sel]
        return out

    def get_attr(self, attr_name: str, indices=None):
        out = []
        for w, sel in self._targets(indices):
            self.remotes[w].send(("get_attr", attr_name))
            res = self.remotes[w].recv()
            out += [res[j] for j in sel]
        return out

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        for r in self.remotes:
            r.send(("set_attr", (attr_name, value)))
            r.recv()

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))
