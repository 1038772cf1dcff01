"""Replay an excitation log through the MuJoCo model of candidate robots, N candidates at once.

Two replays, one per kind of run (:mod:`policies.excitation`):

* **wheels off** (:func:`replay_wheels_off`): open loop. The robot is held in the air (root pose frozen, as on the
  stand) and the logged currents drive the M3508/C620 model (:mod:`odd_gym.actuators`, current mode of the plant)
  cycle by cycle; out come the wheel speeds as the ESC reports them (integer rotor rpm). Stable: the wheels are
  first-order systems.
* **ground** (:func:`replay_ground`): closed loop. A balancing robot is open-loop unstable (the logged currents
  would topple any model within a second), so the replay re-runs the prescribed run: the same excitation policy
  (the tuned PID with the run's command schedule) balances the candidate robot in ``ODD-v0``'s task
  (:class:`odd_gym.task.OddTask`, physics at the runtime's 1 ms cycle, the sensor models' white noise and delay, the
  candidate's IMU biases) and the replay records what the runtime logs: the observation (wheel speeds, IMU tilt and
  rates, draw-wire spacing) and the currents the speed loop sends.

Each candidate is one robot of the batched plant (:class:`odd_gym.plant.Plant`), so a finite-difference Jacobian
over k parameters costs one batched replay of k + 1 robots.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from odd_gym import layout
from odd_gym.config import EnvConfig
from odd_gym.params import RobotParams
from odd_gym.plant import Plant
from odd_gym.sensors import SensorNoise
from odd_gym.task import OddTask
from policies.excitation import ExcitationPolicy
from sysid.logs import RunLog

#: m: how far the replayed stand lifts the robot (simrobot.stand.STAND_LIFT; wheels clear of the floor).
STAND_LIFT = 0.05
#: Policy steps by which the runtime's tilt lags the replay's: on the bus the IMU's attitude frame of a sample
#: reaches the runtime after the policy's cycle that the replay gives it to (the frames' transport latency, 0.2 ms
#: in the simulated robot, puts it one IMU sample late; measured 2026-12-21: the logged tilt of ``x_moves`` is one
#: 5 ms step behind the same run's with zero latency, and the rest of the observation is not). Without this lag
#: the fit put the CoM height 9 mm high (docs/deploy.md, "System identification").
TILT_LAG_STEPS = 1


@dataclass(frozen=True)
class ImuBias:
    """Constant IMU offsets of one robot (rad, rad/s): added to the true tilt and rates."""

    pitch: float = 0.0
    roll: float = 0.0
    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)


def replay_wheels_off(params: Sequence[RobotParams], log: RunLog, contact: str = "virtual") -> np.ndarray:
    """Wheel speeds (rad/s, ESC rpm resolution) of each candidate at the end of every cycle of ``log``, driven by the
    log's currents: shape ``(N, n_cycles, 4)``. Cycle ``k``'s current drives the physics over ``[t_k, t_k+1]``."""
    plist = list(params)
    plant = Plant(plist, contact=contact, timestep=log.period, noise=SensorNoise.none())
    rng = np.random.default_rng(0)
    be, idx = plant.backend, plant.index
    for r, p in enumerate(plist):
        plant.reset(r, rng, p.d_init)
        be.qpos[r, idx.root_qpos + 2] += STAND_LIFT
    be.forward(np.arange(plant.n))
    for r in range(plant.n):
        plant.hold(r, True)
    n = len(log.i_cmd_c)
    out = np.empty((plant.n, n, 4))
    for k in range(n):
        plant.target[:] = log.i_cmd_c[k]
        plant.substep(speed_mode=False)
        plant.read_truth()
        out[:, k] = plant.read_wheel_feedback()
    return out


@dataclass
class GroundReplay:
    """What the runtime would have logged for each candidate: arrays ``(N, m, ...)`` per policy step."""

    obs: np.ndarray
    """(N, m, OBS_SIZE): the observation each candidate's policy saw (biases included)."""
    current: np.ndarray
    """(N, m, 4) A: the current sent in the last cycle of each policy step (the log's ``i_cmd_c[4::5]``)."""
    fell: np.ndarray
    """(N,) bool: the candidate fell or hit a slide stop (its arrays hold the last values from then on)."""


def replay_noise(noise: SensorNoise | None = None) -> SensorNoise:
    """The sensor noise of a replay: ``noise`` (default: the default sensor models) without its random biases (the
    fit's :class:`ImuBias` stands for them) and without the draw-wire's error. The white noise stays: the real run's
    noise makes the wheels jitter, and the gearbox's Coulomb friction averaged over that jitter is not the friction
    at the mean speed (a noiseless replay of a 10 mm/s spacing ramp misread the slide friction by -112 % of a 20 %
    perturbation, measured 2026-12-15)."""
    n = noise if noise is not None else SensorNoise()
    return dataclasses.replace(n, tilt_bias_std=0.0, gyro_bias_std=0.0, accel_bias_std=0.0, draw_wire_accuracy=0.0)


def replay_ground(params: Sequence[RobotParams], biases: Sequence[ImuBias], log: RunLog, contact: str = "virtual",
                  steps: int | None = None, noise: SensorNoise | None = None, seed: int = 0) -> GroundReplay:
    """Re-run ``log``'s excitation run on each candidate robot in closed loop (module docstring). Every candidate
    gets the same sensor-noise stream (seed ``seed``, :func:`replay_noise` of ``noise``): common random numbers,
    so that the candidates differ by their parameters only."""
    plist = list(params)
    n = len(plist)
    cfg = EnvConfig(physics_dt=log.period, policy_dt=log.dt)
    task = OddTask(n, plist, cfg, contact=contact, sensor_noise=replay_noise(noise))
    d0 = float(log.field("spacing")[0, 0])
    for r in range(n):
        task.reset(r, np.random.default_rng(seed), {"command": np.zeros(4), "d": d0, "pitch": 0.0, "yaw": 0.0})
    pols = [ExcitationPolicy(p, log.dt, log.run) for p in plist]
    for pol in pols:
        pol.reset()
    bias = np.zeros((n, layout.OBS_SIZE))
    for r, bi in enumerate(biases):
        bias[r, layout.OBS_SLICES["tilt"]] = (bi.pitch, bi.roll)
        bias[r, layout.OBS_SLICES["gyro"]] = bi.gyro
    m = len(log.obs) if steps is None else min(steps, len(log.obs))
    tilt = layout.OBS_SLICES["tilt"]
    lagged: list[np.ndarray] = []  # the last TILT_LAG_STEPS tilts, oldest first
    obs_out = np.zeros((n, m, layout.OBS_SIZE))
    cur_out = np.zeros((n, m, 4))
    fell = np.zeros(n, dtype=bool)
    acts = np.zeros((n, 4))
    for k in range(m):
        obs = task.obs.astype(np.float64) + bias
        if TILT_LAG_STEPS:
            lagged.append(obs[:, tilt].copy())
            obs[:, tilt] = lagged.pop(0) if len(lagged) > TILT_LAG_STEPS else lagged[0]
        obs_out[:, k] = np.where(fell[:, None], obs_out[:, k - 1] if k else obs, obs)
        for r in range(n):
            if not fell[r]:
                acts[r] = pols[r].act(obs[r])
        task.step(acts)
        cur_out[:, k] = np.where(fell[:, None], cur_out[:, k - 1] if k else 0.0, task.plant.current_command)
        fell |= task.terminated
    return GroundReplay(obs_out, cur_out, fell)
