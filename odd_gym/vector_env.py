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

``infos`` (arrays over robots, the single env's info keys): ``time`` (s since the robot's reset),
``body_velocity`` (N, 4), ``d`` (m), ``pitch`` (rad), ``wheel_currents`` (N, 4, A), ``wheel_speeds`` (N, 4, rad/s),
``position_B``, ``position_L``, ``position_R`` (N, 3, world m), ``fell``, ``slide_end_stop``, ``command`` (N, 4),
``reward_terms`` (N, terms; names in ``OddTask.reward_term_names``), ``diverged`` (the simulation became unstable and
MuJoCo reset it: the episode is terminated, reward 0). :meth:`OddVectorEnv.reset` returns them too, with ``d`` of
the robots it reset set to their reset spacing (as the single env's reset info).
"""

from __future__ import annotations

import operator
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.env import InvalidSeedError, check_seed
from odd_gym.errors import brief
from odd_gym.model.solver import SolverSettings, solver_settings
from odd_gym.params import RobotParams
from odd_gym.plant import T_D, T_PITCH, T_VEL, T_WHEEL
from odd_gym.randomization import Randomization, sample
from odd_gym.sensors import SensorNoise
from odd_gym.task import OddTask, reset_options, whole

#: The most robots in one vector env (1000 take ~1.3 s and ~0.1 GB to build: a typo's 10**9 would not end).
MAX_NUM_ENVS = 65536


class OddVectorEnv(VectorEnv):
    """N ODD robots as a Gymnasium vector env. See the module docstring."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, params: RobotParams | None = None, config: EnvConfig | None = None,
                 contact: str = "virtual", action_mode: str = "speed", sensor_noise: SensorNoise | None = None,
                 max_episode_steps: int | None = 2000, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 randomization: Randomization | None = None, resample_steps: int = 20000,
                 nthread: int | None = None, solver: str | SolverSettings | None = None) -> None:
        num_envs = whole("num_envs", num_envs, 1)
        if num_envs > MAX_NUM_ENVS:
            raise ValueError(f"num_envs must be at most {MAX_NUM_ENVS}, got {num_envs}")
        max_episode_steps = None if max_episode_steps is None else whole("max_episode_steps", max_episode_steps, 1)
        resample_steps = whole("resample_steps", resample_steps, 0)
        if nthread is not None:
            nthread = whole("nthread", nthread, 1)
        mode = _autoreset_mode(autoreset_mode)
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
        self._d0 = np.zeros(n)  # m: each robot's spacing at its last reset
        self._reset_options: dict[str, Any] | None = None
        self.drawn: list[dict[str, float]] = [{} for _ in range(n)]

    # ------------------------------------------------------------------------------------------------
    # Per-robot control
    # ------------------------------------------------------------------------------------------------
    def _robot(self, robot: Any) -> int:
        """``robot`` as a robot index in [0, num_envs): a negative index (Python's "from the end") or a float is
        refused rather than addressing another robot."""
        try:
            r = operator.index(robot)
        except TypeError:
            raise IndexError(f"robot must be a whole number in [0, {self.num_envs}), got {brief(robot)}") from None
        if isinstance(robot, bool) or not 0 <= r < self.num_envs:
            raise IndexError(f"robot must be a whole number in [0, {self.num_envs}), got {brief(robot)}")
        return r

    def set_command(self, robot: int, command: Any) -> None:
        """Robot ``robot`` follows ``command`` = [xdot_B, ydot_B, phidot_B, ddot] until its next reset."""
        self.task.set_command(self._robot(robot), command)

    def push(self, robot: int, impulse: Any, duration: float = 0.01) -> None:
        """Push robot ``robot`` (N s, world frame) from the next step on; see :meth:`odd_gym.env.OddEnv.push`."""
        self.task.push(self._robot(robot), impulse, duration)

    def set_robot(self, robot: int, params: RobotParams | None = None, noise: SensorNoise | None = None) -> None:
        """Robot ``robot`` becomes another robot (parameters / sensor noise) from its next reset on."""
        self.task.set_robot(self._robot(robot), params, noise)

    def set_autoreset_mode(self, mode: AutoresetMode | str) -> None:
        """Switch between ``NEXT_STEP`` and ``SAME_STEP`` autoreset (e.g. for the SB3 adapter, which needs
        ``SAME_STEP``); refused while a robot waits for its ``NEXT_STEP`` reset."""
        m = _autoreset_mode(mode)
        if m != self.autoreset_mode and self._pending.any():
            raise ValueError("set_autoreset_mode: robots wait for their NEXT_STEP reset; call reset() first")
        self.autoreset_mode = m
        self.metadata = dict(self.metadata, autoreset_mode=m)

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
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset robots (all, or those of ``options["reset_mask"]``). ``seed``: an int seeds robot i with
        ``seed + i`` (Gymnasium's convention), a list one seed each (None: that robot's stream goes on). Other
        ``options`` are the single env's (``command``, ``d``, ``pitch``, ``yaw``), for every robot reset. The infos
        are :meth:`step`'s, with ``d`` of the robots reset set to their reset spacing."""
        n = self.num_envs
        options = reset_options(options)
        mask = np.asarray(options.pop("reset_mask", np.ones(n, dtype=bool)))
        if mask.shape != (n,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be {n} bools, got {mask.dtype} of shape {mask.shape}")
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            base = int(seed)
            check_seed(base)
            seeds = [base + i for i in range(n)]
        elif isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, (str, bytes)):
            seeds = [check_seed(s) for s in seed]  # every one checked before a robot is reset
            if len(seeds) != n:
                raise InvalidSeedError(f"seed must be an int or {n} seeds, got {len(seeds)}")
        else:
            raise InvalidSeedError(f"seed must be None, a whole number >= 0 or a list of {n} of them (or None), "
                                   f"got {brief(seed)}")
        self._reset_options = options or None
        for r in np.flatnonzero(mask).tolist():
            if seeds[r] is not None:
                self._rngs[r] = seeding.np_random(seeds[r])[0]
            self._reset_robot(r)
        self._pending[mask] = False
        infos = self._infos()
        infos["d"][mask] = self._d0[mask]
        return self.task.obs.copy(), infos

    def _reset_robot(self, r: int) -> None:
        if self.randomization is not None and (self._robot_steps[r] >= self.resample_steps or not self.drawn[r]):
            rng = self._rngs[r]
            params, noise, drawn = sample(int(rng.integers(2**31)), self.randomization, self.nominal,
                                          self.nominal_noise)
            self.task.set_robot(r, params, noise)
            self.drawn[r] = drawn
            self._robot_steps[r] = 0
        self._d0[r] = self.task.reset(r, self._rngs[r], self._reset_options)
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
        sites, idx = t.plant.backend.site_xpos, t.plant.index
        return {
            "time": t.time.copy(),
            "body_velocity": truth[:, T_VEL:T_VEL + 4].copy(),
            "d": truth[:, T_D].copy(),
            "pitch": truth[:, T_PITCH].copy(),
            "wheel_currents": t.plant.current.copy(),
            "wheel_speeds": truth[:, T_WHEEL:T_WHEEL + 4].copy(),
            "position_B": sites[:, idx.site_B].copy(),
            "position_L": sites[:, idx.site_L].copy(),
            "position_R": sites[:, idx.site_R].copy(),
            "fell": t.fell.copy(),
            "slide_end_stop": t.end_stop.copy(),
            "command": t.command.copy(),
            "reward_terms": t.reward_terms.copy(),
            "diverged": t.diverged.copy(),
        }

    def close(self, **kwargs: Any) -> None:
        self.closed = True


def _autoreset_mode(mode: Any) -> AutoresetMode:
    """``mode`` as NEXT_STEP or SAME_STEP (the modes this env has), one line for anything else."""
    for m in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        if mode is m or (isinstance(mode, str) and mode == m.value):
            return m
    raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {brief(mode)}")
