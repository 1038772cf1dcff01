"""Measurement processing: what the robot's computer does with real readings -- and the simulation with simulated
ones (:mod:`odd_gym.sensors` re-exports all of it): the rotor-angle unwrap (:class:`MultiTurnTracker`) and the
draw-wire rate (:class:`RateEstimator`). Never random. Plain Python + numpy: no numba, no MuJoCo, no Gymnasium -- the
robot runtime (``deploy/``) imports this module; :mod:`odd_gym.sensors` compiles :func:`rate_filter_update` for the
simulated draw-wire bank.
"""

from __future__ import annotations

import math

import numpy as np

from odd_gym.drive import ENCODER_COUNTS_PER_TURN, M3508_GEAR_RATIO

_TWO_PI = 2.0 * math.pi
_HALF_TURN = ENCODER_COUNTS_PER_TURN // 2
#: s: time constant of the first-order low-pass on the draw-wire finite-difference rate (the env's
#: ``SensorNoise.draw_wire_rate_tau`` default and the robot runtime's).
DRAW_WIRE_RATE_TAU = 0.02


# =============================================================================================
# Wheel encoders
# =============================================================================================
def encoder_counts_to_rotor_angle(counts):
    """Rotor angle in rad (0 .. 2 pi) for C620 rotor-angle counts (0..8191)."""
    return np.asarray(counts, dtype=np.float64) * (_TWO_PI / ENCODER_COUNTS_PER_TURN)



class MultiTurnTracker:
    """Unwraps the rotor angle counts (0..8191, wrapping each rotor turn) into a continuous wheel angle.

    Between two readings the rotor is assumed to have moved by less than half a turn; the signed
    difference is ``((c - c_prev + 4096) mod 8192) - 4096`` counts, in either direction.
    Max trackable speed: < 4096 counts per reading, i.e. at the C620's 1 kHz feedback
    500 rotor turns/s = 30 000 rotor rpm = **163 rad/s at the wheel** (19.2:1), 2.7x the motor's
    no-load speed. At an update rate f, it is 163 * f / 1 kHz rad/s; a lost frame halves it.

    ``reset(reference_angle=None)``: the next reading initialises the tracker. Without a reference
    the wheel angle starts at that reading's rotor angle / gear ratio (in [0, 2 pi / 19.2)); with a
    reference wheel angle (rad) the start is the angle consistent with the reading nearest to it
    (the reference must be within half a rotor turn, 0.16 rad at the wheel, of the truth).
    """

    def __init__(self, n: int = 4, gear_ratio: float = M3508_GEAR_RATIO) -> None:
        self.n = int(n)
        self.gear_ratio = float(gear_ratio)
        self._rad_per_count = _TWO_PI / (ENCODER_COUNTS_PER_TURN * self.gear_ratio)
        self._total = np.zeros(self.n, dtype=np.int64)
        self._prev = np.zeros(self.n, dtype=np.int64)
        self._ref: np.ndarray | None = None
        self._initialised = False

    def reset(self, reference_angle=None) -> None:
        self._initialised = False
        self._ref = None if reference_angle is None else np.broadcast_to(
            np.asarray(reference_angle, dtype=np.float64), (self.n,)).copy()

    def update(self, counts) -> np.ndarray:
        """Feed one reading (ints 0..8191, shape (n,)); return the continuous wheel angle (rad)."""
        c = np.asarray(counts, dtype=np.int64)
        if c.shape != (self.n,):
            raise ValueError(f"counts must have shape ({self.n},), got {c.shape}")
        if np.any((c < 0) | (c >= ENCODER_COUNTS_PER_TURN)):
            raise ValueError(f"encoder counts must lie in 0..{ENCODER_COUNTS_PER_TURN - 1}, got {c.tolist()}")
        if not self._initialised:
            total = c.copy()
            if self._ref is not None:
                ref_counts = self._ref / self._rad_per_count
                turns = np.rint((ref_counts - c) / ENCODER_COUNTS_PER_TURN).astype(np.int64)
                total = c + turns * ENCODER_COUNTS_PER_TURN
            self._total = total
            self._initialised = True
        else:
            delta = (c - self._prev + _HALF_TURN) % ENCODER_COUNTS_PER_TURN - _HALF_TURN
            self._total = self._total + delta
        self._prev = c
        return self.angle

    @property
    def angle(self) -> np.ndarray:
        """Continuous wheel angle (rad) after the last update."""
        return self._total * self._rad_per_count

    @property
    def total_counts(self) -> np.ndarray:
        """Accumulated rotor counts (int64)."""
        return self._total.copy()


# =============================================================================================
# Draw-wire spacing sensor
# =============================================================================================
def rate_filter_update(prev: float, rate: float, value: float, gain: float, dt: float) -> float:
    """One step of :class:`RateEstimator`'s filtered difference: the new rate (units of value per s)."""
    return rate + gain * ((value - prev) / dt - rate)


def rate_filter_gain(tau: float, dt: float) -> float:
    """The low-pass gain ``1 - exp(-dt / tau)`` of :class:`RateEstimator` (1 for ``tau = 0``)."""
    return 1.0 if tau == 0.0 else -math.expm1(-dt / tau)


class RateEstimator:
    """Filtered finite-difference rate of a sampled signal (the robot runtime uses it on real
    draw-wire readings).

    ``raw = (x_k - x_{k-1}) / dt`` followed by a first-order low-pass with time constant ``tau``
    discretised exactly for a held input: ``y += (1 - exp(-dt / tau)) * (raw - y)`` (``tau = 0``:
    no filter). The first sample after :meth:`reset` returns ``initial_rate`` (default 0).
    Scalar or array signals of a fixed shape.
    """

    def __init__(self, tau: float) -> None:
        if not (math.isfinite(tau) and tau >= 0):
            raise ValueError(f"tau must be finite and >= 0, got {tau}")
        self.tau = float(tau)
        self._prev = None
        self._rate = 0.0
        self._dt = -1.0
        self._gain = 1.0

    def reset(self, initial_rate=0.0) -> None:
        self._prev = None
        self._rate = initial_rate

    @property
    def rate(self):
        return self._rate

    def update(self, value, dt: float):
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        if self._prev is None:
            self._prev = value
            return self._rate
        if dt != self._dt:
            self._dt = dt
            self._gain = rate_filter_gain(self.tau, dt)
        self._rate = rate_filter_update(self._prev, self._rate, value, self._gain, dt)
        self._prev = value
        return self._rate
