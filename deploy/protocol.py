"""The ODD CAN bus, specified once: frame ids, payload codecs, frame metadata and the bus-load budget.

One classical CAN bus at 1 Mbit/s, standard 11-bit ids, carries three kinds of traffic
(``docs/can_bus.md`` has the frame table and the sources for the DJI facts):

* ``0x200`` -- the NUC's current command for the C620 ESCs with ids 1..4 (four big-endian int16,
  +-16384 counts <-> +-20 A). ``0x1FF`` is the same frame for ESC ids 5..8 (absent on ODD).
* ``0x201..0x204`` -- the C620s' feedback, 1 kHz: rotor angle (0..8191), rotor speed (rpm), torque
  current (same scale as the command) and temperature (deg C), all big-endian as DJI defines them.
* ``0x080..0x110`` -- the STM32's frames (heartbeat, operator command, IMU, draw-wire), our own design:
  little-endian, every frame with a rolling counter so a frozen source can be told from a quiet one.

Hot path: precompiled :class:`struct.Struct` objects, no cantools and no numpy at runtime. ``deploy/odd.dbc``
describes the same frames for tools (cantools, SavvyCAN, candump decoders); ``tests/test_protocol.py``
checks that the two agree.

Errors: a payload of the wrong length, a non-finite value to encode, or a field outside its defined
range raises :class:`~odd_gym.errors.ProtocolError` (a ``ValueError``). A frame whose id is not ours is
*not* an error of the frame: :func:`decode_frame` returns ``None`` for it, so the caller can count
foreign frames without paying for an exception.
"""

from __future__ import annotations

import math
import struct
import timeit
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from odd_gym.drive import (
    C620_CURRENT_COUNTS,
    C620_MAX_CURRENT_A,
    ENCODER_COUNTS_PER_TURN,
)
from odd_gym.errors import ProtocolError

#: The DBC that describes this bus; installed with the package (``deploy/*.dbc`` is package data).
DBC_PATH = Path(__file__).with_name("odd.dbc")
#: Bump when a frame changes meaning; the DBC's VERSION line carries the same string.
PROTOCOL_VERSION = "odd-can-v1"

#: bit/s of the bus (the C620's fixed bit rate).
BITRATE = 1_000_000

# ---------------------------------------------------------------------------------------------
# Frame ids (standard 11-bit). Lower id = higher priority in arbitration.
# ---------------------------------------------------------------------------------------------
#: STM32 -> NUC, 20 Hz: rolling counter + status bits (e-stop first: the highest-priority frame we own).
HEARTBEAT_ID = 0x080
#: STM32 -> NUC, 50 Hz: the operator's command [xdot_B, ydot_B, phidot_B, ddot] and the enable switch.
COMMAND_INPUT_ID = 0x090
#: STM32 -> NUC, 200 Hz: IMU angular rate about B_x, B_y, B_z.
IMU_RATES_ID = 0x100
#: STM32 -> NUC, 200 Hz: IMU attitude (pitch, roll, yaw).
IMU_ATTITUDE_ID = 0x101
#: STM32 -> NUC, 200 Hz: IMU specific force along B_x, B_y, B_z.
IMU_ACCEL_ID = 0x102
#: STM32 -> NUC, 100 Hz: draw-wire spacing d.
DRAW_WIRE_ID = 0x110
#: NUC -> C620 ids 5..8 (not used on ODD; listed so a stray one is recognised, never sent by us).
C620_COMMAND_5_8_ID = 0x1FF
#: NUC -> C620 ids 1..4, 1 kHz: the current command.
C620_COMMAND_ID = 0x200
#: C620 id n -> NUC: feedback on 0x200 + n.
C620_FEEDBACK_BASE_ID = 0x200
C620_FEEDBACK_IDS = (0x201, 0x202, 0x203, 0x204)
#: Ids the ESCs own or may use: 0x1FF..0x208 (commands and feedback of ESC ids 1..8) and 0x700.
RESERVED_ESC_IDS = frozenset(range(0x1FF, 0x209)) | {0x700}

# ---------------------------------------------------------------------------------------------
# Scales (physical value = raw * scale). Encoders compute raw = round(value / scale), as cantools does.
# ---------------------------------------------------------------------------------------------
#: A per count of the C620 current command and torque-current feedback (20 / 16384, exact in binary).
AMPS_PER_COUNT = C620_MAX_CURRENT_A / C620_CURRENT_COUNTS
#: Largest rotor angle count (0..8191 <-> 0..360 deg).
ANGLE_MAX_COUNTS = ENCODER_COUNTS_PER_TURN - 1
# Physical conversions of these counts (rpm -> wheel rad/s, counts -> rad, multi-turn unwrapping) live in
# odd_gym.drive and odd_gym.measurement; this module stops at bus units (counts, rpm, A, deg C).

ATTITUDE_SCALE = 1e-4  # rad per count, +-3.2767 rad (covers yaw in (-pi, pi])
RATE_SCALE = 1e-3  # rad/s per count, +-32.767 rad/s (+-1877 deg/s)
ACCEL_SCALE = 2e-3  # m/s^2 per count, +-65.534 m/s^2 (+-6.7 g)
DRAW_WIRE_SCALE = 1e-5  # m per count, 0 .. 0.65535 m
LINEAR_CMD_SCALE = 1e-3  # m/s per count, +-32.767 m/s
YAW_RATE_CMD_SCALE = 1e-3  # rad/s per count, +-32.767 rad/s
SPACING_RATE_CMD_SCALE = 5e-3  # m/s per count, int8: -0.640 .. +0.635 m/s

#: Heartbeat status bits (uint16; bits not listed are reserved and sent as 0).
STATUS_ESTOP = 1 << 0  # emergency stop pressed or latched: the runtime must command zero current
STATUS_IMU_OK = 1 << 1  # IMU sampling and attitude filter healthy
STATUS_DRAW_WIRE_OK = 1 << 2  # draw-wire reading valid
STATUS_REMOTE_OK = 1 << 3  # operator remote link alive
STATUS_SUPPLY_LOW = 1 << 4  # battery under-voltage warning
STATUS_BITS = {
    "estop": STATUS_ESTOP,
    "imu_ok": STATUS_IMU_OK,
    "draw_wire_ok": STATUS_DRAW_WIRE_OK,
    "remote_ok": STATUS_REMOTE_OK,
    "supply_low": STATUS_SUPPLY_LOW,
}

_INF = math.inf

# ---------------------------------------------------------------------------------------------
# Decoded values
# ---------------------------------------------------------------------------------------------


class Currents(NamedTuple):
    """Current command of the four ESCs (A), as carried by 0x200 (or 0x1FF for ids 5..8)."""

    i1: float
    i2: float
    i3: float
    i4: float


class Feedback(NamedTuple):
    """One C620 feedback frame (0x201..0x204)."""

    angle_counts: int  # rotor mechanical angle, 0..8191 <-> 0..360 deg
    speed_rpm: int  # rotor speed, rpm (divide by the gear ratio for the output shaft)
    current_A: float  # torque current, A
    temperature_C: int  # motor temperature, deg C


class Heartbeat(NamedTuple):
    """STM32 heartbeat (0x080)."""

    status: int  # STATUS_* bits
    counter: int  # 0..255

    @property
    def estop(self) -> bool:
        return bool(self.status & STATUS_ESTOP)

    @property
    def imu_ok(self) -> bool:
        return bool(self.status & STATUS_IMU_OK)

    @property
    def draw_wire_ok(self) -> bool:
        return bool(self.status & STATUS_DRAW_WIRE_OK)

    @property
    def remote_ok(self) -> bool:
        return bool(self.status & STATUS_REMOTE_OK)

    @property
    def supply_low(self) -> bool:
        return bool(self.status & STATUS_SUPPLY_LOW)


class CommandInput(NamedTuple):
    """Operator command from the remote, relayed by the STM32 (0x090). Units as in ``odd_gym.conventions``."""

    xdot_B: float  # m/s
    ydot_B: float  # m/s
    phidot_B: float  # rad/s
    ddot: float  # m/s
    enable: bool  # enable/dead-man switch on the remote is on
    remote_ok: bool  # the STM32 receives the remote (False: the values are the STM32's zero fallback)
    counter: int  # 0..15


class ImuRates(NamedTuple):
    """IMU angular rate in B (0x100), rad/s."""

    gyro_x: float
    gyro_y: float
    gyro_z: float
    counter: int  # IMU sample index mod 256, the same in the three IMU frames of one sample


class ImuAttitude(NamedTuple):
    """IMU attitude (0x101), rad; signs as in ``odd_gym.conventions`` (pitch > 0: top leans forward)."""

    pitch: float
    roll: float
    yaw: float  # integrated by the STM32, wrapped to (-pi, pi], drifts
    counter: int


class ImuAccel(NamedTuple):
    """IMU specific force in B (0x102), m/s^2 (reads +g on z at rest)."""

    accel_x: float
    accel_y: float
    accel_z: float
    counter: int


class DrawWire(NamedTuple):
    """Draw-wire sensor (0x110): the spacing d = |LR|, m."""

    d: float
    counter: int  # 0..255


# ---------------------------------------------------------------------------------------------
# Codecs
# ---------------------------------------------------------------------------------------------
_CURRENTS = struct.Struct(">4h")
_FEEDBACK = struct.Struct(">HhhBx")
_HEARTBEAT = struct.Struct("<HB")
_COMMAND_INPUT = struct.Struct("<3hbB")
_IMU3 = struct.Struct("<3hB")
_DRAW_WIRE = struct.Struct("<HB")

_MAX_A = float(C620_MAX_CURRENT_A)
_MAX_COUNTS = int(C620_CURRENT_COUNTS)


def _check_len(data: bytes, n: int, what: str) -> None:
    if len(data) != n:
        raise ProtocolError(f"{what}: payload must be {n} bytes, got {len(data)}")


def _raw(value: float, scale: float, lo: int, hi: int, what: str) -> int:
    """round(value / scale), saturated to [lo, hi]; NaN/inf raise. (The STM32 firmware saturates the same way.)"""
    v = float(value)
    if not -_INF < v < _INF:
        raise ProtocolError(f"{what} must be finite, got {v}")
    r = round(v / scale)
    return lo if r < lo else hi if r > hi else r


def encode_currents(amps: Sequence[float]) -> bytes:
    """The 8-byte payload of 0x200 for ESCs 1..4 from four currents in A.

    Each current is clamped to +-20 A (so the counts stay within the C620's +-16384, well inside int16).
    NaN or inf raises :class:`ProtocolError`: a non-finite command is a bug upstream and never reaches the bus.
    """
    try:
        a1, a2, a3, a4 = amps
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"encode_currents needs 4 currents, got {amps!r}") from exc
    out = []
    for a in (a1, a2, a3, a4):
        a = float(a)
        if not -_INF < a < _INF:
            raise ProtocolError(f"current command must be finite, got {a} in {list(amps)!r}")
        if a > _MAX_A:
            a = _MAX_A
        elif a < -_MAX_A:
            a = -_MAX_A
        out.append(round(a / AMPS_PER_COUNT))
    return _CURRENTS.pack(*out)


#: The payload that commands zero current on all four ESCs. The C620's behaviour when commands stop
#: is not documented, so the runtime sends this explicitly on stop, fault and shutdown.
ZERO_CURRENTS = encode_currents((0.0, 0.0, 0.0, 0.0))


def decode_currents(data: bytes) -> Currents:
    """The four currents (A) of a 0x200 / 0x1FF payload (for the simulated ESC and for bus logs)."""
    if len(data) != 8:
        _check_len(data, 8, "C620 command")
    c1, c2, c3, c4 = _CURRENTS.unpack(data)
    m = _MAX_COUNTS
    if not (-m <= c1 <= m and -m <= c2 <= m and -m <= c3 <= m and -m <= c4 <= m):
        raise ProtocolError(f"C620 command counts {(c1, c2, c3, c4)} outside +-{m}")
    k = AMPS_PER_COUNT
    return Currents(c1 * k, c2 * k, c3 * k, c4 * k)


def decode_feedback(data: bytes) -> Feedback:
    """A C620 feedback payload (0x201..0x204, 8 bytes, big-endian) as a :class:`Feedback`."""
    if len(data) != 8:
        _check_len(data, 8, "C620 feedback")
    angle, speed, current, temp = _FEEDBACK.unpack(data)
    if angle > ANGLE_MAX_COUNTS:
        raise ProtocolError(f"C620 rotor angle {angle} outside 0..{ANGLE_MAX_COUNTS}")
    return Feedback(angle, speed, current * AMPS_PER_COUNT, temp)


def encode_feedback(angle_counts: int, speed_rpm: int, current_A: float, temperature_C: int) -> bytes:
    """A C620 feedback payload (for the simulated ESC). The angle is taken modulo 8192 (the encoder wraps);
    speed and temperature are saturated to int16 / uint8; the torque current to +-20 A."""
    return _FEEDBACK.pack(
        int(angle_counts) % ENCODER_COUNTS_PER_TURN,
        max(-32768, min(32767, int(speed_rpm))),
        _raw(current_A, AMPS_PER_COUNT, -_MAX_COUNTS, _MAX_COUNTS, "torque current"),
        max(0, min(255, int(temperature_C))),
    )


def decode_heartbeat(data: bytes) -> Heartbeat:
    if len(data) != 3:
        _check_len(data, 3, "heartbeat")
    return Heartbeat(*_HEARTBEAT.unpack(data))


def encode_heartbeat(status: int, counter: int) -> bytes:
    return _HEARTBEAT.pack(int(status) & 0xFFFF, int(counter) & 0xFF)


def decode_command_input(data: bytes) -> CommandInput:
    if len(data) != 8:
        _check_len(data, 8, "command input")
    x, y, p, dd, last = _COMMAND_INPUT.unpack(data)
    return CommandInput(
        x * LINEAR_CMD_SCALE,
        y * LINEAR_CMD_SCALE,
        p * YAW_RATE_CMD_SCALE,
        dd * SPACING_RATE_CMD_SCALE,
        bool(last & 0x10),
        bool(last & 0x20),
        last & 0x0F,
    )


def encode_command_input(
    xdot_B: float, ydot_B: float, phidot_B: float, ddot: float, enable: bool, remote_ok: bool, counter: int
) -> bytes:
    """Command-input payload; values saturate to their ranges, NaN/inf raise, the counter is taken mod 16."""
    return _COMMAND_INPUT.pack(
        _raw(xdot_B, LINEAR_CMD_SCALE, -32768, 32767, "xdot_B"),
        _raw(ydot_B, LINEAR_CMD_SCALE, -32768, 32767, "ydot_B"),
        _raw(phidot_B, YAW_RATE_CMD_SCALE, -32768, 32767, "phidot_B"),
        _raw(ddot, SPACING_RATE_CMD_SCALE, -128, 127, "ddot"),
        (int(counter) & 0x0F) | (0x10 if enable else 0) | (0x20 if remote_ok else 0),
    )


def decode_imu_rates(data: bytes) -> ImuRates:
    if len(data) != 7:
        _check_len(data, 7, "IMU rates")
    x, y, z, c = _IMU3.unpack(data)
    k = RATE_SCALE
    return ImuRates(x * k, y * k, z * k, c)


def _encode_imu3(a: float, b: float, c: float, counter: int, k: float, names: tuple[str, str, str]) -> bytes:
    """The three IMU frames' common layout: three int16 at scale ``k``, then a u8 counter."""
    return _IMU3.pack(_raw(a, k, -32768, 32767, names[0]), _raw(b, k, -32768, 32767, names[1]),
                      _raw(c, k, -32768, 32767, names[2]), int(counter) & 0xFF)


def encode_imu_rates(gyro_x: float, gyro_y: float, gyro_z: float, counter: int) -> bytes:
    return _encode_imu3(gyro_x, gyro_y, gyro_z, counter, RATE_SCALE, ("gyro_x", "gyro_y", "gyro_z"))


def decode_imu_attitude(data: bytes) -> ImuAttitude:
    if len(data) != 7:
        _check_len(data, 7, "IMU attitude")
    p, r, y, c = _IMU3.unpack(data)
    k = ATTITUDE_SCALE
    return ImuAttitude(p * k, r * k, y * k, c)


def encode_imu_attitude(pitch: float, roll: float, yaw: float, counter: int) -> bytes:
    return _encode_imu3(pitch, roll, yaw, counter, ATTITUDE_SCALE, ("pitch", "roll", "yaw"))


def decode_imu_accel(data: bytes) -> ImuAccel:
    if len(data) != 7:
        _check_len(data, 7, "IMU accel")
    x, y, z, c = _IMU3.unpack(data)
    k = ACCEL_SCALE
    return ImuAccel(x * k, y * k, z * k, c)


def encode_imu_accel(accel_x: float, accel_y: float, accel_z: float, counter: int) -> bytes:
    return _encode_imu3(accel_x, accel_y, accel_z, counter, ACCEL_SCALE, ("accel_x", "accel_y", "accel_z"))


def decode_draw_wire(data: bytes) -> DrawWire:
    if len(data) != 3:
        _check_len(data, 3, "draw wire")
    raw, c = _DRAW_WIRE.unpack(data)
    return DrawWire(raw * DRAW_WIRE_SCALE, c)


def encode_draw_wire(d: float, counter: int) -> bytes:
    return _DRAW_WIRE.pack(_raw(d, DRAW_WIRE_SCALE, 0, 0xFFFF, "d"), int(counter) & 0xFF)


# ---------------------------------------------------------------------------------------------
# Rolling counters and the encoder wrap (protocol-level helpers)
# ---------------------------------------------------------------------------------------------
def counter_steps(prev: int, new: int, modulus: int = 256) -> int:
    """How many steps a rolling counter advanced from ``prev`` to ``new`` (0 = repeated: a frozen source)."""
    return (new - prev) % modulus


def angle_delta_counts(prev: int, new: int) -> int:
    """Signed rotor-angle change from ``prev`` to ``new`` (both 0..8191), across the 8191 -> 0 wrap.

    Returns the shortest difference, in -4096..4095. It is unambiguous only while the rotor turns less than
    half a turn between the two samples: at 1 kHz that is 30 000 rpm, 2.7x the M3508's ideal no-load rotor
    speed (~11 300 rpm at 24 V); at that speed one lost frame still tracks, two in a row alias -- check the
    step against ``speed_rpm`` after a gap.
    """
    half = ENCODER_COUNTS_PER_TURN // 2
    return (new - prev + half) % ENCODER_COUNTS_PER_TURN - half


# ---------------------------------------------------------------------------------------------
# Frame metadata: one entry per frame, in DBC terms, so tests and docs can iterate.
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SignalSpec:
    """One signal of a frame, described as in the DBC (start bit in DBC numbering)."""

    name: str
    start: int
    length: int
    byte_order: str  # "big_endian" (DBC @0, Motorola) or "little_endian" (DBC @1, Intel)
    signed: bool
    scale: float
    minimum: float
    maximum: float
    unit: str
    field: str  # name of the field of the decoded NamedTuple it fills


@dataclass(frozen=True)
class FrameSpec:
    """One frame on the bus: id, sender, length, schedule, signals and its codec."""

    frame_id: int
    name: str  # message name in deploy/odd.dbc
    sender: str  # DBC node
    dlc: int
    period_ms: int | None  # None: not sent periodically
    slot_ms: int  # offset of its transmissions in the 1 ms schedule (ms mod period)
    stale_after_ms: int | None  # the runtime treats the source as lost after this long without a new frame
    signals: tuple[SignalSpec, ...]
    counter: str | None  # the rolling counter's field, None for DJI frames (they have none)
    counter_modulus: int
    decode: Callable[[bytes], Any]
    encode: Callable[[Any], bytes]  # inverse of decode: takes the decoded NamedTuple
    doc: str

    @property
    def rate_hz(self) -> float:
        return 0.0 if self.period_ms is None else 1000.0 / self.period_ms

    @property
    def sent_every_ms(self) -> int:
        """ms: the period of a periodic frame (ValueError for one sent on demand)."""
        if self.period_ms is None:
            raise ValueError(f"{self.name} is not sent periodically")
        return self.period_ms

    @property
    def stale_after_s(self) -> float:
        """s: how long the runtime waits for a new frame before the source is lost (ValueError if it is not
        watched)."""
        if self.stale_after_ms is None:
            raise ValueError(f"{self.name} is not watched for staleness")
        return self.stale_after_ms * 1e-3


def _le(name: str, byte: int, length: int, signed: bool, scale: float, unit: str, field: str,
        bit: int = 0) -> SignalSpec:
    lo = -(1 << (length - 1)) if signed else 0
    hi = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
    return SignalSpec(name, 8 * byte + bit, length, "little_endian", signed, scale,
                      round(lo * scale, 12), round(hi * scale, 12), unit, field)


def _be16(name: str, byte: int, signed: bool, scale: float, lo: float, hi: float, unit: str,
          field: str) -> SignalSpec:
    # DBC Motorola start bit = the MSB: bit 7 of the first byte.
    return SignalSpec(name, 8 * byte + 7, 16, "big_endian", signed, scale, lo, hi, unit, field)


def _imu_signals(prefix: str, names: tuple[str, str, str], scale: float, unit: str) -> tuple[SignalSpec, ...]:
    return tuple(_le(f"{prefix}{n}", 2 * i, 16, True, scale, unit, n) for i, n in enumerate(names)) + (
        _le("counter", 6, 8, False, 1, "", "counter"),
    )


def _cmd_signals(first_esc: int) -> tuple[SignalSpec, ...]:
    return tuple(
        _be16(f"current_cmd_{first_esc + i}", 2 * i, True, AMPS_PER_COUNT, -C620_MAX_CURRENT_A,
              C620_MAX_CURRENT_A, "A", f"i{i + 1}")
        for i in range(4)
    )


_FEEDBACK_SIGNALS = (
    _be16("rotor_angle", 0, False, 1, 0, ANGLE_MAX_COUNTS, "counts", "angle_counts"),
    _be16("rotor_speed", 2, True, 1, -32768, 32767, "rpm", "speed_rpm"),
    _be16("torque_current", 4, True, AMPS_PER_COUNT, -C620_MAX_CURRENT_A, C620_MAX_CURRENT_A, "A", "current_A"),
    SignalSpec("temperature", 55, 8, "big_endian", False, 1, 0, 255, "degC", "temperature_C"),
)


def _feedback_spec(n: int) -> FrameSpec:
    return FrameSpec(
        C620_FEEDBACK_BASE_ID + n, f"C620_FB_{n}", f"C620_{n}", 8, 1, 0, 5, _FEEDBACK_SIGNALS, None, 0,
        decode_feedback, lambda v: encode_feedback(*v),
        f"C620 ESC id {n} feedback: rotor angle, rotor speed, torque current, temperature (1 kHz, DJI default)",
    )


FRAME_SPEC: tuple[FrameSpec, ...] = (
    FrameSpec(
        HEARTBEAT_ID, "ODD_HEARTBEAT", "STM32", 3, 50, 9, 200,
        (
            _le("estop", 0, 1, False, 1, "", "status", bit=0),
            _le("imu_ok", 0, 1, False, 1, "", "status", bit=1),
            _le("draw_wire_ok", 0, 1, False, 1, "", "status", bit=2),
            _le("remote_ok", 0, 1, False, 1, "", "status", bit=3),
            _le("supply_low", 0, 1, False, 1, "", "status", bit=4),
            _le("counter", 2, 8, False, 1, "", "counter"),
        ),
        "counter", 256, decode_heartbeat, lambda v: encode_heartbeat(*v),
        "STM32 alive + status bits (bits 5..15 reserved, 0)",
    ),
    FrameSpec(
        COMMAND_INPUT_ID, "ODD_CMD_INPUT", "STM32", 8, 20, 4, 100,
        (
            _le("xdot_B", 0, 16, True, LINEAR_CMD_SCALE, "m/s", "xdot_B"),
            _le("ydot_B", 2, 16, True, LINEAR_CMD_SCALE, "m/s", "ydot_B"),
            _le("phidot_B", 4, 16, True, YAW_RATE_CMD_SCALE, "rad/s", "phidot_B"),
            _le("ddot", 6, 8, True, SPACING_RATE_CMD_SCALE, "m/s", "ddot"),
            _le("counter", 7, 4, False, 1, "", "counter"),
            _le("enable", 7, 1, False, 1, "", "enable", bit=4),
            _le("remote_ok", 7, 1, False, 1, "", "remote_ok", bit=5),
        ),
        "counter", 16, decode_command_input, lambda v: encode_command_input(*v),
        "operator command [xdot_B, ydot_B, phidot_B, ddot] from the remote, relayed by the STM32",
    ),
    FrameSpec(
        IMU_RATES_ID, "ODD_IMU_RATES", "STM32", 7, 5, 0, 20,
        _imu_signals("", ("gyro_x", "gyro_y", "gyro_z"), RATE_SCALE, "rad/s"),
        "counter", 256, decode_imu_rates, lambda v: encode_imu_rates(*v),
        "IMU angular rate about B_x, B_y, B_z",
    ),
    FrameSpec(
        IMU_ATTITUDE_ID, "ODD_IMU_ATTITUDE", "STM32", 7, 5, 1, 20,
        _imu_signals("", ("pitch", "roll", "yaw"), ATTITUDE_SCALE, "rad"),
        "counter", 256, decode_imu_attitude, lambda v: encode_imu_attitude(*v),
        "IMU attitude: pitch (top forward > 0), roll (top right > 0), yaw (CCW > 0, wrapped)",
    ),
    FrameSpec(
        IMU_ACCEL_ID, "ODD_IMU_ACCEL", "STM32", 7, 5, 2, 20,
        _imu_signals("", ("accel_x", "accel_y", "accel_z"), ACCEL_SCALE, "m/s^2"),
        "counter", 256, decode_imu_accel, lambda v: encode_imu_accel(*v),
        "IMU specific force along B_x, B_y, B_z (+g on z at rest)",
    ),
    FrameSpec(
        DRAW_WIRE_ID, "ODD_DRAW_WIRE", "STM32", 3, 10, 3, 50,
        (
            _le("d", 0, 16, False, DRAW_WIRE_SCALE, "m", "d"),
            _le("counter", 2, 8, False, 1, "", "counter"),
        ),
        "counter", 256, decode_draw_wire, lambda v: encode_draw_wire(*v),
        "draw-wire spacing d = |LR| between the two wheel groups",
    ),
    FrameSpec(
        C620_COMMAND_5_8_ID, "C620_CMD_5_8", "NUC", 8, None, 0, None, _cmd_signals(5), None, 0,
        decode_currents, encode_currents,
        "current command for C620 ids 5..8 -- not used on ODD, never sent by the runtime",
    ),
    FrameSpec(
        C620_COMMAND_ID, "C620_CMD_1_4", "NUC", 8, 1, 0, None, _cmd_signals(1), None, 0,
        decode_currents, encode_currents,
        "current command for C620 ids 1..4 (wheels 1..4), +-16384 <-> +-20 A",
    ),
    *(_feedback_spec(n) for n in (1, 2, 3, 4)),
)

#: frame id -> FrameSpec.
FRAMES: dict[int, FrameSpec] = {f.frame_id: f for f in FRAME_SPEC}
#: frame id -> decoder (payload bytes -> NamedTuple). The runtime's dispatch table.
DECODERS: dict[int, Callable[[bytes], Any]] = {f.frame_id: f.decode for f in FRAME_SPEC}


def decode_frame(frame_id: int, data: bytes) -> Any:
    """Decode a standard-id frame. Returns ``None`` for an id that is not ours (count those: they are
    foreign traffic, not a malformed frame); raises :class:`ProtocolError` for a malformed known frame."""
    dec = DECODERS.get(frame_id)
    if dec is None:
        return None
    return dec(data)


def decode_message(msg: Any) -> Any:
    """Decode a ``can.Message`` (duck-typed: arbitration_id, data, is_extended_id, is_remote_frame,
    is_error_frame). Extended-id, remote and error frames are never ours: ``None``."""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return None
    dec = DECODERS.get(msg.arbitration_id)
    if dec is None:
        return None
    return dec(bytes(msg.data))


def esc_index(frame_id: int) -> int:
    """0..3 for a C620 feedback id 0x201..0x204 (wheel i+1); :class:`ProtocolError` for any other id."""
    i = frame_id - C620_FEEDBACK_BASE_ID - 1
    if not 0 <= i < 4:
        raise ProtocolError(f"0x{frame_id:03X} is not a C620 feedback id of ESCs 1..4")
    return i


# ---------------------------------------------------------------------------------------------
# Bus-load budget
# ---------------------------------------------------------------------------------------------
def frame_bits(dlc: int, *, worst_case_stuffing: bool = True, extended: bool = False) -> int:
    """Bits one classical CAN data frame occupies on the bus, including the 3-bit interframe space.

    Standard id: SOF + 11 id + RTR + IDE + r0 + 4 DLC + 8*dlc data + 15 CRC = 34 + 8*dlc bits are subject
    to bit stuffing, followed by 13 fixed-form bits (CRC delimiter, ACK slot, ACK delimiter, 7 EOF, 3 IFS).
    Worst-case stuffing adds floor((34 + 8*dlc - 1) / 4) bits (a stuff bit after every 4 bits once the
    first 5 equal bits have been sent). Extended ids add 20 bits to the stuffed part (54 + 8*dlc).
    8 data bytes, standard id: 111 bits without stuffing, 135 worst case.
    """
    if not 0 <= dlc <= 8:
        raise ProtocolError(f"classical CAN dlc must be 0..8, got {dlc}")
    stuffed = (54 if extended else 34) + 8 * dlc
    stuff = (stuffed - 1) // 4 if worst_case_stuffing else 0
    return stuffed + 13 + stuff


def bus_load(frames: Iterable[FrameSpec] = FRAME_SPEC, bitrate: int = BITRATE, *,
             worst_case_stuffing: bool = True) -> float:
    """Average bus load (fraction of ``bitrate``) of the periodic frames."""
    bits_per_s = sum(
        frame_bits(f.dlc, worst_case_stuffing=worst_case_stuffing) * 1000.0 / f.period_ms
        for f in frames
        if f.period_ms is not None
    )
    return bits_per_s / bitrate


def peak_window_load(frames: Iterable[FrameSpec] = FRAME_SPEC, bitrate: int = BITRATE, *,
                     worst_case_stuffing: bool = True) -> float:
    """Largest load of any 1 ms slot of the schedule (each frame sent at ``slot_ms + k * period_ms``).

    Below 1.0 means every frame of a slot fits in its millisecond, so no 1 kHz ESC frame slips a period.
    """
    periodic = [(f, f.period_ms) for f in frames if f.period_ms is not None]
    hyper = 1
    for _, period in periodic:
        hyper = math.lcm(hyper, period)
    slots = [0] * hyper
    for f, period in periodic:
        bits = frame_bits(f.dlc, worst_case_stuffing=worst_case_stuffing)
        for t in range(f.slot_ms % period, hyper, period):
            slots[t] += bits
    return max(slots) / (bitrate * 1e-3)


# ---------------------------------------------------------------------------------------------
def _benchmark(n: int = 200_000) -> dict[str, float]:
    """µs per call of the hot-path codecs (``python -m deploy.protocol``)."""
    fb = encode_feedback(4095, -1234, 3.5, 41)
    rates = encode_imu_rates(0.1, -0.2, 0.3, 7)
    cases = {
        "encode_currents": lambda: encode_currents((1.0, -2.5, 20.5, -0.25)),
        "decode_feedback": lambda: decode_feedback(fb),
        "decode_frame(feedback)": lambda: decode_frame(0x202, fb),
        "decode_imu_rates": lambda: decode_imu_rates(rates),
        "encode_imu_rates": lambda: encode_imu_rates(0.1, -0.2, 0.3, 7),
    }
    return {k: min(timeit.repeat(f, number=n, repeat=5)) / n * 1e6 for k, f in cases.items()}


if __name__ == "__main__":
    for name, us in _benchmark().items():
        print(f"{name:24s} {us:6.2f} us/call")
    print(f"bus load (worst-case stuffing): average {bus_load():.1%}, peak 1 ms slot {peak_window_load():.1%}")
