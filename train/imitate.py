"""Imitation before RL: DAgger from the PID teacher on the vectorised training env, into the SB3 model's actor.

:func:`imitate` runs ``iterations`` rounds on the training env (:class:`train.vec_train.TrainVecEnv`, its
randomised robots, pushes, latency and random commands included). In round ``i`` a share ``beta_decay ** i`` of the
robots is driven by the teacher (with Gaussian noise ``noise`` on its outputs, for a wider spread of states) and the
rest by the student network (deterministic); every robot's input is labelled by the teacher
(:class:`train.teacher.PidTeacher`, whose labels follow the *applied* actions: the map's own states). The labelled
inputs are aggregated (the newest ``max_samples``) and the actor is fitted to them by weighted least squares
(``gradient_steps`` minibatch Adam steps per round; ``loss_weights`` per output, ``far_weight`` for the samples
pitched beyond ``far_pitch``). Round 0 is behaviour cloning on the teacher's own rollouts.

The input normalisation (VecNormalize's observation statistics, later baked into the exported graph) is computed
from round 0's inputs and then kept (:class:`FrozenRunningMeanStd`: also through the RL phase), so the fitted weights
and the statistics stay a pair. Per round ``imitation.csv`` in the run folder: samples, the fit's error per output
(held-out 5 %), episode ends (falls or slide end stops) per minute of student- and of teacher-driven robot time,
wall-clock.
"""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from odd_gym import layout
from odd_gym.params import RobotParams
from policies.pid import PidGains, load_gains
from train.config import Imitation
from train.teacher import PidTeacher, TeacherPolicy
from train.vec_train import TrainVecEnv

PITCH = layout.OBS_SLICES["tilt"].start


def actor_forward(model: BaseAlgorithm):
    """(function normalised inputs -> deterministic output in torch, the actor's parameters) of an SB3 PPO or
    SAC model: PPO's Gaussian mean, SAC's ``tanh`` of its mean (what the export writes)."""
    pol = model.policy
    if hasattr(pol, "mlp_extractor"):  # PPO
        params = list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters())
        feats = pol.pi_features_extractor  # identity, or the asymmetric actor's mask of the privileged columns

        def fwd(x: torch.Tensor) -> torch.Tensor:
            return pol.action_net(pol.mlp_extractor.policy_net(feats(x)))
    else:  # SAC
        actor = pol.actor
        params = list(actor.latent_pi.parameters()) + list(actor.mu.parameters())

        def fwd(x: torch.Tensor) -> torch.Tensor:
            return torch.tanh(actor.mu(actor.latent_pi(x)))
    return fwd, params


def teacher_gains(cfg: Imitation) -> PidGains:
    """The tuned PID's gains, the balance and steering loops' speed gains scaled by ``speed_gain_scale`` and
    ``steering_gain_scale``, without the steering and distance speed integrators unless ``loop_integrators``."""
    g = load_gains()
    g = dataclasses.replace(g, balance=dataclasses.replace(g.balance, kp_v=g.balance.kp_v * cfg.speed_gain_scale,
                                                           ki_v=g.balance.ki_v * cfg.speed_integral_scale),
                            steering=dataclasses.replace(g.steering, kp_v=g.steering.kp_v * cfg.steering_gain_scale))
    if cfg.loop_integrators:
        return g
    return dataclasses.replace(g, steering=dataclasses.replace(g.steering, ki_v=0.0),
                               distance=dataclasses.replace(g.distance, ki_v=0.0))


def teacher_policy(cfg: Any, params: RobotParams, dt: float) -> TeacherPolicy:
    """The training config ``cfg``'s teacher (its gains and reflex) driving its own ``ik`` map, as a one-robot policy:
    what the student imitates (``eval.teacher``, ``eval.reward_check``)."""
    return TeacherPolicy(cfg.env.action, params, dt, teacher_gains(cfg.imitation), cfg.imitation.reflex)


def find_train_env(venv: Any) -> TrainVecEnv:
    """The :class:`TrainVecEnv` under SB3's wrappers (VecNormalize -> Sb3VecEnv -> TrainVecEnv)."""
    v = venv
    for _ in range(5):
        if isinstance(v, TrainVecEnv):
            return v
        v = getattr(v, "venv", None)
    raise TypeError("imitation needs the native training vector env (env.action.base: ik)")


class FrozenRunningMeanStd(RunningMeanStd):
    """VecNormalize's observation statistics, no longer updated: the cloned weights were fitted to inputs normalised
    with exactly these, so the RL phase keeps them (a running update would shift every input under the clone).

    ``free_from``: the columns from this one on keep updating (the privileged critic's inputs, which a sensor-only
    clone has no statistics for: :meth:`widened`); None: all frozen."""

    free_from: int | None = None

    @classmethod
    def of(cls, rms: RunningMeanStd) -> FrozenRunningMeanStd:
        out = cls(shape=rms.mean.shape)
        out.mean, out.var, out.count = rms.mean.copy(), rms.var.copy(), rms.count
        return out

    @classmethod
    def widened(cls, rms: RunningMeanStd, width: int) -> FrozenRunningMeanStd:
        """``rms``'s statistics on its columns, frozen; ``width - len(rms.mean)`` more columns after them that
        update from the first batch on (mean 0, var 1, a count of 1e-4 until then)."""
        k = int(rms.mean.shape[0])
        if width < k:
            raise ValueError(f"widened: width {width} < the statistics' {k}")
        out = cls(shape=(width,))
        out.mean[:k], out.var[:k] = rms.mean, rms.var
        out.count = 1e-4
        out.free_from = k
        return out

    def update(self, arr: np.ndarray) -> None:
        k = self.free_from
        if k is None:
            return None
        mean, var = self.mean[:k].copy(), self.var[:k].copy()
        super().update(arr)
        self.mean[:k], self.var[:k] = mean, var
        return None


class _Normaliser:
    def __init__(self, vecnorm: VecNormalize) -> None:
        self.vn = vecnorm

    def set_from(self, x: np.ndarray) -> None:
        rms = self.vn.obs_rms
        rms.mean = x.mean(axis=0).astype(np.float64)
        rms.var = x.var(axis=0).astype(np.float64)
        rms.count = float(len(x))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.vn.normalize_obs(np.asarray(x, dtype=np.float32)).astype(np.float32)


def imitate(model: BaseAlgorithm, vecnorm: VecNormalize, cfg: Imitation, run: Path, seed: int,
            progress: Any = None, fit_threads: int | None = None) -> dict[str, float]:
    """DAgger rounds (see the module docstring) into ``model``'s actor and ``vecnorm``'s observation statistics;
    returns the last round's figures. ``fit_threads``: torch threads of the fits (the envs wait then); the
    collection keeps the caller's."""
    tenv = find_train_env(vecnorm)
    n = tenv.num_envs
    teacher = PidTeacher(tenv.amap, RobotParams.default(), gains=teacher_gains(cfg), reflex=cfg.reflex)
    fwd, params = actor_forward(model)
    opt = torch.optim.Adam(params, lr=cfg.learning_rate)
    w = torch.as_tensor(np.asarray(cfg.loss_weights if cfg.loss_weights is not None else
                                   [1.0] * tenv.single_action_space.shape[0], dtype=np.float32))
    rng = np.random.default_rng([0x1317, seed])
    norm = _Normaliser(vecnorm)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    rows: list[dict[str, float]] = []
    t0 = time.perf_counter()
    x, _ = tenv.reset(seed=seed * 1000)
    teacher.reset()
    for it in range(cfg.iterations):
        beta = cfg.beta_decay ** it
        by_teacher = rng.random(n) < beta
        student_steps = student_falls = teacher_steps = teacher_falls = 0
        bx = np.empty((cfg.steps, n, x.shape[1]), dtype=np.float32)
        by = np.empty((cfg.steps, n, tenv.single_action_space.shape[0]), dtype=np.float32)
        for k in range(cfg.steps):
            label = teacher.label(x)
            bx[k], by[k] = x, label
            u = label + cfg.noise * rng.standard_normal(label.shape)
            if it > 0 and not by_teacher.all():
                with torch.no_grad():
                    s = fwd(torch.as_tensor(norm(x))).numpy()
                u = np.where(by_teacher[:, None], u, s)
            x, _, term, trunc, info = tenv.step(np.clip(u, -1.0, 1.0))
            done = term | trunc
            student_steps += int((~by_teacher).sum())
            student_falls += int((term & ~by_teacher).sum())
            teacher_steps += int(by_teacher.sum())
            teacher_falls += int((term & by_teacher).sum())
            if done.any():
                teacher.reset(np.flatnonzero(done))
        xs.append(bx.reshape(-1, bx.shape[-1]))
        ys.append(by.reshape(-1, by.shape[-1]))
        if it == 0:
            norm.set_from(xs[0])
        while sum(len(a) for a in xs) > cfg.max_samples and len(xs) > 1:
            xs.pop(0)
            ys.pop(0)
        x_all = np.concatenate(xs)
        sw = np.where(np.abs(x_all[:, PITCH]) > cfg.far_pitch, cfg.far_weight, 1.0).astype(np.float32)
        collect_threads = torch.get_num_threads()
        torch.set_num_threads(fit_threads or collect_threads)
        try:
            fit = _fit(fwd, opt, w, norm(x_all), np.concatenate(ys), sw, cfg, rng)
        finally:
            torch.set_num_threads(collect_threads)
        row = {"round": it, "beta": beta, "samples": sum(len(a) for a in xs), **fit,
               "student_falls_per_min": (student_falls / (student_steps * tenv.dt / 60.0)
                                         if student_steps else float("nan")),
               "teacher_falls_per_min": (teacher_falls / (teacher_steps * tenv.dt / 60.0)
                                         if teacher_steps else float("nan")),
               "wall_s": time.perf_counter() - t0}
        rows.append(row)
        _write_csv(run / "imitation.csv", rows)
        if progress is not None:
            progress(row)
    vecnorm.obs_rms = FrozenRunningMeanStd.of(vecnorm.obs_rms)
    return rows[-1]


def _fit(fwd, opt, w: torch.Tensor, x: np.ndarray, y: np.ndarray, sw: np.ndarray, cfg: Imitation,
         rng: np.random.Generator) -> dict[str, float]:
    """``gradient_steps`` minibatch Adam steps on the weighted squared error; the held-out 5 %'s RMSE per output."""
    m = len(x)
    idx = rng.permutation(m)
    n_val = max(1, m // 20)
    val, tr = idx[:n_val], idx[n_val:]
    xt, yt, swt = torch.as_tensor(x), torch.as_tensor(y), torch.as_tensor(sw)
    for _ in range(cfg.gradient_steps):
        b = torch.as_tensor(tr[rng.integers(0, len(tr), cfg.batch_size)])
        loss = (((fwd(xt[b]) - yt[b]) ** 2 * w).mean(dim=1) * swt[b]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        vi = torch.as_tensor(val)
        err = torch.sqrt(((fwd(xt[vi]) - yt[vi]) ** 2).mean(dim=0)).numpy()
        std = yt[vi].std(dim=0).numpy()
    out = {f"rmse_u{i}": float(e) for i, e in enumerate(err)}
    out.update({f"std_u{i}": float(s) for i, s in enumerate(std)})
    return out


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    with open(path, "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        for r in rows:
            wr.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


class ActorFreeze:
    """Freeze (``requires_grad = False``) the actor's parameters and its log std (PPO's parameter, SAC's head) until
    :meth:`release`."""

    def __init__(self, model: BaseAlgorithm) -> None:
        _, params = actor_forward(model)
        log_std = getattr(model.policy, "log_std", None)  # PPO: a parameter
        if isinstance(log_std, torch.nn.Parameter):
            params = params + [log_std]
        actor = getattr(model.policy, "actor", None)  # SAC: the log std head
        if actor is not None:
            params = params + list(actor.log_std.parameters())
        self.params = params
        self.frozen = False

    def freeze(self) -> None:
        for p in self.params:
            p.requires_grad_(False)
        self.frozen = True

    def release(self) -> None:
        for p in self.params:
            p.requires_grad_(True)
        self.frozen = False
