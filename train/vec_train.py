"""The training env: N robots of the native vector env (:class:`odd_gym.vector_env.OddVectorEnv`, one process) with
the training features of the config's ``env`` section (:class:`train.randomization.EnvSpec`), for every action map.

:class:`TrainVecEnv` is a Gymnasium ``VectorEnv`` (``SAME_STEP`` autoreset: an ended robot is reset within the
step, its last network input in ``infos["final_obs"]``) whose observation is the network's input (the observation,
then the action map's extra inputs, :meth:`policies.action_map.BatchMap.inputs`) and whose action is the network's
output ``u``; :class:`train.vec_adapter.Sb3VecEnv` makes it an SB3 ``VecEnv``. Per robot:

* randomised robots: the benchmark's ranges (:func:`odd_gym.randomization.sample`, widened by ``widen``) plus motor
  and slide friction, ``nominal_p`` nominal robots with the default sensor noise, a new robot at the first reset after
  ``resample_steps`` steps on the current one (:meth:`OddVectorEnv.set_robot`, a model compile ~20 ms);
* random pushes (Poisson, ``rate`` per second, ``U(min, max)`` N s x curriculum, random horizontal direction);
* an action latency of one policy step on a ``action_latency_p`` share of the randomised robots;
* the command curriculum (``set_progress``: the task config's command ranges scaled, :meth:`OddVectorEnv.set_config`)
  and push impulses scaled alike;
* the extra reward terms (:class:`train.randomization.ExtraReward`), the action map
  (:meth:`policies.action_map.ActionMapSpec.build_batch`, for the nominal robot as on the robot; a PID base is one
  :class:`policies.pid.CascadePid` of N robots), decisions held for
  ``decimation`` env steps (the reward is their mean). A robot whose episode ends inside a held decision is reset at
  once and runs the rest of that decision on the held output of its old episode (a start-up of at most
  ``decimation - 1`` steps that its new episode does not count).

Every one of these draws from generators of its own (seeded from the run's seed), never from the vector env's own
per-robot streams, so the env's trajectories stay those of a single ``ODD-v0`` under the same actions. The previous
action in the observation is the *commanded* one (with latency the applied one lags it), as the robot runtime
records it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_PITCH
from odd_gym.randomization import Randomization, sample
from odd_gym.vector_env import OddVectorEnv
from train.asymmetric import PRIVILEGED, PRIVILEGED_ROBOT
from train.randomization import EnvSpec, widen_ranges

PREV = layout.OBS_SLICES["prev_action"]
#: Salts of the training features' generators (apart from the env's own streams and from each other).
_SALT_ROBOT, _SALT_PUSH = 0x70B0, 0x9054


def curriculum_config(spec: EnvSpec, progress: float) -> EnvConfig:
    """The task config at training progress ``progress`` in [0, 1]: command ranges scaled by the curriculum."""
    s = spec.curriculum.scale(progress)
    c = spec.config.commands
    cmds = dataclasses.replace(c, xdot_max=c.xdot_max * s, ydot_max=c.ydot_max * s, phidot_max=c.phidot_max * s,
                               ddot_max=c.ddot_max * s)
    return spec.config.replace(commands=cmds)


class TrainVecEnv(VectorEnv):
    """``n`` training robots in one process; see the module docstring. ``nthread``: MuJoCo's physics threads."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, spec: EnvSpec, n: int, seed: int = 0, nthread: int | None = None,
                 contact: str = "virtual", privileged: bool = False) -> None:
        self.spec = spec
        self.num_envs = n = int(n)
        self.nominal = RobotParams.default()
        self.progress = 0.0
        self._scale = spec.curriculum.scale(0.0)
        self.venv = OddVectorEnv(n, params=self.nominal, config=curriculum_config(spec, 0.0), contact=contact,
                                 max_episode_steps=None, autoreset_mode=AutoresetMode.NEXT_STEP, nthread=nthread)
        self.dt = self.venv.dt
        self.decimation = spec.decimation
        self.max_episode_steps = spec.max_episode_steps
        self.amap = spec.action.build_batch(self.nominal, self.dt, n)
        base = Randomization.extended() if spec.randomization.extended else Randomization()
        self.ranges = widen_ranges(base, spec.randomization.widen)
        self._seed = int(seed)
        self._robot_rng = np.random.default_rng([_SALT_ROBOT, self._seed])
        self._push_rng = np.random.default_rng([_SALT_PUSH, self._seed])
        self.privileged = bool(privileged)
        self.actor_inputs = spec.action.input_size
        width = self.actor_inputs + (len(PRIVILEGED) if self.privileged else 0)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(width,), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(spec.action.output_size,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.latency = np.zeros(n, dtype=bool)
        self._pending = np.zeros((n, 4))
        self._robot_steps = np.zeros(n, dtype=np.int64)
        self._drawn = np.zeros(n, dtype=bool)
        self._steps = np.zeros(n, dtype=np.int64)
        self._calm = np.zeros(n)  # s since each robot's last push, new command or reset (extra_reward.rel_settle_s)
        self._cmd_prev = np.zeros((n, 4))
        self._u_prev = np.zeros((n, spec.action.output_size))
        self._obs = np.zeros((n, layout.OBS_SIZE))
        self._x = np.zeros((n, width), dtype=np.float32)
        self._robot_truth = np.zeros((n, len(PRIVILEGED_ROBOT)))  # the drawn robot's privileged part
        p = spec.pushes
        self._push_p = p.rate * self.dt if p.enabled else 0.0

    # -- curriculum hook -----------------------------------------------------------------------------
    def set_progress(self, progress: float) -> None:
        """Training progress in [0, 1]: the command ranges and push impulses follow the curriculum."""
        self.progress = float(progress)
        s = self.spec.curriculum.scale(self.progress)
        if s != self._scale:
            self._scale = s
            self.venv.set_config(curriculum_config(self.spec, self.progress))

    # -- robots ----------------------------------------------------------------------------------------
    def _draw_robot(self, r: int) -> None:
        rnd, rng = self.spec.randomization, self._robot_rng
        if rnd.enabled and rng.random() >= rnd.nominal_p:
            params, noise, drawn = sample(int(rng.integers(2**31)) + 1_000_000, self.ranges, self.nominal)
            mf = rng.uniform(*rnd.motor_friction_scale)
            sf = rng.uniform(*rnd.slide_friction_scale)
            params = params.replace(motor_coulomb_friction=params.motor_coulomb_friction * mf,
                                    motor_viscous_friction=params.motor_viscous_friction * mf,
                                    slide_friction=params.slide_friction * sf)
            self.latency[r] = bool(rng.random() < rnd.action_latency_p)
            robot = {**drawn, "motor_friction_scale": mf,
                     "slide_friction_scale": sf * drawn.get("slide_friction_scale", 1.0)}
        else:
            params, noise = self.nominal, self.venv.nominal_noise
            self.latency[r] = False
            robot = {"ground_friction": params.ground_friction}
        robot["latency"] = float(self.latency[r])
        self._robot_truth[r] = [robot.get(k, 1.0) for k in PRIVILEGED_ROBOT]  # a factor not drawn is 1
        self.venv.set_robot(r, params, noise)
        self._robot_steps[r] = 0
        self._drawn[r] = True

    def _reset_rows(self, rows: np.ndarray, seed: int | None = None) -> np.ndarray:
        """Reset robots ``rows`` (a new randomised robot first where one is due); their network inputs."""
        for r in rows.tolist():
            if not self._drawn[r] or self._robot_steps[r] >= self.spec.randomization.resample_steps:
                self._draw_robot(r)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[rows] = True
        obs, _ = self.venv.reset(seed=seed, options={"reset_mask": mask})
        self._obs[rows] = obs[rows]
        self._pending[rows] = 0.0
        self._steps[rows] = 0
        self._calm[rows] = 0.0
        self._u_prev[rows] = 0.0
        self.amap.reset(rows)
        self._x[rows, :self.actor_inputs] = self.amap.inputs(self._obs[rows], rows)
        if self.privileged:
            self._x[rows, self.actor_inputs:] = self._privileged(rows)
        return self._x[rows]

    def _privileged(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(m, len(PRIVILEGED)): the truth of the plant and the drawn robot of robots ``rows`` (all when None)."""
        truth = self.venv.task.plant.truth
        sel = slice(None) if rows is None else rows
        return np.concatenate([truth[sel, T_PITCH:T_D + 1], self._robot_truth[sel]], axis=1)

    # -- Gymnasium API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"TrainVecEnv.reset takes no options, got {sorted(options)}")
        if seed is not None:
            self._seed = int(seed)
            self._robot_rng = np.random.default_rng([_SALT_ROBOT, self._seed])
            self._push_rng = np.random.default_rng([_SALT_PUSH, self._seed])
        self._reset_rows(np.arange(self.num_envs), seed=None if seed is None else int(seed))
        return self._x.copy(), {}

    def _push(self) -> None:
        hits = np.flatnonzero(self._push_rng.random(self.num_envs) < self._push_p)
        p, rng = self.spec.pushes, self._push_rng
        for r in hits.tolist():
            ang = rng.uniform(0.0, 2.0 * math.pi)
            j = rng.uniform(p.min_impulse, p.max_impulse) * self._scale
            self.venv.push(r, [j * math.cos(ang), j * math.sin(ang)], p.duration)
            self._calm[r] = 0.0

    def step(self, actions: Any):
        n = self.num_envs
        u = np.clip(np.asarray(actions, dtype=np.float64).reshape(n, -1), -1.0, 1.0)
        du = u - self._u_prev
        self._u_prev = u.copy()
        total = np.zeros(n)
        count = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        fell = np.zeros(n, dtype=bool)
        final_x = np.empty(n, dtype=object)
        final_x[:] = None
        ended = np.zeros(n, dtype=bool)  # ended during this decision (their later substeps are not counted)
        xr = self.spec.extra_reward
        for _ in range(self.decimation):
            a = self.amap(u, self._obs)
            if self._push_p:
                self._push()
            applied = np.where(self.latency[:, None], self._pending, a)
            self._pending = a
            obs, reward, term, _, info = self.venv.step(applied)
            if xr.tracking:
                cmd = info["command"]
                calm = None
                if xr.rel_settle_s:  # the settle clock only where a term reads it (a hot path)
                    self._calm = np.where((cmd != self._cmd_prev).any(axis=1), 0.0, self._calm + self.dt)
                    self._cmd_prev[:] = cmd
                    calm = self._calm
                reward = reward - xr.penalty(info["body_velocity"], cmd, calm, self.amap.x_int if xr.pos_sq else None)
            obs = np.asarray(obs, dtype=np.float64)
            obs[:, PREV] = a  # what the policy commanded (the robot runtime records the same)
            self._obs = obs
            self._x[:, :self.actor_inputs] = self.amap.inputs(obs)
            if self.privileged:
                self._x[:, self.actor_inputs:] = self._privileged()
            self._steps += 1
            self._robot_steps += 1
            live = ~ended
            total[live] += reward[live]
            count[live] += 1
            trunc = (self._steps >= self.max_episode_steps) & ~term
            done = (term | trunc) & live
            if done.any():
                rows = np.flatnonzero(done)
                for r in rows.tolist():
                    final_x[r] = self._x[r].copy()
                terminated[rows] = term[rows]
                truncated[rows] = trunc[rows]
                fell[rows] = info["fell"][rows]
                ended[rows] = True
                self._reset_rows(rows)
        rewards = total / np.maximum(count, 1) - xr.du_sq * np.einsum("ij,ij->i", du, du)
        infos: dict[str, Any] = {"fell": fell}
        if ended.any():
            infos["final_obs"], infos["_final_obs"] = final_x, ended.copy()
            infos["final_info"], infos["_final_info"] = {"fell": fell.copy()}, ended.copy()
            self._u_prev[ended] = 0.0
        return self._x.copy(), rewards, terminated, truncated, infos

    def close(self, **kwargs: Any) -> None:
        self.venv.close()
        self.closed = True
