"""The training config, typed: one dataclass per section, defaults in one place, unknown keys refused at every level.

    cfg = load("train/configs/sac.yaml", ["seed=2", "sac.gradient_steps=16"])   # YAML + --set overrides
    dump(cfg, run / "config.yaml")                                              # the resolved config, re-loadable

Sections: the run (:class:`TrainConfig`: algorithm, seed, budget, vectorisation, checkpoints, curve), ``normalize``
(:class:`Normalize`), ``policy`` (:class:`PolicyNet`, the actor's layers as the export reads them), one section per
algorithm (``ppo``: :class:`PpoSettings`, ``sac``: :class:`SacSettings`; only the running one is used and written
back), ``env`` (:class:`train.randomization.EnvSpec`: the task config overrides, randomisation, pushes, curriculum,
extra reward, the action map :class:`policies.action_map.ActionMapSpec`) and ``final_eval`` (:class:`FinalEval`).

The file is read by the one strict config loader (:mod:`odd_gym.loader`): a key that is not a field of its section is
refused with its path and the nearest known key (:class:`TrainConfigError`, a :class:`~odd_gym.errors.ConfigError`,
one line naming the file); a value of the wrong type likewise (an int where a float goes is taken; a float where an
int goes only if integral; NaN nowhere); a ``--set`` item is checked against its field when it is parsed. Configs
written before the sections were typed (``algo_kwargs``,
``sac_kwargs``, ``policy.vf_hidden``/``log_std_init``, the action keys directly under ``env``) are read with a
one-line note per moved key (:data:`LEGACY_MOVES`), so old run folders still resume.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from odd_gym import loader
from odd_gym.errors import ConfigError
from odd_gym.yamlio import YamlError, load_text
from train.randomization import EnvSpec
from train.teacher import Reflex


class TrainConfigError(ConfigError):
    """A training config with an unknown key, a value of the wrong type or an inconsistent setting."""


def _check_algo(obj: Any, positive: tuple[str, ...] = (), nonneg: tuple[str, ...] = (),
                unit: tuple[str, ...] = ()) -> None:
    """Refuse (ValueError, one line) an algorithm setting out of its range: SB3 would fail only after the envs and
    the run folder exist, or worse, train with it (a negative learning rate climbs the loss)."""
    for name in positive + nonneg + unit:
        v = getattr(obj, name)
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")
    for name in positive:
        if not getattr(obj, name) > 0:
            raise ValueError(f"{name} must be > 0, got {getattr(obj, name)}")
    for name in nonneg:
        if not getattr(obj, name) >= 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(obj, name)}")
    for name in unit:
        if not 0 < getattr(obj, name) <= 1:
            raise ValueError(f"{name} must lie in (0, 1], got {getattr(obj, name)}")


@dataclass(frozen=True)
class Normalize:
    """VecNormalize: running observation statistics (always) and return scaling (``reward``)."""

    reward: bool = True
    """scale rewards by a running estimate of the return's std (discounted with the running algorithm's gamma)."""
    clip_obs: float = 10.0
    """normalised observations are clipped to +-clip_obs."""


@dataclass(frozen=True)
class PolicyNet:
    """The actor network (what ``train/export.py`` writes into the ONNX graph)."""

    hidden: tuple[int, ...] = (128, 128)
    """units per hidden layer (the critics of SAC use the same)."""
    activation: Literal["tanh", "relu", "elu"] = "tanh"


@dataclass(frozen=True)
class PpoSettings:
    """``stable_baselines3.PPO`` (``algo: ppo``); per decision = SB3 timestep."""

    n_steps: int = 128
    """steps per env per update (x n_envs samples)."""
    batch_size: int = 2048
    n_epochs: int = 5
    learning_rate: float = 3.0e-4
    lr_final: float | None = None
    """the learning rate at the end of the run, reached linearly from ``learning_rate`` over ``total_timesteps``
    (SB3's ``LinearSchedule`` on the run's progress, so a resume continues the same line); None: constant."""
    gamma: float = 0.995
    """per decision (5 ms at decimation 1): a 1 s horizon."""
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.03
    vf_hidden: tuple[int, ...] | None = None
    """the critic's hidden layers (None: ``policy.hidden``)."""
    log_std_init: float | tuple[float, ...] = 0.0
    """initial log std of the Gaussian policy (of outputs in [-1, 1]); a list: one per output, in the action's
    order (e.g. the ``ik`` map's [forward acceleration, ydot, phidot, ddot corrections])."""
    bc_coef: float = 0.0
    """weight of the behaviour-cloning anchor to the actor the RL phase starts from (the clone;
    :class:`train.guided_ppo.GuidedPPO`); 0: plain PPO."""
    bc_decay_steps: int = 1_000_000
    """decisions over which ``bc_coef`` falls linearly to ``bc_final`` (counted from the start of the RL phase)."""
    bc_final: float = 0.0
    """the anchor's weight after ``bc_decay_steps`` (0: gone; <= ``bc_coef``)."""
    privileged_critic: bool = False
    """an asymmetric actor-critic (:mod:`train.asymmetric`): the critic also sees the plant's truth and the drawn
    robot; the actor, and so the exported policy, only the sensors' input."""

    def __post_init__(self) -> None:
        _check_algo(self, positive=("n_steps", "n_epochs", "learning_rate", "clip_range", "max_grad_norm",
                                    "bc_decay_steps"),
                    nonneg=("ent_coef", "vf_coef", "bc_coef", "bc_final"), unit=("gamma", "gae_lambda"))
        if self.bc_final > self.bc_coef:
            raise ValueError(f"bc_final must be <= bc_coef, got {self.bc_final} > {self.bc_coef}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 (PPO normalises advantages over a batch), got {self.batch_size}")
        if self.target_kl is not None and not (math.isfinite(self.target_kl) and self.target_kl > 0):
            raise ValueError(f"target_kl must be > 0 or null, got {self.target_kl}")
        if self.lr_final is not None and not (math.isfinite(self.lr_final) and 0 <= self.lr_final):
            raise ValueError(f"lr_final must be >= 0 or null, got {self.lr_final}")
        if isinstance(self.log_std_init, tuple) and not self.log_std_init:
            raise ValueError("log_std_init must be a number or a non-empty list, got []")

    def algo_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``GuidedPPO(...)`` (the network keys go to ``policy_kwargs``)."""
        d = dataclasses.asdict(self)
        for k in ("vf_hidden", "log_std_init", "privileged_critic", "lr_final"):
            d.pop(k)
        if self.lr_final is not None:
            from stable_baselines3.common.utils import LinearSchedule  # noqa: PLC0415 (SB3 loads torch, ~3 s: a config is read and checked without it)

            d["learning_rate"] = LinearSchedule(self.learning_rate, self.lr_final, 1.0)
        return d


@dataclass(frozen=True)
class SacSettings:
    """``stable_baselines3.SAC`` (``algo: sac``)."""

    buffer_size: int = 1_000_000
    """samples in the replay buffer (saved beside every checkpoint: ~190 MB at 1 M samples, 64 envs)."""
    batch_size: int = 512
    learning_rate: float = 3.0e-4
    gamma: float = 0.99
    train_freq: int = 16
    """vectorised steps between updates."""
    gradient_steps: int = 4
    """gradient steps per update."""
    learning_starts: int = 20_000
    tau: float = 0.005
    ent_coef: str | float = "auto"
    target_entropy: float | None = None
    """nats: the entropy SAC's automatic coefficient aims at (None: SB3's ``-action size``; lower keeps the
    exploration noise around a cloned actor small)."""
    log_std_init: float | None = None
    """start the actor's log std head at this constant (weights 0; None: SB3's init). After imitation, e.g. -3."""

    def __post_init__(self) -> None:
        _check_algo(self, positive=("buffer_size", "batch_size", "learning_rate", "train_freq", "tau"),
                    nonneg=("learning_starts",), unit=("gamma", "tau"))
        if self.gradient_steps == 0 or self.gradient_steps < -1:
            raise ValueError(f"gradient_steps must be >= 1 (or -1: as many as env steps), got {self.gradient_steps}")
        if isinstance(self.ent_coef, str):
            if not (self.ent_coef == "auto" or self.ent_coef.startswith("auto_")):
                raise ValueError(f"ent_coef must be a number >= 0, 'auto' or 'auto_<init>', got {self.ent_coef!r}")
        elif not (math.isfinite(self.ent_coef) and self.ent_coef >= 0):
            raise ValueError(f"ent_coef must be >= 0, got {self.ent_coef}")

    def algo_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``SAC(...)`` (``log_std_init`` is applied to the built actor)."""
        d = dataclasses.asdict(self)
        d.pop("log_std_init")
        if d["target_entropy"] is None:
            d["target_entropy"] = "auto"
        return d


@dataclass(frozen=True)
class Imitation:
    """Imitation before RL (:mod:`train.imitate`): DAgger from a teacher whose labels stay consistent with what was
    applied (:class:`train.teacher.PidTeacher`), on the training env; the RL phase then starts from the clone."""

    enabled: bool = False
    teacher: Literal["pid"] = "pid"
    iterations: int = 8
    """DAgger rounds; the first is driven by the teacher alone."""
    steps: int = 1000
    """vectorised steps per round (x ``n_envs`` labelled samples)."""
    beta_decay: float = 0.5
    """share of the robots the teacher drives in round i: ``beta_decay ** i`` (the rest: the student)."""
    noise: float = 0.05
    """std of the Gaussian noise on the teacher-driven robots' outputs (a wider spread of states to label)."""
    gradient_steps: int = 1000
    """minibatch steps of the fit after each round (on the aggregated data)."""
    batch_size: int = 4096
    learning_rate: float = 1.0e-3
    max_samples: int = 3_000_000
    """the aggregate keeps the newest this many samples."""
    critic_warmup: int = 200_000
    """decisions of the RL phase with the actor frozen, so the critic learns the clone's values before the actor
    follows its gradients (an untrained critic would undo the clone)."""
    loss_weights: tuple[float, ...] | None = None
    """per-output weights of the squared error (None: all 1)."""
    far_weight: float = 1.0
    """weight of the samples with |pitch| > ``far_pitch`` (pushed or falling: most of the squared error sits there,
    and a smaller weight buys precision where the robot drives)."""
    far_pitch: float = 0.15
    """rad."""
    loop_integrators: bool = True
    """the teacher's steering and distance cascades keep their speed-loop integrators (the tuned PID's); false:
    ki_v 0 there, so every label is a function of the network's input (the yaw and spacing position loops on the
    map's integrals still remove steady errors)."""
    speed_gain_scale: float = 1.0
    """the teacher's balance-loop speed gain ``kp_v`` times this (1.1: xdot tracking 2.6 % closer, docs/training.md)."""
    speed_integral_scale: float = 1.0
    """the teacher's balance-loop speed integral gain ``ki_v`` times this (the tuned one, 0.013 rad/m, is too small
    for a clone to learn: its small output bias at rest then makes it creep)."""
    steering_gain_scale: float = 1.0
    """the teacher's steering speed gain ``kp_v`` times this (1.5: phidot 4.6 % closer, docs/training.md)."""
    reflex: Reflex = field(default_factory=Reflex)
    """what the teacher adds to the PID's law against pushes (:class:`train.teacher.Reflex`; off by default)."""


@dataclass(frozen=True)
class FinalEval:
    """The eval summary after training (``eval_summary.json``; ``--no-final-eval`` skips it)."""

    scenarios: tuple[str, ...] | None = None
    """paper scenarios to run (None: all but ``stand``)."""
    seeds: int = 3
    """randomised robots per scenario (0: nominal robot only)."""
    workers: int = 2


@dataclass(frozen=True)
class TrainConfig:
    """One training run (``python -m train.ppo``)."""

    algo: Literal["ppo", "sac"] = "ppo"
    seed: int = 1
    total_timesteps: int = 3_000_000
    """decisions (SB3 timesteps) = env steps / decimation, of the RL phase (0 with imitation: the clone is the
    result)."""
    torch_threads: int = 1
    """torch threads while the envs collect (the envs' MuJoCo threads need the cores then)."""
    update_threads: int = 0
    """torch threads during the network updates (PPO/SAC ``train``, the imitation fits), when the envs wait;
    0: ``torch_threads``. More than one torch thread (here or in ``torch_threads``; ``n_workers`` does not) may
    change the exported bits: torch splits a long reduction across threads, so the last bits may differ from a
    1-thread run's (at e2e.yaml's sizes 1 and 2 update threads were measured the same; docs/training.md,
    "Reproducibility"). Keep 1 for a run that is to be reproduced."""
    n_workers: int = 2
    """physics threads of the training env (MuJoCo's, :class:`train.vec_train.TrainVecEnv`: all robots in one
    process)."""
    n_envs: int = 64
    checkpoint_every: int = 250_000
    """decisions between checkpoints; a kill loses at most this many."""
    keep_checkpoints: int = 3
    """newest checkpoints kept (model + normalisation)."""
    keep_replay_buffers: int = 1
    """SAC: newest checkpoints that keep their replay buffer too (each is large)."""
    eval_every: int = 250_000
    """decisions between points of the training curve (``curve.csv``; 0: none)."""
    eval_scenarios: tuple[str, ...] = ("a_square",)
    progress: bool = True
    """the tqdm bar on stderr."""
    normalize: Normalize = field(default_factory=Normalize)
    policy: PolicyNet = field(default_factory=PolicyNet)
    ppo: PpoSettings = field(default_factory=PpoSettings)
    sac: SacSettings = field(default_factory=SacSettings)
    env: EnvSpec = field(default_factory=EnvSpec)
    final_eval: FinalEval = field(default_factory=FinalEval)
    imitation: Imitation = field(default_factory=Imitation)
    init_from: str | None = None
    """a ``model.zip`` of the same algorithm and actor (e.g. another run's ``bc/model.zip``): its actor's weights and
    the observation statistics of the ``vecnormalize.pkl`` beside it start this run instead of the imitation phase
    (the critic warm-up still applies)."""

    @property
    def threads_for_updates(self) -> int:
        """torch threads of the network updates (:attr:`update_threads`, or :attr:`torch_threads` if 0)."""
        return self.update_threads or self.torch_threads

    def __post_init__(self) -> None:
        for name in ("n_envs", "n_workers", "checkpoint_every", "keep_checkpoints", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.total_timesteps < 0 or (self.total_timesteps == 0 and not (self.imitation.enabled or self.init_from)):
            raise ValueError(f"total_timesteps must be >= 1 (0: imitation only), got {self.total_timesteps}")
        if self.update_threads < 0:
            raise ValueError(f"update_threads must be >= 0 (0: torch_threads), got {self.update_threads}")
        if self.eval_every < 0 or self.keep_replay_buffers < 0:
            raise ValueError("eval_every and keep_replay_buffers must be >= 0")
        if (self.imitation.enabled or self.init_from) and (self.env.action.base != "ik" or self.env.decimation != 1):
            raise ValueError("imitation: the PID teacher labels the ik map at every step (env.action.base: ik, "
                             "env.decimation: 1)")
        if self.ppo.privileged_critic and self.algo != "ppo":
            raise ValueError("ppo.privileged_critic is PPO's (algo: ppo)")
        stds, n_out = self.ppo.log_std_init, self.env.action.output_size
        if isinstance(stds, tuple) and len(stds) != n_out:
            raise ValueError(f"ppo.log_std_init: {len(stds)} values for {n_out} action outputs")

    @property
    def dt(self) -> float:
        """s: the policy period (``env.config.policy_dt``), recorded in the exported metadata."""
        return self.env.config.policy_dt

    @property
    def algo_settings(self) -> PpoSettings | SacSettings:
        """The running algorithm's section (its gamma discounts VecNormalize's return estimate too)."""
        return self.ppo if self.algo == "ppo" else self.sac

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """Plain YAML-able data (:func:`odd_gym.loader.to_plain`: tuples as lists), without the unused algorithm's
    section."""
    d: dict[str, Any] = loader.to_plain(cfg)
    d.pop("sac" if cfg.algo == "ppo" else "ppo")
    return d


# =============================================================================================
# Overrides, legacy layouts, files
# =============================================================================================
def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``key.sub=value`` items (values parsed as YAML) applied to the raw config; an unknown path or a value of the
    wrong type for its field is refused naming the item (``--set sac.gama=0.9: sac.gama: unknown key; ...``)."""
    for item in overrides:
        key, eq, text = item.partition("=")
        source = f"--set {item}"
        if not eq or not key:
            raise TrainConfigError(f"{source}: expected KEY=VALUE, e.g. seed=3 or sac.gamma=0.98")
        parts = key.split(".")
        tp = loader.field_type(TrainConfig, parts, source=source, error=TrainConfigError)
        try:
            value = load_text(text, source)
        except YamlError as exc:
            raise TrainConfigError(str(exc)) from None
        loader.convert(value, tp, source=source, where=key, error=TrainConfigError)  # its type, before the rest
        node = raw
        for p in parts[:-1]:
            nxt = node.get(p)
            if not isinstance(nxt, dict):
                nxt = node[p] = {}
            node = nxt
        node[parts[-1]] = value
    return raw


#: (old path, new path) of keys moved when the config became typed.
LEGACY_MOVES = (
    ("dt", "env.config.policy_dt"),
    ("algo_kwargs", "ppo"),
    ("sac_kwargs", "sac"),
    ("policy.vf_hidden", "ppo.vf_hidden"),
    ("policy.log_std_init", "ppo.log_std_init"),
    *((f"env.{k}", f"env.action.{k}") for k in ("base", "correction", "residual_scale", "loop_scale", "washout_s")),
)


#: Keys retired with what they chose: ``vec_env`` (blocks / dummy / subproc: how the per-robot training envs were
#: vectorised; every config now trains on the one native vector env, train/vec_train.py).
LEGACY_DROPS = ("vec_env",)


def migrate_legacy(raw: dict[str, Any], notes: list[str] | None = None) -> dict[str, Any]:
    """Move the keys of :data:`LEGACY_MOVES` to their typed place and drop those of :data:`LEGACY_DROPS` (a note
    per key)."""
    for old in LEGACY_DROPS:
        if old in raw:
            raw.pop(old)
            if notes is not None:
                notes.append(f"{old} dropped (retired)")
    for old, new in LEGACY_MOVES:
        *opath, okey = old.split(".")
        node = raw
        for p in opath:
            node = node.get(p) if isinstance(node, dict) else None
        if not isinstance(node, dict) or okey not in node:
            continue
        value = node.pop(okey)
        *npath, nkey = new.split(".")
        dst = raw
        for p in npath:
            dst = dst.setdefault(p, {})
        if nkey in dst:
            raise TrainConfigError(f"{old} (old layout) and {new} are both set; keep {new}")
        dst[nkey] = value
        if notes is not None:
            notes.append(f"{old} -> {new}")
    env_cfg = raw.get("env", {}).get("config") if isinstance(raw.get("env"), dict) else None
    if isinstance(env_cfg, dict) and "reward" in env_cfg and "reward_kind" not in env_cfg:
        env_cfg["reward_kind"] = "kernels"  # written before ODD-v1: the exp kernels were the reward
        if notes is not None:
            notes.append("env.config.reward (before ODD-v1) -> reward_kind kernels")
    return raw


def from_dict(raw: dict[str, Any], overrides: list[str] | None = None,
              source: str = "training config") -> TrainConfig:
    """A :class:`TrainConfig` from the raw mapping (old layouts moved, overrides applied, everything checked by
    :func:`odd_gym.loader.build`; ``source`` starts the messages)."""
    notes: list[str] = []
    raw = migrate_legacy(copy.deepcopy(dict(raw or {})), notes)
    if notes:
        print(f"note: {source} uses the old config layout, read as: {', '.join(notes)}", file=sys.stderr)
    raw = apply_overrides(raw, list(overrides or []))
    return loader.build(TrainConfig, raw, source=source, error=TrainConfigError)


def load(path: str | Path, overrides: list[str] | None = None) -> TrainConfig:
    """The YAML config at ``path`` with ``--set`` overrides."""
    what = "training config"
    raw = loader.read_mapping(path, what, error=TrainConfigError,
                              empty=f" (or only comments): refused rather than starting a "
                                    f"{TrainConfig.total_timesteps:,}-step run of the defaults; name at least algo "
                                    "and total_timesteps (train/configs/ppo.yaml is an example)")
    cfg = from_dict(raw, overrides, f"{what} {path}")
    if "total_timesteps" not in raw and not any(o.partition("=")[0] == "total_timesteps" for o in overrides or []):
        raise TrainConfigError(f"training config {path} names no total_timesteps: refused rather than starting a "
                               f"{TrainConfig.total_timesteps:,}-step run of the default (a file cut short?); "
                               "name it in the file or with --set total_timesteps=N")
    return cfg


def load_run(run: str | Path) -> TrainConfig:
    """The resolved config a run folder was started with."""
    return load(Path(run) / "config.yaml")


def dump(cfg: TrainConfig, path: str | Path) -> None:
    """Write ``cfg`` as YAML (every value, defaults included; :func:`load` reads it back to the same config)."""
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
