"""CAN frames -> the robot's measured state -> the same observation vector ``ODD-v0`` produces.

:class:`RobotState` ingests decoded frames (``deploy.protocol``) with their arrival time and keeps, per
source, the newest values and when they arrived (the supervisor's watchdogs read ``last_rx``). It builds
the observation with :func:`odd_gym.layout.build_observation`, with the measurement processing of
:mod:`odd_gym.measurement` and the conversions of :mod:`odd_gym.drive` -- nothing is re-implemented here:

* ``wheel_speed`` -- rotor rpm (0x201..0x204) x ``rotor_rpm_to_wheel_speed`` (rad/s at the wheel), times the
  per-ESC sign of the calibration (+1 for every motor of the simulated robot);
* wheel angles -- :class:`odd_gym.measurement.MultiTurnTracker` on the rotor angle counts, once per cycle (logged,
  not observed);
* ``tilt`` / ``gyro`` / ``accel`` -- the three IMU frames (0x100..0x102), minus the calibration offsets;
* ``spacing`` -- the draw-wire frame (0x110) plus the calibration offset; ``spacing_rate`` --
  :class:`odd_gym.measurement.RateEstimator` with the env's time constant (``DRAW_WIRE_RATE_TAU``),
  updated once per new draw-wire sample with ``dt`` = counter steps x 10 ms;
* ``command`` -- the operator command frame (0x090); zero while that frame is stale or ``enable`` is off;
* ``prev_action`` -- kept by the runtime and passed in.

IMU combination: the three frames of one IMU sample carry the same counter. Each part is kept as it arrives;
when a part of a sample is lost the previous sample's part is used (at most one sample, 5 ms, apart), and
``imu_mismatch`` counts the observations built from parts with unequal counters. Combining only complete
samples would turn 5 % frame loss into 14 % sample loss and trip the 20 ms IMU watchdog every few seconds.

Pure python + numpy: no MuJoCo, no torch.
"""

from __future__ import annotations

import math

import numpy as np

from deploy import protocol as P
from deploy.calibration import Calibration
from odd_gym import layout
from odd_gym.drive import rotor_rpm_to_wheel_speed
from odd_gym.measurement import DRAW_WIRE_RATE_TAU, MultiTurnTracker, RateEstimator
from odd_gym.params import RobotParams

#: Watchdog sources, in log/table order.
SOURCES = ("esc1", "esc2", "esc3", "esc4", "imu_rates", "imu_attitude", "imu_accel", "draw_wire", "cmd_input",
           "heartbeat")
SOURCE_OF_ID = {
    0x201: "esc1", 0x202: "esc2", 0x203: "esc3", 0x204: "esc4",
    P.IMU_RATES_ID: "imu_rates", P.IMU_ATTITUDE_ID: "imu_attitude", P.IMU_ACCEL_ID: "imu_accel",
    P.DRAW_WIRE_ID: "draw_wire", P.COMMAND_INPUT_ID: "cmd_input", P.HEARTBEAT_ID: "heartbeat",
}
#: s: a source is stale after this long without a new (counter-advancing) frame; from protocol.FRAME_SPEC.
STALE_AFTER = {src: P.FRAMES[fid].stale_after_s for fid, src in SOURCE_OF_ID.items()}

_NEVER = -math.inf


class RobotState:
    """Newest decoded values of every source, their arrival times, and the observation built from them."""

    def __init__(self, params: RobotParams, calibration: Calibration | None = None) -> None:
        self.params = params
        self.cal = calibration if calibration is not None else Calibration()
        signs = self.cal.esc_signs
        k = rotor_rpm_to_wheel_speed(1.0, params.gear_ratio)  # rad/s at the wheel per rotor rpm (linear)
        self._rpm_to_w = [k * s for s in signs]
        self._signs = list(signs)
        rad_per_count = 2.0 * math.pi / (P.ENCODER_COUNTS_PER_TURN * params.gear_ratio)
        self._enc_off = [c * rad_per_count for c in self.cal.encoder_offsets]
        self.tracker = MultiTurnTracker(4, params.gear_ratio)
        self.rate = RateEstimator(DRAW_WIRE_RATE_TAU)
        self.reset()

    def reset(self) -> None:
        self.last_rx = dict.fromkeys(SOURCES, _NEVER)
        self.counters: dict[str, int | None] = dict.fromkeys(SOURCES, None)
        self.repeats = dict.fromkeys(SOURCES, 0)
        self.lost = dict.fromkeys(SOURCES, 0)
        self.frames = dict.fromkeys(SOURCES, 0)
        self.esc_rpm = [0, 0, 0, 0]
        self.esc_angle = [0, 0, 0, 0]
        self.esc_current = [0.0] * 4
        self.esc_temp = [0] * 4
        self.esc_payload = [b""] * 4
        self.esc_same = [0] * 4  # consecutive identical payloads (frozen ESC detection)
        self.wheel_speed = [0.0] * 4
        self.wheel_angle = [0.0] * 4
        self.gyro = [0.0, 0.0, 0.0]
        self.tilt = [0.0, 0.0]
        self.yaw = 0.0
        self.accel = [0.0, 0.0, 0.0]
        self.imu_counter = [-1, -1, -1]
        self.imu_mismatch = 0
        self.spacing = math.nan
        self.spacing_rate = 0.0
        self.command = [0.0, 0.0, 0.0, 0.0]
        self.cmd_raw = [0.0, 0.0, 0.0, 0.0]
        self.enable = False
        self.remote_ok = False
        self.status = 0
        self.tracker.reset()
        self._angles_new = False
        self.rate.reset()
        self._obs = np.zeros(layout.OBS_SIZE, dtype=np.float32)

    # ------------------------------------------------------------------------------------------
    def _fresh_counter(self, src: str, counter: int, modulus: int = 256) -> bool:
        """True if the frame's rolling counter advanced (a repeat means a frozen source: not fresh)."""
        prev = self.counters[src]
        self.counters[src] = counter
        if prev is None:
            return True
        steps = P.counter_steps(prev, counter, modulus)
        if steps == 0:
            self.repeats[src] += 1
            return False
        self.lost[src] += steps - 1
        return True

    def ingest(self, frame_id: int, data: bytes, t: float):
        """Decode and apply one standard-id data frame received at ``t`` (s). Returns the source name, or None
        for a frame that is not ours. Raises :class:`ProtocolError` for a malformed known frame."""
        dec = P.decode_frame(frame_id, data)
        if dec is None:
            return None
        src = SOURCE_OF_ID.get(frame_id)
        if src is None:  # ours but not an input (0x200 / 0x1FF seen on the bus): nothing to do
            return "command_echo"
        self.frames[src] += 1
        if frame_id > 0x200:  # C620 feedback: no counter
            i = frame_id - 0x201
            if data == self.esc_payload[i]:
                self.esc_same[i] += 1
            else:
                self.esc_same[i] = 0
                self.esc_payload[i] = data
            s = self._signs[i]
            self.esc_angle[i] = dec.angle_counts
            self.esc_rpm[i] = dec.speed_rpm
            self.esc_current[i] = s * dec.current_A
            self.esc_temp[i] = dec.temperature_C
            self.wheel_speed[i] = dec.speed_rpm * self._rpm_to_w[i]
            self._angles_new = True
            self.last_rx[src] = t
            return src
        if frame_id == P.IMU_RATES_ID:
            if self._fresh_counter(src, dec.counter):
                b = self.cal.gyro_bias
                self.gyro = [dec.gyro_x - b[0], dec.gyro_y - b[1], dec.gyro_z - b[2]]
                self.imu_counter[0] = dec.counter
                self.last_rx[src] = t
        elif frame_id == P.IMU_ATTITUDE_ID:
            if self._fresh_counter(src, dec.counter):
                o = self.cal.tilt_offset
                self.tilt = [dec.pitch - o[0], dec.roll - o[1]]
                self.yaw = dec.yaw
                self.imu_counter[1] = dec.counter
                self.last_rx[src] = t
        elif frame_id == P.IMU_ACCEL_ID:
            if self._fresh_counter(src, dec.counter):
                self.accel = [dec.accel_x, dec.accel_y, dec.accel_z]
                self.imu_counter[2] = dec.counter
                self.last_rx[src] = t
        elif frame_id == P.DRAW_WIRE_ID:
            prev = self.counters[src]
            if self._fresh_counter(src, dec.counter):
                steps = 1 if prev is None else P.counter_steps(prev, dec.counter)
                d = dec.d + self.cal.draw_wire_offset
                self.spacing = d
                self.spacing_rate = float(self.rate.update(d, steps * P.FRAMES[P.DRAW_WIRE_ID].sent_every_ms * 1e-3))
                self.last_rx[src] = t
        elif frame_id == P.COMMAND_INPUT_ID:
            if self._fresh_counter(src, dec.counter, 16):
                self.cmd_raw = [dec.xdot_B, dec.ydot_B, dec.phidot_B, dec.ddot]
                self.enable = dec.enable
                self.remote_ok = dec.remote_ok
                self.last_rx[src] = t
        elif frame_id == P.HEARTBEAT_ID:
            if self._fresh_counter(src, dec.counter):
                self.status = dec.status
                self.last_rx[src] = t
        return src

    def end_of_drain(self) -> None:
        """Once per cycle after the frames are ingested: unwrap the four rotor angles (one
        :class:`MultiTurnTracker` update per 1 ms cycle; a lost frame makes that wheel's step 2 ms long)."""
        if self._angles_new:
            self._angles_new = False
            ang = self.tracker.update(self.esc_angle).tolist()
            off, sg = self._enc_off, self._signs
            self.wheel_angle = [sg[i] * (ang[i] - off[i]) for i in range(4)]

    # ------------------------------------------------------------------------------------------
    def stale(self, t: float) -> list[str]:
        """Sources whose newest fresh frame is older than their stale bound at time ``t``."""
        lr = self.last_rx
        return [s for s, lim in STALE_AFTER.items() if t - lr[s] > lim]

    def command_now(self, t: float) -> list[float]:
        """The command the policy sees: the operator's while fresh and enabled, zero otherwise (docs/can_bus.md)."""
        if self.enable and t - self.last_rx["cmd_input"] <= STALE_AFTER["cmd_input"]:
            self.command = self.cmd_raw
        else:
            self.command = [0.0, 0.0, 0.0, 0.0]
        return self.command

    def observation(self, prev_action, t: float, command=None) -> np.ndarray:
        """The ``ODD-v0`` observation (float32, ``layout.OBS_SIZE``) from the newest values (held while a source
        is silent). ``command`` replaces the operator's (the runtime's ramp to zero in DEGRADED). Reuses one
        buffer."""
        c = self.imu_counter
        if not (c[0] == c[1] == c[2]):
            self.imu_mismatch += 1
        return layout.build_observation(
            self.command_now(t) if command is None else command, self.tilt, self.gyro, self.accel, self.wheel_speed,
            self.spacing, self.spacing_rate, prev_action, out=self._obs,
        )
