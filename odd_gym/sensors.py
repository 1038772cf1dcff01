"""Sensor models of the ODD robot (IMU, wheel encoders, draw-wire) and the measurement processing
the robot runtime applies to real readings. Pure numpy; deterministic given a ``np.random.Generator``.

Two kinds of code live here, kept apart on purpose:

* **Measurement processing** -- used on the robot on real CAN data *and* in simulation:
  :func:`encoder_counts_to_rotor_angle`, :class:`MultiTurnTracker`, :class:`RateEstimator` (defined in the
  plain-Python :mod:`odd_gym.measurement`, which the robot runtime imports, and re-exported here), and the
  rpm conversion (:meth:`WheelEncoders.rpm_to_wheel_speed`, from :mod:`odd_gym.drive`). These
  are never random.
* **Sensor simulation** -- :class:`SensorNoise`, :class:`Imu`, :class:`WheelEncoders`,
  :class:`DrawWire`: turn the simulator's true state into what the hardware would report.

Units: rad, rad/s, m/s^2, m, m/s, s; frames and signs as in :mod:`odd_gym.conventions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from odd_gym import measurement
from odd_gym._jit import kernel
from odd_gym.drive import ENCODER_COUNTS_PER_TURN, M3508_GEAR_RATIO, rotor_rpm_to_wheel_speed
from odd_gym.measurement import (  # noqa: F401 - re-exported: the measurement processing lives there
    DRAW_WIRE_RATE_TAU,
    MultiTurnTracker,
    RateEstimator,
    encoder_counts_to_rotor_angle,
    rate_filter_gain,
)
from odd_gym.params import RobotParams

_TWO_PI = 2.0 * math.pi
#: C620 rpm feedback field is int16.
_RPM_MIN, _RPM_MAX = -32768, 32767
#: s: the longest IMU delay (the delay buffer holds imu_delay / period samples; a second is no IMU's delay).
MAX_IMU_DELAY = 1.0


# =============================================================================================
# Noise description
# =============================================================================================
@dataclass(frozen=True)
class SensorNoise:
    """Noise, bias and delay of the robot's sensors. Defaults: realistic for an STM32 board with an
    MPU6500/BMI088-class MEMS IMU (derivation and datasheet figures in ``docs/hardware.md``).

    Random quantities: white Gaussian noise is drawn per sample; biases are drawn once per episode
    (at ``reset(rng)``) from zero-mean Gaussians with the given std, per axis.
    """

    tilt_std: float = 0.002
    """rad: white noise on the IMU's attitude estimate [pitch, roll] (~0.11 deg)."""
    tilt_bias_std: float = 0.005
    """rad: per-episode offset of [pitch, roll] (board mounting / attitude-filter misalignment, ~0.3 deg)."""
    gyro_std: float = 0.003
    """rad/s: white noise per gyro sample (0.014 deg/s/sqrt(Hz) over ~180 Hz noise bandwidth)."""
    gyro_bias_std: float = 0.005
    """rad/s: per-episode gyro offset left after the start-up calibration (~0.3 deg/s)."""
    accel_std: float = 0.04
    """m/s^2: white noise per accelerometer sample (150-400 ug/sqrt(Hz) over ~150 Hz)."""
    accel_bias_std: float = 0.05
    """m/s^2: per-episode accelerometer offset (~5 mg, after calibration)."""
    imu_delay: float = 0.005
    """s: age of the IMU data when the policy sees it (sensor filter + STM32 fusion + transport).
    Applied in whole samples of the :class:`Imu` call period (see there)."""
    draw_wire_accuracy: float = 1e-3
    """-: bound on |d_meas - d| / d (the paper's +-0.1 % of reading). Never exceeded."""
    draw_wire_bias_share: float = 0.7
    """-: share of the accuracy budget spent on a per-episode gain error (uniform in
    +-share*accuracy); the rest is white noise with std (1-share)*accuracy/3, clipped at
    +-(1-share)*accuracy."""
    draw_wire_rate_tau: float = DRAW_WIRE_RATE_TAU
    """s: time constant of the first-order low-pass on the draw-wire finite-difference rate
    (not noise: kept by :meth:`none`)."""

    def __post_init__(self) -> None:
        for name in ("tilt_std", "tilt_bias_std", "gyro_std", "gyro_bias_std", "accel_std",
                     "accel_bias_std", "imu_delay", "draw_wire_accuracy", "draw_wire_rate_tau"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SensorNoise.{name} must be a finite number >= 0, got {v!r}")
        if self.imu_delay > MAX_IMU_DELAY:
            raise ValueError(f"SensorNoise.imu_delay must be at most {MAX_IMU_DELAY:g} s, got {self.imu_delay!r}")
        if not 0.0 <= self.draw_wire_bias_share <= 1.0:
            raise ValueError(f"draw_wire_bias_share must lie in [0, 1], got {self.draw_wire_bias_share}")
        if self.draw_wire_accuracy >= 0.5:
            raise ValueError("draw_wire_accuracy is a fraction of the reading; got >= 0.5")

    @classmethod
    def none(cls, draw_wire_rate_tau: float = DRAW_WIRE_RATE_TAU) -> SensorNoise:
        """Noiseless, bias-free, undelayed sensors (quantisation of the encoders remains)."""
        return cls(tilt_std=0.0, tilt_bias_std=0.0, gyro_std=0.0, gyro_bias_std=0.0, accel_std=0.0,
                   accel_bias_std=0.0, imu_delay=0.0, draw_wire_accuracy=0.0,
                   draw_wire_rate_tau=draw_wire_rate_tau)


# =============================================================================================
# IMU (simulation)
# =============================================================================================
#: Samples of white noise drawn at once per robot (cheap per call; the same stream for the same seed).
NOISE_BLOCK = 256


@kernel
def imu_measure_batch(rows: np.ndarray, x_true: np.ndarray, t_now: np.ndarray, buf: np.ndarray, tbuf: np.ndarray,
                      head: np.ndarray, count: np.ndarray, last_t: np.ndarray, bias: np.ndarray,
                      noise: np.ndarray, noise_i: np.ndarray, delay: np.ndarray, out: np.ndarray) -> int:
    """The IMU model of :class:`ImuBank` for the robots ``rows`` at their times ``t_now`` (s, one per entry of
    ``rows``): true values ``x_true`` (one row per entry of ``rows``: pitch, roll, gyro x y z, accel x y z) ->
    ``out`` (same layout, same rows).
    Returns -1, or the position in ``rows`` of a robot whose time went backwards (nothing done from there on)."""
    cap = buf.shape[1]
    for j in range(rows.shape[0]):
        r = rows[j]
        t = t_now[j]
        if t < last_t[r]:
            return j
        last_t[r] = t
        k = noise_i[r]
        noise_i[r] = k + 1
        h = (head[r] + 1) % cap
        head[r] = h
        for c in range(8):
            buf[r, h, c] = x_true[j, c] + bias[r, c] + noise[r, k, c]
        tbuf[r, h] = t
        n = count[r] + 1
        if n > cap:
            n = cap
        count[r] = n
        # Newest sample old enough; fall back to the oldest one held.
        limit = t - delay[r] + 1e-6
        idx = h
        found = False
        for _ in range(n):
            if tbuf[r, idx] <= limit:
                found = True
                break
            idx = (idx - 1) % cap
        if not found:
            idx = (h - n + 1) % cap
        for c in range(8):
            out[j, c] = buf[r, idx, c]
    return -1


class ImuBank:
    """The STM32 board's IMU output for N robots: attitude [pitch, roll], gyro (3,), accelerometer (3,).

    ``measure(rows, x_true, t)`` adds white noise and the episode's biases to the true values (one row
    ``[pitch, roll, gyro x y z, accel x y z]`` per robot), pushes the result into each robot's ring buffer and
    returns the **newest buffered sample that is at least** ``imu_delay`` **old** (``t_sample <= t - imu_delay``,
    with 1 us tolerance). Called at a fixed period ``T`` that makes the delay exactly ``ceil(imu_delay / T)``
    samples (e.g. 5 ms at 400 Hz: 2 samples; 0: the current sample). Until that much history exists after a
    reset, the oldest sample is returned (the sensor "held" its first reading). The buffer holds ``capacity``
    samples, so ``imu_delay / T`` must stay below ``capacity - 1``.

    Each robot has its own :class:`SensorNoise` (so noise can be randomised per robot) and its own
    ``np.random.Generator`` (given to :meth:`reset`): a robot's noise stream does not depend on the others.
    ``t`` (s) must not decrease between resets.
    """

    def __init__(self, noises: SensorNoise | list[SensorNoise], n: int | None = None,
                 sample_period: float | None = None, capacity: int = 64) -> None:
        if isinstance(noises, SensorNoise):
            noises = [noises] * (1 if n is None else int(n))
        elif n is not None and len(noises) != n:
            raise ValueError(f"got {len(noises)} SensorNoise for {n} robots")
        self.n = len(noises)
        self.capacity = int(capacity)
        if sample_period is not None:
            if not sample_period > 0:
                raise ValueError(f"sample_period must be > 0, got {sample_period}")
            worst = max(nz.imu_delay for nz in noises)
            self.capacity = max(self.capacity, math.ceil(worst / sample_period) + 2)
        self.sample_period = sample_period
        if self.capacity < 2:
            raise ValueError("capacity must be >= 2")
        n = self.n
        self._buf = np.zeros((n, self.capacity, 8))
        self._tbuf = np.full((n, self.capacity), -np.inf)
        self._head = np.full(n, -1, dtype=np.int64)
        self._count = np.zeros(n, dtype=np.int64)
        self._last_t = np.full(n, -np.inf)
        self._bias = np.zeros((n, 8))
        self._noise = np.zeros((n, NOISE_BLOCK, 8))
        self._noise_i = np.full(n, NOISE_BLOCK, dtype=np.int64)
        self._rngs: list[np.random.Generator] = [np.random.default_rng(0) for _ in range(n)]
        self._budget = 0
        self._std = np.zeros((n, 8))
        self._bias_std = np.zeros((n, 8))
        self._delay = np.zeros(n)
        self.noises: list[SensorNoise] = list(noises)
        for r, nz in enumerate(noises):
            self.set_noise(r, nz)

    def set_noise(self, robot: int, noise: SensorNoise) -> None:
        """Give robot ``robot`` another noise description (takes effect at its next :meth:`reset`)."""
        if self.sample_period is not None and math.ceil(noise.imu_delay / self.sample_period) + 2 > self.capacity:
            raise ValueError(f"imu_delay {noise.imu_delay} s needs a longer buffer than {self.capacity} samples")
        self.noises[robot] = noise
        self._std[robot] = [noise.tilt_std] * 2 + [noise.gyro_std] * 3 + [noise.accel_std] * 3
        self._bias_std[robot] = [noise.tilt_bias_std] * 2 + [noise.gyro_bias_std] * 3 + [noise.accel_bias_std] * 3
        self._delay[robot] = noise.imu_delay

    def reset(self, robot: int, rng: np.random.Generator) -> None:
        """Start an episode of robot ``robot``: draw its biases from ``rng`` (kept for its noise), empty its buffer."""
        self._rngs[robot] = rng
        self._bias[robot] = rng.standard_normal(8) * self._bias_std[robot]
        self._buf[robot] = 0.0
        self._tbuf[robot] = -np.inf
        self._head[robot] = -1
        self._count[robot] = 0
        self._last_t[robot] = -np.inf
        self._noise_i[robot] = NOISE_BLOCK  # a fresh block is drawn at the first measurement
        self._budget = 0

    def bias(self, robot: int) -> np.ndarray:
        """Robot ``robot``'s biases this episode: [tilt (2) rad, gyro (3) rad/s, accel (3) m/s^2]."""
        return self._bias[robot].copy()

    def _refill(self, rows: np.ndarray) -> None:
        # _budget: measurements of every robot that are sure to find noise left (skips the check in the hot path)
        if self._budget > 0 and rows.shape[0] == self.n:
            self._budget -= 1
            return
        for r in rows[self._noise_i[rows] >= NOISE_BLOCK].tolist():
            self._noise[r] = self._rngs[r].standard_normal((NOISE_BLOCK, 8)) * self._std[r]
            self._noise_i[r] = 0
        self._budget = int(NOISE_BLOCK - self._noise_i.max()) - 1 if rows.shape[0] == self.n else 0

    def measure(self, rows: np.ndarray, x_true: np.ndarray, t: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Measurements of the robots ``rows`` (int64 array) at their times ``t`` (s, float array like ``rows``)
        into ``out`` (``(len(rows), 8)``)."""
        self._refill(rows)
        bad = imu_measure_batch(rows, x_true, t, self._buf, self._tbuf, self._head, self._count,
                                self._last_t, self._bias, self._noise, self._noise_i, self._delay, out)
        if bad >= 0:
            r = int(rows[bad])
            raise ValueError(f"Imu.measure: time went backwards for robot {r} ({t[bad]} < {self._last_t[r]}); "
                             "call reset()")
        return out


class Imu:
    """The IMU model of one robot (:class:`ImuBank` with N = 1); see there for the model.

    ``measure(pitch, roll, gyro_body, accel_body, t)`` -> ``(tilt (2,), gyro (3,), accel (3,))``.
    """

    def __init__(self, noise: SensorNoise | None = None, sample_period: float | None = None,
                 capacity: int = 64) -> None:
        """``sample_period`` (s, optional): the intended call period; if given, the buffer is checked
        to be long enough for ``imu_delay`` (and grown if needed). The delay itself is time-based."""
        self.noise = SensorNoise() if noise is None else noise
        self._bank = ImuBank(self.noise, 1, sample_period, capacity)
        self.capacity = self._bank.capacity
        self.sample_period = sample_period
        self._rows = np.zeros(1, dtype=np.int64)
        self._x = np.zeros((1, 8))
        self._t = np.zeros(1)
        self._out = np.zeros((1, 8))

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: draw new biases from ``rng`` (kept for the noise) and empty the buffer."""
        self._bank.reset(0, rng)

    @property
    def bias(self) -> np.ndarray:
        """This episode's biases: [tilt (2) rad, gyro (3) rad/s, accel (3) m/s^2]."""
        return self._bank.bias(0)

    def measure_list(self, pitch: float, roll: float, gyro_body, accel_body, t: float) -> list[float]:
        """As :meth:`measure`, as one list ``[pitch, roll, gyro x y z, accel x y z]``."""
        x = self._x[0]
        x[0], x[1] = pitch, roll
        x[2:5] = gyro_body
        x[5:8] = accel_body
        self._t[0] = t
        return self._bank.measure(self._rows, self._x, self._t, self._out)[0].tolist()

    def measure(self, pitch: float, roll: float, gyro_body, accel_body, t: float):
        """Return ``(tilt (2,), gyro (3,), accel (3,))`` as the policy would see them at time ``t``."""
        y = np.array(self.measure_list(pitch, roll, gyro_body, accel_body, t))
        return y[0:2], y[2:5], y[5:8]


# =============================================================================================
# Wheel encoders
# =============================================================================================
@kernel
def rpm_feedback(wheel_speed: float, rpm_per_rad_s: float, rad_s_per_rpm: float) -> float:
    """Wheel speed (rad/s) as the C620 reports it: true speed -> integer rotor rpm (round half to even, int16
    range) -> rad/s. The constants come from :attr:`WheelEncoders.feedback_constants`."""
    rpm = round(wheel_speed * rpm_per_rad_s)
    return min(max(rpm, _RPM_MIN), _RPM_MAX) * rad_s_per_rpm


class WheelEncoders:
    """What the C620 feedback frame reports about each motor's motion.

    ``measure(wheel_angle, wheel_speed)`` -> ``(angle_counts, rpm)``, both ``np.int64`` arrays (4,):

    * rotor angle counts in 0..8191: ``floor(wheel_angle * gear_ratio / (2 pi) * 8192) mod 8192``
      (truncation, like an absolute encoder's LSB; angle 0 <-> count 0);
    * rotor speed in integer rpm: ``round(wheel_speed * gear_ratio * 60 / (2 pi))`` (int16 range).
      One rpm step is 2 pi / 60 / 19.2 = 5.45e-3 rad/s at the wheel.

    Deterministic: the brief's encoder has no noise beyond this quantisation.
    """

    def __init__(self, params: RobotParams | None = None, gear_ratio: float | None = None) -> None:
        """Gear ratio from ``gear_ratio``, else ``params.gear_ratio``, else the M3508 P19's 3591/187."""
        if gear_ratio is None:
            gear_ratio = params.gear_ratio if params is not None else M3508_GEAR_RATIO
        self.gear_ratio = float(gear_ratio)
        self._counts_per_wheel_rad = self.gear_ratio * ENCODER_COUNTS_PER_TURN / _TWO_PI
        self._rpm_per_wheel_rad_s = self.gear_ratio * 60.0 / _TWO_PI
        self._wheel_rad_s_per_rpm = 1.0 / self._rpm_per_wheel_rad_s

    def measure(self, wheel_angle, wheel_speed) -> tuple[np.ndarray, np.ndarray]:
        ang = np.asarray(wheel_angle, dtype=np.float64)
        spd = np.asarray(wheel_speed, dtype=np.float64)
        counts = np.floor(ang * self._counts_per_wheel_rad).astype(np.int64) % ENCODER_COUNTS_PER_TURN
        rpm = np.clip(np.rint(spd * self._rpm_per_wheel_rad_s), _RPM_MIN, _RPM_MAX).astype(np.int64)
        return counts, rpm

    def rpm_to_wheel_speed(self, rpm) -> np.ndarray:
        """Wheel speed (rad/s) from the reported rotor rpm."""
        return np.asarray(rotor_rpm_to_wheel_speed(rpm, self.gear_ratio), dtype=np.float64)

    def speed_feedback(self, wheel_speed) -> np.ndarray:
        """Wheel speed (rad/s) as the runtime sees it: true speed -> integer rotor rpm -> rad/s.

        Same result as ``rpm_to_wheel_speed(measure(...)[1])`` without the angle; cheap enough for the
        env's 400 Hz inner loop."""
        return np.array(self.speed_feedback_list(wheel_speed))

    def speed_feedback_list(self, wheel_speed) -> list[float]:
        """:meth:`speed_feedback` as a list of floats."""
        k, inv = self._rpm_per_wheel_rad_s, self._wheel_rad_s_per_rpm
        ws = wheel_speed.tolist() if isinstance(wheel_speed, np.ndarray) else wheel_speed
        return [rpm_feedback(w, k, inv) for w in ws]

    @property
    def feedback_constants(self) -> tuple[float, float]:
        """(rpm per wheel rad/s, wheel rad/s per rpm): the arguments of :func:`rpm_feedback`."""
        return self._rpm_per_wheel_rad_s, self._wheel_rad_s_per_rpm


# =============================================================================================
# Draw-wire spacing sensor
# =============================================================================================
#: :func:`odd_gym.measurement.rate_filter_update`, compiled (the draw-wire bank's kernel calls it).
rate_filter_update = kernel(measurement.rate_filter_update)


@kernel
def draw_wire_measure_batch(rows: np.ndarray, d_true: np.ndarray, dt: float, gain_err: np.ndarray,
                            noise: np.ndarray, noise_i: np.ndarray, noise_std: np.ndarray, noise_bound: np.ndarray,
                            prev: np.ndarray, has_prev: np.ndarray, rate: np.ndarray, rate_gain: np.ndarray,
                            out: np.ndarray) -> None:
    """The draw-wire model of :class:`DrawWireBank` for the robots ``rows``: true spacing ``d_true`` (m, one per
    entry of ``rows``) -> ``out[j] = (d_meas m, d_rate m/s)``."""
    for j in range(rows.shape[0]):
        r = rows[j]
        err = gain_err[r]
        if noise_std[r] > 0.0:
            k = noise_i[r]
            noise_i[r] = k + 1
            n = noise_std[r] * noise[r, k]
            b = noise_bound[r]
            err += b if n > b else (-b if n < -b else n)
        d_meas = d_true[j] * (1.0 + err)
        if has_prev[r]:
            rate[r] = rate_filter_update(prev[r], rate[r], d_meas, rate_gain[r], dt)
        has_prev[r] = True
        prev[r] = d_meas
        out[j, 0] = d_meas
        out[j, 1] = rate[r]


class DrawWireBank:
    """The draw-wire sensor measuring the group spacing d, and its rate, for N robots.

    Accuracy model (+-0.1 % of reading, paper): ``d_meas = d * (1 + g + n)`` with a per-episode gain
    error ``g ~ U(-s a, s a)`` and white noise ``n ~ N(0, ((1 - s) a / 3)^2)`` clipped at
    ``+-(1 - s) a`` (``a = draw_wire_accuracy``, ``s = draw_wire_bias_share``), so
    ``|d_meas - d| <= a |d|`` always. The rate is :class:`RateEstimator`'s filtered difference of ``d_meas``.
    One :class:`SensorNoise` and one ``np.random.Generator`` per robot, as in :class:`ImuBank`.
    """

    def __init__(self, noises: SensorNoise | list[SensorNoise], n: int | None = None) -> None:
        if isinstance(noises, SensorNoise):
            noises = [noises] * (1 if n is None else int(n))
        elif n is not None and len(noises) != n:
            raise ValueError(f"got {len(noises)} SensorNoise for {n} robots")
        self.n = n = len(noises)
        self.noises: list[SensorNoise] = list(noises)
        self._bias_bound = np.zeros(n)
        self._noise_bound = np.zeros(n)
        self._noise_std = np.zeros(n)
        self._tau = np.zeros(n)
        self._gain = np.zeros(n)
        self._noise = np.zeros((n, NOISE_BLOCK))
        self._noise_i = np.full(n, NOISE_BLOCK, dtype=np.int64)
        self._prev = np.zeros(n)
        self._has_prev = np.zeros(n, dtype=np.bool_)
        self._rate = np.zeros(n)
        self._rate_gain = np.ones(n)
        self._dt = -1.0
        self._budget = 0
        self._rngs: list[np.random.Generator] = [np.random.default_rng(0) for _ in range(n)]
        for r, nz in enumerate(noises):
            self.set_noise(r, nz)

    def set_noise(self, robot: int, noise: SensorNoise) -> None:
        """Give robot ``robot`` another noise description (takes effect at its next :meth:`reset`)."""
        self._budget = 0
        a, s = noise.draw_wire_accuracy, noise.draw_wire_bias_share
        self.noises[robot] = noise
        self._bias_bound[robot] = s * a
        self._noise_bound[robot] = (1.0 - s) * a
        self._noise_std[robot] = (1.0 - s) * a / 3.0
        self._tau[robot] = noise.draw_wire_rate_tau
        self._dt = -1.0

    def reset(self, robot: int, rng: np.random.Generator) -> None:
        """Start an episode of robot ``robot``: draw its gain error, reset its rate filter."""
        self._rngs[robot] = rng
        bb = float(self._bias_bound[robot])
        self._gain[robot] = float(rng.uniform(-bb, bb)) if bb > 0 else 0.0
        self._has_prev[robot] = False
        self._rate[robot] = 0.0
        self._noise_i[robot] = NOISE_BLOCK
        self._budget = 0

    def gain_error(self, robot: int) -> float:
        return float(self._gain[robot])

    def measure(self, rows: np.ndarray, d_true: np.ndarray, dt: float, out: np.ndarray) -> np.ndarray:
        """``out[j] = (d_meas, d_rate)`` (m, m/s) for the robots ``rows``, ``dt`` s after their last call."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        if dt != self._dt:
            self._rate_gain[:] = [rate_filter_gain(float(tau), dt) for tau in self._tau]
            self._dt = dt
        if self._budget > 0 and rows.shape[0] == self.n:
            self._budget -= 1  # every robot is sure to find noise left (see ImuBank._refill)
        else:
            noisy = self._noise_std > 0.0
            for r in rows[(self._noise_i[rows] >= NOISE_BLOCK) & noisy[rows]].tolist():
                self._noise[r] = self._rngs[r].standard_normal(NOISE_BLOCK)
                self._noise_i[r] = 0
            if rows.shape[0] != self.n:
                self._budget = 0
            elif noisy.any():
                self._budget = int(NOISE_BLOCK - self._noise_i[noisy].max()) - 1
            else:
                self._budget = 1 << 62
        draw_wire_measure_batch(rows, d_true, float(dt), self._gain, self._noise, self._noise_i, self._noise_std,
                                self._noise_bound, self._prev, self._has_prev, self._rate, self._rate_gain, out)
        return out


class DrawWire:
    """The draw-wire sensor of one robot (:class:`DrawWireBank` with N = 1); see there for the model."""

    def __init__(self, noise: SensorNoise | None = None) -> None:
        self.noise = SensorNoise() if noise is None else noise
        self._bank = DrawWireBank(self.noise, 1)
        self._rows = np.zeros(1, dtype=np.int64)
        self._d = np.zeros(1)
        self._out = np.zeros((1, 2))

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: draw the gain error, reset the rate filter."""
        self._bank.reset(0, rng)

    @property
    def gain_error(self) -> float:
        return self._bank.gain_error(0)

    def measure(self, d: float, dt: float) -> tuple[float, float]:
        """Return ``(d_meas, d_rate)`` in (m, m/s) for the true spacing ``d`` (m), ``dt`` s after the last call."""
        self._d[0] = d
        m, r = self._bank.measure(self._rows, self._d, dt, self._out)[0].tolist()
        return m, r
