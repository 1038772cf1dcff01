"""``ODD-v0`` for N robots in one process: a native Gymnasium vector env on the batched plant.

``gym.make_vec("ODD-v0", num_envs=N, vectorization_mode="vector_entry_point")`` (or :class:`OddVectorEnv`
directly) runs N robots of :class:`odd_gym.task.OddTask`: one compiled kernel per substep for all motors and
speed loops, MuJoCo's thread pool for the physics (``nthread``), the task's arithmetic in kernels. Robot ``i``
reset with seed ``s + i`` follows exactly the trajectory of a single ``ODD-v0`` reset with seed ``s + i`` under the
same actions (tests/test_vector_env.py).

Autoreset: Gymnasium's modes (``metadata["autoreset_mode"]``). ``NEXT_STEP`` (the default, as Gymnasium's own vector
envs): the step after a robot's episode ended resets it (its action is ignored; reward 0, not terminated).
``SAME_STEP``: an ended robot is reset within the same step; its last observation and info are in
``infos["final_obs"]`` / ``infos["final_info"]`` (masks ``"_final_obs"``, ``"_final_info"``); the SB3 adapter
uses this mode. The episode length limit (``max_episode_steps``, 2000 from the registration) truncates.

Per robot: commands (:meth:`OddVectorEnv.set_command`), pushes (:meth:`OddVectorEnv.push`), parameters and sensor
noise (:meth:`OddVectorEnv.set_robot`), and domain randomisation: with ``randomization`` set, each robot draws a new
randomised robot (:func:`odd_gym.randomization.sample`) at a reset once it has run ``resample_steps`` steps on the
current one (a model change compiles that robot's model, ~17 ms, so robots are kept for many episodes).

``infos`` (arrays over robots): ``body_velocity`` (N, 4), ``d``, ``pitch``, ``wheel_currents`` (N, 4), ``fell``,
``slide_end_stop``, ``command`` (N, 4), ``reward_terms`` (N, 7; names in :data:`odd_gym.task.REWARD_TERMS`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.model.solver import SolverSettings, solver_settings
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_PITCH, T_VEL
from odd_gym.randomization import Randomization, sample
from odd_gym.sensors import SensorNoise
from odd_gym.task import OddTask


class OddVectorEnv(VectorEnv):
    """N ODD robots as a Gymnasium vector env. See the module docstring."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, params: RobotParams | None = None, config: EnvConfig | None = None,
                 contact: str = "virtual", action_mode: str = "speed", sensor_noise: SensorNoise | None = None,
                 max_episode_steps: int | None = 2000, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 randomization: Randomization | None = None, resample_steps: int = 20000,
                 nthread: int | None = None, solver: str | SolverSettings | None = None) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {mode}")
        self.num_envs = n = int(num_envs)
        self.nominal = params if params is not None else RobotParams.default()
        self.nominal_noise = sensor_noise if sensor_noise is not None else SensorNoise()
        if nthread is None:
            nthread = min(n, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
        self.task = OddTask(n, self.nominal, config, contact, action_mode, self.nominal_noise, nthread=nthread,
                            solver=solver)
        self.solver = solver_settings(solver, contact)
        self.params = self.nominal
        self.dt = self.task.dt
        self.contact, self.action_mode = contact, action_mode
        self.metadata = dict(self.metadata, autoreset_mode=mode, render_fps=int(round(1.0 / self.dt)))
        self.autoreset_mode = mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.randomization = randomization
        self.resample_steps = int(resample_steps)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(layout.OBS_SIZE,), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(layout.ACTION_SIZE,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._pending = np.zeros(n, dtype=np.bool_)
        self._steps = np.zeros(n, dtype=np.int64)
        self._robot_steps = np.zeros(n, dtype=np.int64)
        self._truncated = np.zeros(n, dtype=np.bool_)
        self._reset_options: dict[str, Any] | None = None
        self.drawn: list[dict[str, float]] = [{} for _ in range(n)]

    # ------------------------------------------------------------------------------------------------
    # Per-robot control
    # ------------------------------------------------------------------------------------------------
    def set_command(self, robot: int, command: Any) -> None:
        """Robot ``robot`` follows ``command`` = [xdot_B, ydot_B, phidot_B, ddot] until its next reset."""
        self.task.set_command(robot, command)

    def push(self, robot: int, impulse: Any, duration: float = 0.01) -> None:
        """Push robot ``robot`` (N s, world frame) from the next step on; see :meth:`odd_gym.env.OddEnv.push`."""
        self.task.push(robot, impulse, duration)

    def set_robot(self, robot: int, params: RobotParams | None = None, noise: SensorNoise | None = None) -> None:
        """Robot ``robot`` becomes another robot (parameters / sensor noise) from its next reset on."""
        self.task.set_robot(robot, params, noise)

    def set_config(self, config: EnvConfig) -> None:
        """Another task config (e.g. command ranges of a curriculum) for all robots, from the next step on."""
        self.task.set_config(config)

    @property
    def command(self) -> np.ndarray:
        """(N, 4): the commands the robots follow now (a copy)."""
        return self.task.command.copy()

    # ------------------------------------------------------------------------------------------------
    # Gymnasium API
    # ------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset robots (all, or those of ``options["reset_mask"]``). ``seed``: an int seeds robot i with
        ``seed + i`` (Gymnasium's convention), a list one seed each. Other ``options`` are the single env's
        (``command``, ``d``, ``pitch``, ``yaw``), for every robot reset."""
        n = self.num_envs
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(n, dtype=bool)), dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or {n} seeds, got {len(seeds)}")
        self._reset_options = options or None
        for r in np.flatnonzero(mask).tolist():
            if seeds[r] is not None:
                self._rngs[r] = seeding.np_random(seeds[r])[0]
            self._reset_robot(r)
        self._pending[mask] = False
        return self.task.obs.copy(), {}

    def _reset_robot(self, r: int) -> None:
        if self.randomization is not None and (self._robot_steps[r] >= self.resample_steps or not self.drawn[r]):
            rng = self._rngs[r]
            params, noise, drawn = sample(int(rng.integers(2**31)), self.randomization, self.nominal,
                                          self.nominal_noise)
            self.task.set_robot(r, params, noise)
            self.drawn[r] = drawn
            self._robot_steps[r] = 0
        self.task.reset(r, self._rngs[r], self._reset_options)
        self._steps[r] = 0

    def step(self, actions: Any):
        t = self.task
        pending = self._pending
        any_pending = bool(pending.any())
        # NEXT_STEP: the pending robots' actions are ignored; they step, then are reset below
        t.step(actions, pending if any_pending else None)
        rewards = t.reward.copy()
        terminated = t.terminated.copy()
        self._steps += 1
        self._robot_steps += 1
        if self.max_episode_steps is not None:
            np.logical_and(self._steps >= self.max_episode_steps, ~terminated, out=self._truncated)
        truncated = self._truncated.copy()
        infos = self._infos()
        if any_pending:
            for r in np.flatnonzero(pending).tolist():
                self._reset_robot(r)
            rewards[pending] = 0.0
            terminated[pending] = False
            truncated[pending] = False
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._pending[:] = done
            return t.obs.copy(), rewards, terminated, truncated, infos
        # SAME_STEP
        if done.any():
            ended = np.flatnonzero(done)
            final_obs = np.empty(self.num_envs, dtype=object)
            final_obs[:] = None
            for r in ended.tolist():
                final_obs[r] = t.obs[r].copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = {k: v.copy() for k, v in infos.items()
                                                         if not k.startswith("final")}, done.copy()
            for r in ended.tolist():
                self._reset_robot(r)
        return t.obs.copy(), rewards, terminated, truncated, infos

    def _infos(self) -> dict[str, Any]:
        t = self.task
        truth = t.plant.truth
        return {
            "body_velocity": truth[:, T_VEL:T_VEL + 4].copy(),
            "d": truth[:, T_D].copy(),
            "pitch": truth[:, T_PITCH].copy(),
            "wheel_currents": t.plant.current.copy(),
            "fell": t.fell.copy(),
            "slide_end_stop": t.end_stop.copy(),
            "command": t.command.copy(),
            "reward_terms": t.reward_terms.copy(),
        }

    def close(self, **kwargs: Any) -> None:
        self.closed = True
