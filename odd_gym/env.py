"""``ODD-v1`` (and ``ODD-v0``): the ODD robot balancing and tracking body-velocity and spacing-rate commands.

* Command ``[xdot_B, ydot_B, phidot_B, ddot]`` (m/s, m/s, rad/s, m/s, in the heading frame of B), drawn per
  episode and redrawn within it (:class:`~odd_gym.config.CommandRanges`), or scripted with
  ``env.unwrapped.set_command(cmd)`` until the next reset.
* Observation: :mod:`odd_gym.layout` (command, IMU, wheel encoders, draw-wire spacing and rate, previous
  action) -- only what the real robot measures, through the sensor models of :mod:`odd_gym.sensors`.
* Action: 4 normalised wheel-speed targets in [-1, 1] (x ``layout.WHEEL_SPEED_SCALE`` rad/s) for the
  motor speed loop (:class:`odd_gym.actuators.SpeedLoop`), or with ``action_mode="current"`` 4 normalised
  C620 current commands (x ``max_current`` A). The speed loop and the M3508/C620 model run at the physics
  rate; the policy at ``1 / EnvConfig.policy_dt`` (200 Hz by default).
* Reward (v1): what the benchmark measures -- an alive bonus minus Huber costs of the true body-velocity errors at
  the scale that separates controllers, battery power and the slides' end-stop margin, and a one-off fall cost
  (:class:`odd_gym.config.MeasuredReward`, docs/reward.md; ODD-v0: exp kernels); the terms are in
  ``info["reward_terms"]``. Termination on a fall (|pitch| > ``max_pitch`` or a non-wheel part touching the
  floor), a slide reaching its end stop, or a simulation MuJoCo found unstable and reset (``info["diverged"]``, reward
  0). The time limit is Gymnasium's TimeLimit (registration).

The task is :class:`odd_gym.task.OddTask` on the batched plant :class:`odd_gym.plant.Plant`; this env is its
one-robot case, and :class:`odd_gym.vector_env.OddVectorEnv` (``gym.make_vec("ODD-v1", num_envs=N)``) the N-robot
one, with the same numbers. ``solver`` picks the contact-solver settings (:mod:`odd_gym.model.solver`: ``"v1"``, the
default, or ``"v0"``); the registered ids pass it.

Version history

* v0 (0.1.0): the first release. Later (unreleased; CHANGELOG): the plant moved into :mod:`odd_gym.plant` (same
  trajectories to the last bit on the nominal robot), touch sensors for the fall check came, non-finite reset
  options and a reset pitch beyond ``max_pitch`` are refused; ``env.data`` became a snapshot of the robot's state
  (see :attr:`OddEnv.data`).
  Since then (issue 19): writes to the snapshot's ``xfrc_applied`` act on the simulation and other writes to it are
  refused; complex actions and a push beyond twice the top speed are refused; a simulation MuJoCo finds unstable
  (and resets) terminates the episode (reward 0, ``info["diverged"]``); the env pickles and deep-copies;
  ``render_mode="human"`` without a display raises :class:`NoDisplayError`. ``ODD-v0`` stays registered with these
  physics (``solver="v0"``) and its exp-kernel reward (``EnvConfig.v0()``). From the fuzz test
  (``tests/test_fuzz_env.py``): every refusal is one line; a command component beyond +-100
  (``odd_gym.config.MAX_COMMAND``) is refused; ``reset(seed=)`` takes None or a whole number >= 0 (a numpy integer
  too) and refuses anything else with :class:`InvalidSeedError`; ``reset(options=)`` must be None or a mapping, its
  numbers numbers (not strings), and a refused reset changes nothing; ``config=`` must be an ``EnvConfig`` (built in
  Python, it and its sections are type-checked as from a file, with bounded rates, pitch limits, probabilities and
  reward weights: odd_gym/config.py); ``width`` / ``height`` are whole numbers in [1, 16384].
* v1 (unreleased, 2026-12-21): the default. The faithful contact settings (``solver="v1"``: MuJoCo's noslip pass, 2
  iterations, on the virtual model; the rollers model is unchanged): the virtual wheels no longer creep along their
  driven direction (the rolling error at ddot 10 mm/s went from -8.5 % to -0.02 % of ddot, in combined motion from
  -0.89 to -0.05 mm/s; docs/model.md, "Creep", "Contact settings"; the step costs ~1.18x). The reward that measures
  what the benchmark measures (:class:`odd_gym.config.MeasuredReward`, docs/reward.md; its terms
  ``odd_gym.task.MEASURED_TERMS``). Observation, action and termination are v0's; trajectories and returns are not.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.errors import InvalidActionError, OddGymError, brief
from odd_gym.model.solver import SolverSettings, solver_settings
from odd_gym.params import RobotParams
from odd_gym.sensors import SensorNoise
from odd_gym.task import OddTask, real_array, whole

DEFAULT_CAMERA = {"distance": 1.8, "elevation": -20.0, "azimuth": 135.0}
#: px: the largest render width / height (an offscreen GL buffer's usual limit).
MAX_RENDER_SIZE = 16384

#: The MjData fields a write to the :attr:`OddEnv.data` snapshot could mean as an input to the simulation. A write to
#: ``xfrc_applied`` is applied at the next step (how Gymnasium MuJoCo envs are perturbed); a write to any other is
#: refused there with :class:`SnapshotWriteError` (it cannot act on the batched simulation).
SNAPSHOT_INPUTS = ("qpos", "qvel", "act", "ctrl", "qfrc_applied", "mocap_pos", "mocap_quat", "xfrc_applied")


class SnapshotWriteError(OddGymError, RuntimeError):
    """A write to ``env.unwrapped.data`` (a snapshot of the robot's state) that cannot act on the simulation."""


class NoDisplayError(OddGymError, RuntimeError):
    """``render_mode="human"`` where there is no display to open a window on."""


class InvalidSeedError(OddGymError, ValueError, gym.error.Error):
    """A ``reset(seed=...)`` that is no seed (a Gymnasium ``error.Error`` too, as Gymnasium's own refusal of one)."""


def check_seed(seed: Any) -> int | None:
    """``seed`` as Gymnasium takes it: None or a whole number >= 0 (a numpy integer too; a bool, a float or a
    string refused)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidSeedError(f"seed must be None or a whole number >= 0, got {brief(seed)}")
    return int(seed)


def _check_display() -> None:
    """Refuse ``render_mode="human"`` without a display, before GLFW aborts the process (SIGABRT) on it."""
    if sys.platform in ("darwin", "win32"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise NoDisplayError('render_mode="human" needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); '
                             'use render_mode="rgb_array" headless (MUJOCO_GL=osmesa or egl)')


class OddEnv(gym.Env):
    """The ODD robot in MuJoCo. See the module docstring for the task definition."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 200}

    def __init__(
        self,
        params: RobotParams | None = None,
        config: EnvConfig | None = None,
        contact: str = "virtual",
        action_mode: str = "speed",
        sensor_noise: SensorNoise | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        solver: str | SolverSettings | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {brief(render_mode)}")
        if render_mode == "human":
            _check_display()
        self.task = OddTask(1, params if params is not None else RobotParams.default(), config, contact,
                            action_mode, sensor_noise, solver=solver)
        t = self.task
        self.solver = solver_settings(solver, contact)
        self.params = t.plant.params[0]
        self.contact = contact
        self.action_mode = action_mode
        self.noise = t.plant.noise[0]
        self.render_mode = render_mode
        self._width, self._height = whole("width", width, 1), whole("height", height, 1)
        if max(self._width, self._height) > MAX_RENDER_SIZE:
            raise ValueError(f"width and height must be at most {MAX_RENDER_SIZE} px, got {width} x {height}")
        self.index = t.plant.index
        self.physics_dt = t.physics_dt
        self.frame_skip = t.frame_skip
        self.dt = t.dt
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.dt)))
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(layout.OBS_SIZE,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(layout.ACTION_SIZE,), dtype=np.float32)
        self._renderer: Any = None
        self._data: mujoco.MjData | None = None
        self._handed: dict[str, np.ndarray] | None = None  # the input fields of the snapshot as handed out
        self._warned = False  # the divergence warning of this episode was given

    @property
    def config(self) -> EnvConfig:
        return self.task.config

    @config.setter
    def config(self, config: EnvConfig) -> None:
        self.task.set_config(config)

    @property
    def model(self) -> mujoco.MjModel:
        """The robot's MuJoCo model."""
        return self.task.plant.robot_model(0)

    @property
    def data(self) -> mujoco.MjData:
        """A snapshot of the robot's state as an ``MjData`` with its derived fields computed (``mj_forward``),
        refreshed at every access (the same object each time), for reading and for MuJoCo's functions.

        Writes: ``data.xfrc_applied`` (a force and torque on a body, world frame, as in Gymnasium's MuJoCo envs)
        acts from the next :meth:`step` on and stays until written again (or the next reset); a write to another
        input of the simulation (``qpos``, ``qvel``, ``ctrl``, ...) is refused at the next step with
        :class:`SnapshotWriteError`: set the state with ``reset(options=...)``, push with :meth:`push`."""
        self._data = self.task.plant.data(0, self._data)
        self._handed = {k: getattr(self._data, k).copy() for k in SNAPSHOT_INPUTS}
        return self._data

    def _apply_snapshot_writes(self) -> None:
        """Act on what was written into the :attr:`data` snapshot since it was handed out (see there)."""
        d, handed = self._data, self._handed
        assert d is not None and handed is not None
        changed = [k for k in SNAPSHOT_INPUTS if not np.array_equal(getattr(d, k), handed[k], equal_nan=True)]
        if not changed:
            return
        other = [k for k in changed if k != "xfrc_applied"]
        if other:
            self._handed = None
            raise SnapshotWriteError(
                f"env.unwrapped.data is a snapshot of the robot's state: the writes to {', '.join(other)} cannot act "
                "on the simulation (set the initial state with reset(options={'d', 'pitch', 'yaw', 'command'}), "
                "push the robot with env.unwrapped.push(impulse_Ns) or data.xfrc_applied)")
        f = np.asarray(d.xfrc_applied, dtype=float)
        if not np.all(np.isfinite(f)):
            self._handed = None
            raise SnapshotWriteError("data.xfrc_applied holds NaN or inf: refused")
        self.task.plant.backend.xfrc_applied[0] = f
        handed["xfrc_applied"] = f.copy()

    # ------------------------------------------------------------------------------------------
    # Commands
    # ------------------------------------------------------------------------------------------
    def set_command(self, command: np.ndarray) -> None:
        """Follow ``command`` = [xdot_B, ydot_B, phidot_B, ddot] (m/s, m/s, rad/s, m/s) until the next reset."""
        self.task.set_command(0, command)

    def push(self, impulse: np.ndarray, duration: float = 0.01) -> None:
        """Push the body: a horizontal impulse (N s, world frame [x, y] or [x, y, z]) spread as a constant
        force over ``duration`` s (rounded to whole physics steps), applied at the platform's centre of mass
        from the next :meth:`step` on."""
        self.task.push(0, impulse, duration)

    @property
    def command(self) -> np.ndarray:
        """The command being followed now (a copy)."""
        return self.task.command[0].copy()

    # ------------------------------------------------------------------------------------------
    # Gymnasium API
    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode. ``options`` may set ``command`` (scripted until the next reset), ``d`` (m),
        ``pitch`` and ``yaw`` (rad) of the initial state; otherwise they are drawn from the config."""
        super().reset(seed=check_seed(seed))
        d0 = self.task.reset(0, self.np_random, options)
        self._handed = None  # a snapshot handed out before the reset is out of date
        self._warned = False
        info = self.task.info(0)
        info["d"] = d0
        info["reward_terms"] = {}
        return self.task.obs[0].copy(), info

    def step(self, action: np.ndarray):
        t = self.task
        try:
            a = real_array(action, "action")
        except (TypeError, ValueError) as exc:
            raise InvalidActionError(f"action must be {layout.ACTION_SIZE} real numbers, got {brief(action)}"
                                     + (" (complex)" if "complex" in str(exc) else "")) from None
        if a.shape != (layout.ACTION_SIZE,):
            raise InvalidActionError(f"action must have shape ({layout.ACTION_SIZE},), got {a.shape}")
        if self._handed is not None:
            self._apply_snapshot_writes()
        t.step(a[None])
        info = t.info(0)
        info["reward_terms"] = dict(zip(t.reward_term_names, t.reward_terms[0].tolist(), strict=True))
        info["fell"] = bool(t.fell[0])
        info["slide_end_stop"] = bool(t.end_stop[0])
        if t.diverged[0]:
            info["diverged"] = True
            if not self._warned:
                self._warned = True
                gym.logger.warn("the simulation became unstable (MuJoCo reset it): the episode ends here")
        if self.render_mode == "human":
            self.render()
        return t.obs[0].copy(), float(t.reward[0]), bool(t.terminated[0]), False, info

    # ------------------------------------------------------------------------------------------
    # Rendering
    # ------------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.render_mode == "human":
            _check_display()
        data = self._data = self.task.plant.data(0, self._data)  # refreshes the snapshot the renderer draws
        if self._handed is not None:
            self._handed = {k: getattr(data, k).copy() for k in SNAPSHOT_INPUTS}
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer  # noqa: PLC0415 (GL: on render)

            self._renderer = MujocoRenderer(
                self.model, data, DEFAULT_CAMERA, width=self._width, height=self._height,
                camera_name="track" if self.render_mode == "rgb_array" else None,
            )
        return self._renderer.render(self.render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # Pickling and copy.deepcopy: the whole env -- task, plant, the physics of the batch (its integration state),
    # random streams -- without the renderer (a GL context; a copy opens its own on its first render) and the
    # snapshot (refreshed on access). A copy continues bit for bit as the original would.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_data"] = None
        state["_handed"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
