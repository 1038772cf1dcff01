"""The ``ODD-v0`` task for N robots at once: commands, observation, reward, termination on a :class:`Plant`.

:class:`OddTask` is the whole task definition; :class:`odd_gym.env.OddEnv` is its N = 1 Gymnasium env and
:class:`odd_gym.vector_env.OddVectorEnv` its N-robot Gymnasium vector env, so both compute the same numbers.
A step of all robots is: actions checked and scaled -> ``frame_skip`` plant substeps -> true state -> command
resampling (per robot, its own generator) -> reward terms -> sensor models -> observation, with the per-step
arithmetic in compiled kernels (:mod:`odd_gym._jit`).

Per-robot random streams: robot ``i``'s generator (given to :meth:`OddTask.reset`) draws its initial state, its
sensor biases and noise, and its commands, in the same order as a single env does; so robot ``i`` of a vector env
seeded like a single env follows the same trajectory.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym._jit import kernel
from odd_gym.config import MAX_COMMAND, EnvConfig
from odd_gym.errors import ConfigError, InvalidActionError, brief
from odd_gym.params import RobotParams
from odd_gym.plant import N_TRUTH, T_D, T_IMU, T_PITCH, T_ROLL, T_VEL, T_WHEEL, Plant
from odd_gym.sensors import SensorNoise

#: Names of ODD-v0's reward terms (``reward_kind: kernels``), in the column order of :attr:`OddTask.reward_terms`.
REWARD_TERMS = ("track_lin", "track_yaw", "track_d", "alive", "tilt", "effort", "action_rate")
#: Names of ODD-v1's reward terms (``reward_kind: measured``, :class:`odd_gym.config.MeasuredReward`).
MEASURED_TERMS = ("track_xdot", "track_ydot", "track_phidot", "track_ddot", "alive", "energy", "end_stop", "fall")
_FALL = MEASURED_TERMS.index("fall")
RESET_OPTIONS = ("command", "d", "pitch", "yaw")
#: A push may change the robot's velocity by at most this many times its top speed (no-load wheel speed x wheel
#: radius, 4.7 m/s for the default robot): 102 N s on the default robot, five times the benchmark's largest push
#: (20 N s). Far beyond it MuJoCo's solver blows up and resets the simulation (:attr:`OddTask.diverged`).
MAX_PUSH_SPEEDS = 2.0
#: s: the longest push (a push is a short force; a longer one is a different experiment).
MAX_PUSH_DURATION = 10.0
#: The most physics steps per policy step (``policy_dt / physics_dt``): far more is a policy period of seconds or a
#: timestep of microseconds, where a step would take seconds.
MAX_FRAME_SKIP = 1000

_S = layout.OBS_SLICES
_OBS_OFFSETS = np.array([_S[name].start for name in ("command", "tilt", "gyro", "accel", "wheel_speed", "spacing",
                                                      "spacing_rate", "prev_action")], dtype=np.int64)


@kernel
def _reward(truth: np.ndarray, cmd: np.ndarray, current: np.ndarray, action: np.ndarray, prev: np.ndarray,
            w: np.ndarray, inv_imax: np.ndarray, terms: np.ndarray, reward: np.ndarray) -> None:
    """Reward terms (columns of :data:`REWARD_TERMS`) and their sum for every robot. ``w``: track_lin, track_yaw,
    track_d, alive, tilt, effort, action_rate, sigma_lin^2, sigma_yaw^2, sigma_d^2."""
    for r in range(truth.shape[0]):
        ex = truth[r, 9] - cmd[r, 0]
        ey = truth[r, 10] - cmd[r, 1]
        ew = truth[r, 11] - cmd[r, 2]
        ed = truth[r, 12] - cmd[r, 3]
        pitch = truth[r, 1]
        ii = 0.0
        dd = 0.0
        for k in range(4):
            i = current[r, k] * inv_imax[r]
            ii += i * i
            da = action[r, k] - prev[r, k]
            dd += da * da
        t0 = w[0] * math.exp(-(ex * ex + ey * ey) / w[7])
        t1 = w[1] * math.exp(-(ew * ew) / w[8])
        t2 = w[2] * math.exp(-(ed * ed) / w[9])
        t3 = w[3]
        t4 = -w[4] * pitch * pitch
        t5 = -0.25 * w[5] * ii
        t6 = -0.25 * w[6] * dd
        terms[r, 0] = t0
        terms[r, 1] = t1
        terms[r, 2] = t2
        terms[r, 3] = t3
        terms[r, 4] = t4
        terms[r, 5] = t5
        terms[r, 6] = t6
        reward[r] = 0.0 + t0 + t1 + t2 + t3 + t4 + t5 + t6


@kernel
def _huber(x: float, delta: float) -> float:
    a = abs(x)
    return 0.5 * a * a / delta if a < delta else a - 0.5 * delta


@kernel
def _reward_measured(truth: np.ndarray, cmd: np.ndarray, current: np.ndarray, w: np.ndarray, motor: np.ndarray,
                     terms: np.ndarray, reward: np.ndarray) -> None:
    """ODD-v1's reward terms (:data:`MEASURED_TERMS` but ``fall``, which :func:`_fall_cost` adds) and their sum.
    ``w``: alive, track (4), 1 / scale (4), huber_delta, energy / power_ref, end_stop, 1 / end_stop_margin, fall.
    ``motor`` per robot: phase resistance (ohm), back-EMF constant (V s/rad), d_min, d_max (m)."""
    for r in range(truth.shape[0]):
        total = w[0]
        for c in range(4):
            t = -w[1 + c] * _huber((truth[r, 9 + c] - cmd[r, c]) * w[5 + c], w[9])
            terms[r, c] = t
            total += t
        p = 0.0
        for k in range(4):
            i = current[r, k]
            p += (motor[r, 0] * i + motor[r, 1] * truth[r, 15 + k]) * i
        t_e = -w[10] * max(p, 0.0)
        d = truth[r, 13]
        m = max(0.0, 1.0 - min(d - motor[r, 2], motor[r, 3] - d) * w[12])
        t_s = -w[11] * min(m, 1.0) ** 2
        terms[r, 4] = w[0]
        terms[r, 5] = t_e
        terms[r, 6] = t_s
        terms[r, 7] = 0.0
        reward[r] = total + t_e + t_s


@kernel
def _fall_cost(terminated: np.ndarray, cost: float, terms: np.ndarray, reward: np.ndarray) -> None:
    """The one-off cost of an episode that ends in a fall or at an end stop, on its last step."""
    for r in range(terminated.shape[0]):
        if terminated[r]:
            terms[r, 7] = -cost
            reward[r] -= cost


@kernel
def _observe(cmd: np.ndarray, imu: np.ndarray, wheel: np.ndarray, dw: np.ndarray, prev: np.ndarray,
             off: np.ndarray, obs: np.ndarray) -> None:
    """The observation (float32, :mod:`odd_gym.layout`'s order, block starts in ``off``) of every robot."""
    for r in range(obs.shape[0]):
        for k in range(4):
            obs[r, off[0] + k] = cmd[r, k]
            obs[r, off[4] + k] = wheel[r, k]
            obs[r, off[7] + k] = prev[r, k]
        obs[r, off[1]] = imu[r, 0]
        obs[r, off[1] + 1] = imu[r, 1]
        for c in range(3):
            obs[r, off[2] + c] = imu[r, 2 + c]
            obs[r, off[3] + c] = imu[r, 5 + c]
        obs[r, off[5]] = dw[r, 0]
        obs[r, off[6]] = dw[r, 1]


@kernel
def _limit_spacing(cmd: np.ndarray, scripted: np.ndarray, truth: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Zero a random spacing command that drives d into an end stop (``lo``/``hi``: d_min/d_max +- margin)."""
    for r in range(cmd.shape[0]):
        if not scripted[r]:
            d = truth[r, 13]
            if (cmd[r, 3] < 0 and d < lo[r]) or (cmd[r, 3] > 0 and d > hi[r]):
                cmd[r, 3] = 0.0


@kernel
def _prepare(a_in: np.ndarray, scale: np.ndarray, a_out: np.ndarray, target: np.ndarray) -> int:
    """Clip the normalised actions to [-1, 1] into ``a_out`` and scale them into the plant's inputs ``target``.
    Returns -1, or the first robot with a NaN or infinite action (nothing written then)."""
    for r in range(a_in.shape[0]):
        for k in range(a_in.shape[1]):
            x = a_in[r, k]
            if not (x - x == 0.0):  # NaN or inf
                return r
    for r in range(a_in.shape[0]):
        for k in range(a_in.shape[1]):
            x = min(max(a_in[r, k], -1.0), 1.0)
            a_out[r, k] = x
            target[r, k] = x * scale[r, 0]
    return -1


@kernel
def _advance(time: np.ndarray, dt: float, scripted: np.ndarray, next_t: np.ndarray, due: np.ndarray) -> int:
    """Advance every robot's episode time by ``dt``; flag (and count) the robots whose random command is due."""
    count = 0
    for r in range(time.shape[0]):
        time[r] += dt
        due[r] = (not scripted[r]) and time[r] >= next_t[r]
        if due[r]:
            count += 1
    return count


@kernel
def _terminate(truth: np.ndarray, max_pitch: float, d_lo: np.ndarray, d_hi: np.ndarray, fell: np.ndarray,
               end_stop: np.ndarray, terminated: np.ndarray) -> None:
    """A fall (|pitch| > max_pitch or a body part on the floor) or a slide at its end stop ends the episode."""
    for r in range(truth.shape[0]):
        d = truth[r, 13]
        fell[r] = abs(truth[r, 1]) > max_pitch or truth[r, 14] > 0.0
        end_stop[r] = not (d_lo[r] < d < d_hi[r])
        terminated[r] = fell[r] or end_stop[r]


class OddTask:
    """``ODD-v0`` for N robots on one :class:`Plant`. See the module docstring.

    After :meth:`step` the arrays ``obs`` (float32 ``(N, OBS_SIZE)``), ``reward``, ``terminated``, ``fell``,
    ``end_stop``, ``reward_terms`` (``(N, terms)``, :attr:`reward_term_names`), ``command`` and ``time`` hold every
    robot's values; ``plant.truth`` the true state (columns ``odd_gym.plant.T_*``).
    """

    def __init__(self, n: int = 1, params: RobotParams | Sequence[RobotParams] | None = None,
                 config: EnvConfig | None = None, contact: str = "virtual", action_mode: str = "speed",
                 sensor_noise: SensorNoise | Sequence[SensorNoise] | None = None, nthread: int = 1,
                 solver: Any = None) -> None:
        if action_mode not in layout.ACTION_MODES:
            raise ValueError(f"action_mode must be one of {layout.ACTION_MODES}, got {brief(action_mode)}")
        self.config = _env_config(config) if config is not None else EnvConfig()
        self.n = int(n)
        self.contact = contact
        self.action_mode = action_mode
        self._speed_mode = action_mode == "speed"
        policy_dt = self.config.policy_dt
        timestep = self.config.physics_dt
        self.plant = Plant(params, self.n, contact=contact, timestep=timestep, noise=sensor_noise,
                           imu_period=policy_dt, nthread=nthread, solver=solver)
        self.physics_dt = self.plant.dt
        frame_skip = policy_dt / self.physics_dt
        if abs(frame_skip - round(frame_skip)) > 1e-6 or not 1 <= round(frame_skip) <= MAX_FRAME_SKIP:
            raise ValueError(f"policy_dt ({policy_dt}) must be a whole multiple of the timestep ({self.physics_dt}), "
                             f"1 to {MAX_FRAME_SKIP} of them")
        self.frame_skip = int(round(frame_skip))
        self.dt = self.physics_dt * self.frame_skip
        n = self.n
        self.rngs: list[np.random.Generator] = [np.random.default_rng(i) for i in range(n)]
        self.command = np.zeros((n, 4))
        self.scripted = np.zeros(n, dtype=np.bool_)
        self.next_command_t = np.zeros(n)
        self.time = np.zeros(n)
        self.prev_action = np.zeros((n, 4))
        self.obs = np.zeros((n, layout.OBS_SIZE), dtype=np.float32)
        self.reward = np.zeros(n)
        self.reward_term_names = MEASURED_TERMS if self.config.reward_kind == "measured" else REWARD_TERMS
        self.reward_terms = np.zeros((n, len(self.reward_term_names)))
        self.terminated = np.zeros(n, dtype=np.bool_)
        self.fell = np.zeros(n, dtype=np.bool_)
        self.end_stop = np.zeros(n, dtype=np.bool_)
        self.diverged = np.zeros(n, dtype=np.bool_)
        """robots whose simulation became unstable in the last step (:attr:`Plant.diverged`): terminated, reward 0."""
        self._any_diverged = False
        self._imu = np.zeros((n, 8))
        self._dw = np.zeros((n, 2))
        self._rows = np.arange(n, dtype=np.int64)
        self._action = np.zeros((n, 4))
        self._due = np.zeros(n, dtype=np.bool_)
        self._d_one = np.zeros(1)
        self._set_derived()

    def _set_derived(self) -> None:
        """Arrays that follow the robots' parameters and the config."""
        cfg = self.config
        w = cfg.reward
        self._w = np.array([w.track_lin, w.track_yaw, w.track_d, w.alive, w.tilt, w.effort, w.action_rate,
                            w.sigma_lin**2, w.sigma_yaw**2, w.sigma_d**2])
        mr = cfg.measured
        self._measured = cfg.reward_kind == "measured"
        self._wm = np.array([mr.alive, mr.track_xdot, mr.track_ydot, mr.track_phidot, mr.track_ddot,
                             1.0 / mr.scale_xdot, 1.0 / mr.scale_ydot, 1.0 / mr.scale_phidot, 1.0 / mr.scale_ddot,
                             mr.huber_delta, mr.energy / mr.power_ref, mr.end_stop, 1.0 / mr.end_stop_margin])
        self._fall = float(mr.fall)
        ps = self.plant.params
        self._motor = np.array([[p.phase_resistance, p.back_emf_constant, p.d_min, p.d_max] for p in ps])
        self._inv_imax = np.array([1.0 / p.max_current for p in ps])
        self._scale = np.array([layout.action_scale(self.action_mode, p.max_current) for p in ps])[:, None]
        tol, m = cfg.slide_stop_tol, cfg.commands.d_margin
        if any(p.d_min + 2 * m > p.d_max - 2 * m for p in ps):
            raise ConfigError(f"commands: d_margin ({m} m) leaves no spacing to start from: d_min + 2 d_margin > "
                              "d_max - 2 d_margin")
        self._d_lo = np.array([p.d_min + tol for p in ps])
        self._d_hi = np.array([p.d_max - tol for p in ps])
        self._cmd_lo = np.array([p.d_min + m for p in ps])
        self._cmd_hi = np.array([p.d_max - m for p in ps])
        self._max_pitch = cfg.max_pitch
        c = cfg.commands
        self._cmd_max = np.array([c.xdot_max, c.ydot_max, c.phidot_max, c.ddot_max])

    def set_config(self, config: EnvConfig) -> None:
        """Use another task config from the next step on (e.g. a command curriculum). The rates must not change."""
        config = _env_config(config)
        if config.policy_dt != self.config.policy_dt or config.physics_dt != self.config.physics_dt:
            raise ValueError("set_config cannot change policy_dt or physics_dt")
        if config.reward_kind != self.config.reward_kind:
            raise ValueError("set_config cannot change reward_kind (the reward terms' layout)")
        self.config = config
        self._set_derived()

    def set_robot(self, robot: int, params: RobotParams | None = None, noise: SensorNoise | None = None) -> None:
        """Give robot ``robot`` other parameters / sensor noise (domain randomisation), from its next reset on."""
        self.plant.set_robot(robot, params, noise)
        self._set_derived()

    # ------------------------------------------------------------------------------------------------
    # Commands
    # ------------------------------------------------------------------------------------------------
    def set_command(self, robot: int, command: Any) -> None:
        """Robot ``robot`` follows ``command`` = [xdot_B, ydot_B, phidot_B, ddot] until its next reset."""
        self.command[robot] = _command(command)
        self.scripted[robot] = True

    def _sample_command(self, r: int) -> None:
        c = self.config.commands
        rng = self.rngs[r]
        if rng.random() < c.p_stand:
            cmd = np.zeros(4)
        else:
            cmd = rng.uniform(-1.0, 1.0, 4) * self._cmd_max
            cmd[rng.random(4) < c.p_zero] = 0.0
        self.command[r] = cmd
        self.next_command_t[r] = self.time[r] + rng.uniform(c.hold_min_s, c.hold_max_s)

    # ------------------------------------------------------------------------------------------------
    # Episodes
    # ------------------------------------------------------------------------------------------------
    def reset(self, robot: int, rng: np.random.Generator, options: dict[str, Any] | None = None) -> float:
        """Start an episode of robot ``robot`` with generator ``rng`` (kept for its noise and commands).

        ``options`` may set ``command`` (scripted until the next reset), ``d`` (m), ``pitch`` and ``yaw`` (rad) of
        the initial state; otherwise they are drawn from the config. Fills the robot's row of :attr:`obs`; returns
        the initial spacing (m)."""
        r = robot
        p, cfg = self.plant.params[r], self.config
        options = reset_options(options)
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: {', '.join(RESET_OPTIONS)}")
        cmd = _command(options["command"]) if "command" in options else None  # checked before anything changes
        margin = 2 * cfg.commands.d_margin
        d0 = rng.uniform(p.d_min + margin, p.d_max - margin) if cfg.init_d_random else p.d_init
        pitch0 = rng.uniform(-abs(cfg.init_pitch_max), abs(cfg.init_pitch_max))  # abs: -0.0 from a file
        yaw0 = rng.uniform(-math.pi, math.pi)
        d0 = _finite_option(options, "d", d0)
        pitch0 = _finite_option(options, "pitch", pitch0)
        yaw0 = _finite_option(options, "yaw", yaw0)
        if not p.d_min < d0 < p.d_max:
            raise ValueError(f"reset option d={d0} outside ({p.d_min}, {p.d_max})")
        if not abs(pitch0) < cfg.max_pitch:
            raise ValueError(f"reset option pitch={pitch0} is a fall already (|pitch| >= {cfg.max_pitch})")
        self.rngs[r] = rng
        self.plant.reset(r, rng, d0, pitch0, yaw0)
        self.time[r] = 0.0
        self.prev_action[r] = 0.0
        self.scripted[r] = False
        if cmd is not None:
            self.set_command(r, cmd)
        else:
            self._sample_command(r)
            if (self.command[r, 3] < 0 and d0 < self._cmd_lo[r]) or (self.command[r, 3] > 0 and d0 > self._cmd_hi[r]):
                self.command[r, 3] = 0.0
        # The first observation: the true spacing is the reset value itself.
        truth = self.plant.read_truth()
        rows = self._rows[r:r + 1]
        self.plant.imu.measure(rows, truth[r:r + 1, T_IMU], self.time[r:r + 1], self._imu[r:r + 1])
        self._d_one[0] = d0
        self.plant.draw_wire.measure(rows, self._d_one, self.dt, self._dw[r:r + 1])
        wheel = self.plant.read_wheel_feedback()
        _observe(self.command[r:r + 1], self._imu[r:r + 1], wheel[r:r + 1], self._dw[r:r + 1],
                 self.prev_action[r:r + 1], _OBS_OFFSETS, self.obs[r:r + 1])
        self.terminated[r] = self.fell[r] = self.end_stop[r] = self.diverged[r] = False
        return float(d0)

    def push(self, robot: int, impulse: Any, duration: float = 0.01) -> None:
        """Push robot ``robot`` (N s, world [x, y] or [x, y, z], over ``duration`` s) from the next step on."""
        try:
            imp = real_array(impulse, "impulse")
            dur = float(duration)
        except (TypeError, ValueError) as exc:
            raise InvalidActionError(f"push: {exc}") from None
        if not (math.isfinite(dur) and 0.0 <= dur <= MAX_PUSH_DURATION):
            raise InvalidActionError(f"push duration must lie in [0, {MAX_PUSH_DURATION:g}] s, got {brief(duration)}")
        p = self.plant.params[robot]
        limit = MAX_PUSH_SPEEDS * p.no_load_wheel_speed * p.wheel_radius * p.total_mass
        if imp.shape in ((2,), (3,)) and np.all(np.isfinite(imp)) and float(np.linalg.norm(imp)) > limit:
            raise InvalidActionError(
                f"push impulse {float(np.linalg.norm(imp)):.4g} N s exceeds {limit:.0f} N s: it would throw the "
                f"{p.total_mass:.1f} kg robot at {MAX_PUSH_SPEEDS:g}x its top speed (no-load wheel speed x radius); "
                "beyond that the physics stops being a push (odd_gym/task.py, MAX_PUSH_SPEEDS)")
        try:
            self.plant.push(robot, imp, dur)
        except (TypeError, ValueError) as exc:
            raise InvalidActionError(str(exc)) from None

    def step(self, actions: Any, skip: np.ndarray | None = None) -> None:
        """One policy step of every robot with normalised actions ``(N, 4)``; results in the arrays.

        ``skip`` (bool ``(N,)``, optional): robots that are about to be reset (a vector env's autoreset). They step
        with the others but draw nothing from their random streams (no command resampling, no sensor noise), so
        their next episode starts from the same stream state as a single env's would; their observation rows are
        left stale."""
        try:
            a_in = real_array(actions, "actions")
        except (TypeError, ValueError) as exc:
            raise InvalidActionError(f"actions must be numbers of shape ({self.n}, {layout.ACTION_SIZE}): "
                                     f"{exc}") from None
        if a_in.shape != (self.n, layout.ACTION_SIZE):
            raise InvalidActionError(f"actions must have shape ({self.n}, {layout.ACTION_SIZE}), got {a_in.shape}")
        plant = self.plant
        a = self._action
        bad = _prepare(a_in, self._scale, a, plant.target)
        if bad >= 0:
            raise InvalidActionError(f"action contains NaN or inf: {a_in[bad].tolist()} (robot {bad})")
        plant.step(self.frame_skip, self._speed_mode)
        truth = plant.read_truth()
        if _advance(self.time, self.dt, self.scripted, self.next_command_t, self._due):
            due = self._due if skip is None else self._due & ~skip
            for r in np.flatnonzero(due).tolist():
                self._sample_command(r)
        _limit_spacing(self.command, self.scripted, truth, self._cmd_lo, self._cmd_hi)
        if self._measured:
            _reward_measured(truth, self.command, plant.current, self._wm, self._motor, self.reward_terms,
                             self.reward)
        else:
            _reward(truth, self.command, plant.current, a, self.prev_action, self._w, self._inv_imax,
                    self.reward_terms, self.reward)
        self.prev_action[:] = a
        if skip is None:
            rows = self._rows
            plant.imu.measure(rows, truth[:, T_IMU], self.time, self._imu)
            plant.draw_wire.measure(rows, truth[:, T_D], self.dt, self._dw)
        else:
            rows = np.flatnonzero(~skip)
            self._imu[rows] = plant.imu.measure(rows, truth[rows][:, T_IMU], self.time[rows],
                                                np.empty((rows.size, 8)))
            self._dw[rows] = plant.draw_wire.measure(rows, truth[rows, T_D], self.dt, np.empty((rows.size, 2)))
        wheel = plant.read_wheel_feedback()
        _observe(self.command, self._imu, wheel, self._dw, self.prev_action, _OBS_OFFSETS, self.obs)
        _terminate(truth, self._max_pitch, self._d_lo, self._d_hi, self.fell, self.end_stop, self.terminated)
        if self._measured:
            _fall_cost(self.terminated, self._fall, self.reward_terms, self.reward)
        if plant.diverged.any():  # MuJoCo reset an unstable simulation: the episode cannot go on from there
            self.diverged[:] = plant.diverged
            self.terminated |= plant.diverged
            self.reward[plant.diverged] = 0.0
            self.reward_terms[plant.diverged] = 0.0
        elif self._any_diverged:
            self.diverged[:] = False
        self._any_diverged = bool(self.diverged.any())

    # ------------------------------------------------------------------------------------------------
    def info(self, robot: int) -> dict[str, Any]:
        """The single env's info dict of robot ``robot`` after the last step or reset."""
        plant, r = self.plant, robot
        truth = plant.truth[r]
        b, left, right = plant.positions(r)
        return {
            "time": float(self.time[r]),
            "command": self.command[r].copy(),
            "body_velocity": truth[T_VEL:T_VEL + 4].copy(),
            "d": float(truth[T_D]),
            "pitch": float(truth[T_PITCH]),
            "roll": float(truth[T_ROLL]),
            "wheel_currents": plant.current[r].copy(),
            "wheel_speeds": truth[T_WHEEL:T_WHEEL + 4].copy(),
            "position_B": b,
            "position_L": left,
            "position_R": right,
        }


def real_array(x: Any, what: str) -> np.ndarray:
    """``x`` as a float64 array; refuses (ValueError) what ``np.asarray(x, float)`` would silently truncate or
    mangle: complex numbers (their imaginary part dropped), strings, bytes, objects."""
    a = np.asarray(x)
    if a.dtype.kind not in "biuf":
        kind = "complex numbers" if a.dtype.kind == "c" else f"{a.dtype} values"
        raise ValueError(f"{what} must be real numbers, got {kind}: {brief(x)}")
    return a.astype(np.float64, copy=False)


def _command(command: Any) -> np.ndarray:
    """``command`` checked: 4 finite real numbers, none beyond +-:data:`MAX_COMMAND`."""
    try:
        cmd = real_array(command, "command")
    except (TypeError, ValueError):
        raise InvalidActionError(f"command must be 4 finite numbers, got {brief(command)}") from None
    if cmd.shape != (4,) or not np.all(np.isfinite(cmd)):
        raise InvalidActionError(f"command must be 4 finite numbers, got {brief(command)}")
    if np.any(np.abs(cmd) > MAX_COMMAND):
        raise InvalidActionError(f"command {brief(cmd.tolist())} has a component beyond +-{MAX_COMMAND:g} (m/s, "
                                 "rad/s): a unit mistake, not a task (odd_gym/task.py, MAX_COMMAND)")
    return cmd


def whole(name: str, value: Any, least: int) -> int:
    """``value`` as an int >= ``least``; a float, a bool or a string is refused (``int(2.5)`` would be 2)."""
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be a whole number >= {least}, got {brief(value)}") from None
    if isinstance(value, (bool, np.bool_)) or v < least:
        raise ValueError(f"{name} must be a whole number >= {least}, got {brief(value)}")
    return v


def reset_options(options: Any) -> dict[str, Any]:
    """``reset(options=...)`` as a dict of its own: None or a mapping (``dict(5)``, ``dict("ab")`` would fail or
    mean nothing)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a mapping (dict) or None, got {type(options).__name__} "
                         f"{brief(options)}")
    return dict(options)


def _env_config(config: Any) -> EnvConfig:
    if not isinstance(config, EnvConfig):
        raise ConfigError(f"config must be an odd_gym.config.EnvConfig (EnvConfig.from_dict reads a mapping), got "
                          f"{type(config).__name__} {brief(config)}")
    return config


def _finite_option(options: dict[str, Any], key: str, default: float) -> float:
    if key not in options:
        return float(default)
    try:
        a = real_array(options[key], "")
        if a.shape != ():
            raise ValueError
        v = float(a)
    except (TypeError, ValueError):  # a string ("0.3") is no number either
        raise ValueError(f"reset option {key} must be a number, got {brief(options[key])}") from None
    if not math.isfinite(v):
        raise ValueError(f"reset option {key} must be finite, got {v}")
    return v


assert N_TRUTH == 19  # the kernels above index the truth columns by number (odd_gym.plant.T_*)
