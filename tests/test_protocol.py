"""deploy.protocol: the struct codec agrees with deploy/odd.dbc, clamps, refuses malformed frames, survives
the encoder wrap, round-trips over python-can's virtual bus, and the bus-load budget holds."""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import random
import subprocess
import sys
import uuid

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy import protocol as P
from odd_gym import actuators
from odd_gym.actuators import C620_CURRENT_COUNTS, C620_MAX_CURRENT_A, ENCODER_COUNTS_PER_TURN
from odd_gym.errors import ProtocolError
from odd_gym.params import RobotParams

SPECS = P.FRAME_SPEC
SPEC_IDS = [f"0x{f.frame_id:03X}-{f.name}" for f in SPECS]
STM32_SPECS = [f for f in SPECS if f.sender == "STM32"]
LSB_A = C620_MAX_CURRENT_A / C620_CURRENT_COUNTS


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(P.DBC_PATH), strict=True)


# ---------------------------------------------------------------------------------------------
# helpers: FRAME_SPEC signals <-> decoded NamedTuples
# ---------------------------------------------------------------------------------------------
def _value_type(spec):
    return type(spec.decode(bytes(spec.dlc)))


def _raw_range(sig):
    return round(sig.minimum / sig.scale), round(sig.maximum / sig.scale)


def _to_signals(spec, value) -> dict[str, float]:
    """Decoded NamedTuple -> {DBC signal name: physical value}."""
    out = {}
    for sig in spec.signals:
        if sig.field == "status":
            out[sig.name] = (value.status >> sig.start) & 1
        else:
            out[sig.name] = getattr(value, sig.field)
    return {k: int(v) if isinstance(v, bool) else v for k, v in out.items()}


def _from_signals(spec, phys: dict[str, float]):
    """{DBC signal name: physical value} -> the decoded NamedTuple type of the frame."""
    nt = _value_type(spec)
    fields: dict[str, object] = {}
    for sig in spec.signals:
        v = phys[sig.name]
        if sig.field == "status":
            fields["status"] = int(fields.get("status", 0)) | (int(v) << sig.start)
        elif sig.field in ("enable", "remote_ok"):
            fields[sig.field] = bool(v)
        else:
            fields[sig.field] = v
    return nt(**fields)


@st.composite
def _raw_signals(draw, spec):
    """Random raw integers for every signal of a frame, within the DBC ranges; returned as physical values."""
    phys = {}
    for sig in spec.signals:
        lo, hi = _raw_range(sig)
        phys[sig.name] = draw(st.integers(lo, hi)) * sig.scale
    return phys


def _close(a, b, tol=1e-9):
    return math.isclose(float(a), float(b), rel_tol=0, abs_tol=tol)


# ---------------------------------------------------------------------------------------------
# The DBC and FRAME_SPEC describe the same bus
# ---------------------------------------------------------------------------------------------
def test_dbc_is_package_data_next_to_protocol():
    assert P.DBC_PATH.parent == P.DBC_PATH.__class__(P.__file__).parent
    assert (importlib.resources.files("deploy") / "odd.dbc").is_file()


def test_dbc_version_matches(db):
    assert db.version == P.PROTOCOL_VERSION


def test_dbc_and_frame_spec_list_the_same_frames(db):
    assert {m.frame_id for m in db.messages} == {f.frame_id for f in SPECS}
    assert len(P.FRAMES) == len(SPECS)  # no duplicated id in FRAME_SPEC


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_dbc_message_matches_frame_spec(db, spec):
    m = db.get_message_by_frame_id(spec.frame_id)
    assert m.name == spec.name
    assert not m.is_extended_frame
    assert m.length == spec.dlc
    assert m.senders == [spec.sender]
    assert m.cycle_time == spec.period_ms
    assert [s.name for s in m.signals] == [s.name for s in spec.signals]
    for ours in spec.signals:
        theirs = m.get_signal_by_name(ours.name)
        assert theirs.start == ours.start, ours.name
        assert theirs.length == ours.length, ours.name
        assert theirs.byte_order == ours.byte_order, ours.name
        assert theirs.is_signed == ours.signed, ours.name
        assert theirs.scale == ours.scale, ours.name
        assert theirs.offset == 0, ours.name
        assert _close(theirs.minimum, ours.minimum), ours.name
        assert _close(theirs.maximum, ours.maximum), ours.name
        assert (theirs.unit or "") == ours.unit, ours.name


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_spec_signals_cover_the_decoded_fields(spec):
    fields = {s.field for s in spec.signals}
    assert fields == set(_value_type(spec)._fields)


def test_ids_standard_clear_of_esc_range_and_ordered_by_priority():
    for f in SPECS:
        assert 0 <= f.frame_id < 0x800
    for f in STM32_SPECS:
        assert f.frame_id not in P.RESERVED_ESC_IDS, f.name
    # safety first: heartbeat (e-stop) < operator command (enable) < IMU (rates, attitude, accel) < draw-wire
    order = [P.HEARTBEAT_ID, P.COMMAND_INPUT_ID, P.IMU_RATES_ID, P.IMU_ATTITUDE_ID, P.IMU_ACCEL_ID, P.DRAW_WIRE_ID]
    assert order == sorted(order)
    assert sorted(f.frame_id for f in STM32_SPECS) == order
    # all STM32 frames win arbitration against the ESC traffic (each delays an ESC frame by <= one frame)
    assert max(order) < P.C620_COMMAND_5_8_ID
    assert P.C620_FEEDBACK_IDS == tuple(P.C620_FEEDBACK_BASE_ID + n for n in (1, 2, 3, 4))


def test_every_stm32_frame_has_a_rolling_counter():
    for f in STM32_SPECS:
        assert f.counter == "counter"
        sig = next(s for s in f.signals if s.field == "counter")
        assert 2**sig.length == f.counter_modulus
        assert f.stale_after_ms is not None and f.stale_after_ms > f.period_ms


# ---------------------------------------------------------------------------------------------
# Codec vs cantools, both directions, random values (hypothesis)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_cantools_encode_ours_decode(db, spec, data):
    phys = data.draw(_raw_signals(spec))
    payload = db.encode_message(spec.frame_id, phys, strict=False)
    assert len(payload) == spec.dlc
    ours = spec.decode(payload)
    got = _to_signals(spec, ours)
    for name, v in phys.items():
        assert _close(got[name], v), (name, got[name], v)
    assert spec.encode(ours) == payload  # and back, byte for byte


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_ours_encode_cantools_decode(db, spec, data):
    phys = data.draw(_raw_signals(spec))
    payload = spec.encode(_from_signals(spec, phys))
    assert payload == db.encode_message(spec.frame_id, phys, strict=False)
    theirs = db.decode_message(spec.frame_id, payload, decode_choices=False)
    for name, v in phys.items():
        assert _close(theirs[name], v), (name, theirs[name], v)


@pytest.mark.parametrize("spec", STM32_SPECS, ids=[f.name for f in STM32_SPECS])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_off_grid_values_round_to_nearest_lsb(db, spec, data):
    """Arbitrary floats (not multiples of the scale) come back within half an LSB, as cantools decodes them."""
    phys = {}
    for sig in spec.signals:
        if sig.scale == 1:
            lo, hi = _raw_range(sig)
            phys[sig.name] = data.draw(st.integers(lo, hi))
        else:
            phys[sig.name] = data.draw(st.floats(sig.minimum, sig.maximum, allow_nan=False))
    payload = spec.encode(_from_signals(spec, phys))
    theirs = db.decode_message(spec.frame_id, payload, decode_choices=False)
    for sig in spec.signals:
        assert abs(theirs[sig.name] - phys[sig.name]) <= sig.scale / 2 * (1 + 1e-9), sig.name


# ---------------------------------------------------------------------------------------------
# Current command: clamping, int16 bounds, NaN
# ---------------------------------------------------------------------------------------------
def test_current_scale_is_the_c620s():
    payload = P.encode_currents((20.0, -20.0, 10.0, -0.0))
    assert payload == bytes.fromhex("4000 C000 2000 0000")  # +16384, -16384, +8192, 0 big-endian
    assert P.decode_currents(payload) == (20.0, -20.0, 10.0, 0.0)


def test_currents_clamp_at_20_amps_and_never_leave_the_c620_range():
    big = (25.0, -25.0, 1e30, -1e30)
    counts = [int.from_bytes(P.encode_currents(big)[i : i + 2], "big", signed=True) for i in (0, 2, 4, 6)]
    assert counts == [C620_CURRENT_COUNTS, -C620_CURRENT_COUNTS] * 2
    assert P.decode_currents(P.encode_currents(big)) == (20.0, -20.0, 20.0, -20.0)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=4, max_size=4))
def test_currents_any_finite_input(amps):
    back = P.decode_currents(P.encode_currents(amps))
    for a, b in zip(amps, back, strict=True):
        clamped = min(C620_MAX_CURRENT_A, max(-C620_MAX_CURRENT_A, a))
        assert -C620_MAX_CURRENT_A <= b <= C620_MAX_CURRENT_A
        assert abs(b - clamped) <= LSB_A / 2 + 1e-12


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_current_never_reaches_the_bus(bad):
    with pytest.raises(ProtocolError):
        P.encode_currents((0.0, bad, 0.0, 0.0))


@pytest.mark.parametrize("amps", [(), (1.0, 2.0, 3.0), (1.0, 2.0, 3.0, 4.0, 5.0), None])
def test_wrong_number_of_currents(amps):
    with pytest.raises(ProtocolError):
        P.encode_currents(amps)


def test_numpy_currents_accepted():
    np = pytest.importorskip("numpy")
    assert P.encode_currents(np.array([1.0, -1.0, 0.5, 0.0])) == P.encode_currents((1.0, -1.0, 0.5, 0.0))


def test_zero_currents_frame():
    assert P.ZERO_CURRENTS == bytes(8)
    assert P.decode_currents(P.ZERO_CURRENTS) == (0.0, 0.0, 0.0, 0.0)


def test_command_counts_beyond_the_c620_range_are_refused():
    payload = (16385).to_bytes(2, "big", signed=True) + bytes(6)
    with pytest.raises(ProtocolError):
        P.decode_currents(payload)


def test_protocol_error_is_a_value_error():
    assert issubclass(ProtocolError, ValueError)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_stm32_encoders_refuse_non_finite(bad):
    with pytest.raises(ProtocolError):
        P.encode_imu_rates(bad, 0.0, 0.0, 0)
    with pytest.raises(ProtocolError):
        P.encode_command_input(0.0, 0.0, 0.0, bad, True, True, 0)
    with pytest.raises(ProtocolError):
        P.encode_draw_wire(bad, 0)


def test_stm32_encoders_saturate():
    assert P.decode_imu_rates(P.encode_imu_rates(100.0, -100.0, 0.0, 0))[:2] == pytest.approx((32.767, -32.768))
    assert P.decode_draw_wire(P.encode_draw_wire(-0.1, 0)).d == 0.0
    assert P.decode_draw_wire(P.encode_draw_wire(1.0, 0)).d == pytest.approx(0.65535)
    assert P.decode_command_input(P.encode_command_input(0, 0, 0, 5.0, False, False, 0)).ddot == pytest.approx(0.635)


# ---------------------------------------------------------------------------------------------
# Wrong lengths, unknown ids
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_wrong_length_raises(spec):
    for n in range(0, 10):
        if n == spec.dlc:
            continue
        with pytest.raises(ProtocolError):
            spec.decode(bytes(n))
        with pytest.raises(ValueError):
            P.decode_frame(spec.frame_id, bytes(n))


def test_unknown_ids_are_reported_distinctly_from_malformed_frames():
    for fid in (0x000, 0x123, 0x205, 0x208, 0x700, 0x7FF):
        assert P.decode_frame(fid, bytes(8)) is None
    assert P.decode_frame(0x201, bytes(8)) is not None
    with pytest.raises(ProtocolError):
        P.decode_frame(0x201, bytes(7))


def test_dispatch_table_uses_the_right_decoder():
    assert isinstance(P.decode_frame(0x203, P.encode_feedback(1, 2, 0.0, 3)), P.Feedback)
    assert isinstance(P.decode_frame(P.IMU_ATTITUDE_ID, P.encode_imu_attitude(0, 0, 0, 0)), P.ImuAttitude)
    assert isinstance(P.decode_frame(P.HEARTBEAT_ID, P.encode_heartbeat(0, 0)), P.Heartbeat)
    assert P.DECODERS[P.C620_COMMAND_ID] is P.decode_currents
    assert [P.esc_index(i) for i in P.C620_FEEDBACK_IDS] == [0, 1, 2, 3]
    with pytest.raises(ProtocolError):
        P.esc_index(0x205)


def test_heartbeat_status_bits():
    hb = P.decode_heartbeat(P.encode_heartbeat(P.STATUS_ESTOP | P.STATUS_REMOTE_OK, 200))
    assert hb.estop and hb.remote_ok and not hb.imu_ok and not hb.draw_wire_ok and not hb.supply_low
    assert hb.counter == 200
    assert len(set(P.STATUS_BITS.values())) == len(P.STATUS_BITS)


def test_command_input_flags_and_counter_share_the_last_byte():
    payload = P.encode_command_input(0.5, -0.25, 1.0, 0.1, True, False, 17)
    assert payload[7] == 0x10 | 1  # enable | counter 17 mod 16
    ci = P.decode_command_input(payload)
    assert ci.enable and not ci.remote_ok and ci.counter == 1
    assert (ci.xdot_B, ci.ydot_B, ci.phidot_B, ci.ddot) == pytest.approx((0.5, -0.25, 1.0, 0.1))


# ---------------------------------------------------------------------------------------------
# Feedback: angle range, the 8191 -> 0 wrap, multi-turn tracking, rolling counters
# ---------------------------------------------------------------------------------------------
def test_feedback_fields_big_endian():
    fb = P.decode_feedback(bytes.fromhex("1FFF FB2E 0800 2A 00"))
    assert fb == P.Feedback(8191, -1234, 2048 * LSB_A, 42)
    assert fb.current_A == pytest.approx(2.5)


def test_feedback_angle_out_of_range_is_refused():
    with pytest.raises(ProtocolError):
        P.decode_feedback(bytes.fromhex("2000 0000 0000 00 00"))  # 8192


def test_encode_feedback_wraps_the_angle():
    assert P.decode_feedback(P.encode_feedback(ENCODER_COUNTS_PER_TURN, 0, 0.0, 30)).angle_counts == 0
    assert P.decode_feedback(P.encode_feedback(-1, 0, 0.0, 30)).angle_counts == 8191


def test_angle_delta_across_the_wrap():
    assert P.angle_delta_counts(8191, 0) == 1
    assert P.angle_delta_counts(0, 8191) == -1
    assert P.angle_delta_counts(8000, 100) == 292
    assert P.angle_delta_counts(100, 8000) == -292
    assert P.angle_delta_counts(5, 5) == 0
    assert P.angle_delta_counts(0, 4095) == 4095
    assert P.angle_delta_counts(0, 4096) == -4096


@settings(max_examples=200, deadline=None)
@given(
    start=st.integers(0, 8191),
    steps=st.lists(st.integers(-4095, 4095), min_size=1, max_size=300),
)
def test_multi_turn_tracking_through_the_codec(start, steps):
    """Rotor motion -> feedback frames -> decode -> accumulate: the total equals the true motion, however
    often the angle wraps, as long as each step is under half a turn (1 kHz: < 30 000 rpm)."""
    true_pos = start
    prev = P.decode_feedback(P.encode_feedback(start, 0, 0.0, 25)).angle_counts
    total = 0
    for s in steps:
        true_pos += s
        new = P.decode_feedback(P.encode_feedback(true_pos, 0, 0.0, 25)).angle_counts
        assert 0 <= new <= 8191
        total += P.angle_delta_counts(prev, new)
        prev = new
    assert total == true_pos - start


def test_multi_turn_at_full_m3508_speed_with_lost_frames():
    """At the M3508's ideal no-load rotor speed (~11 300 rpm at 24 V, ~1540 counts per 1 kHz frame) one lost
    frame still tracks, two in a row alias -- the reason a gap must be checked against speed_rpm."""
    p = RobotParams()
    rotor_rpm = p.no_load_wheel_speed * p.gear_ratio * 60 / (2 * math.pi)
    assert 10_000 < rotor_rpm < 12_000
    per_ms = rotor_rpm * ENCODER_COUNTS_PER_TURN / 60_000
    two, three = round(2 * per_ms), round(3 * per_ms)
    assert P.angle_delta_counts(0, two % 8192) == two  # one frame lost: still right
    assert P.angle_delta_counts(0, three % 8192) == three - 8192  # two lost: aliased backwards


def test_multi_turn_tracker_from_odd_gym_sensors_through_the_codec():
    """odd_gym.sensors.MultiTurnTracker (the runtime's unwrapper) fed with decoded feedback frames of four
    wheels: it tracks the true rotor motion across many wraps, and agrees with angle_delta_counts."""
    sensors = pytest.importorskip("odd_gym.sensors")
    tracker_cls = getattr(sensors, "MultiTurnTracker", None)
    if tracker_cls is None:
        pytest.skip("odd_gym.sensors has no MultiTurnTracker yet")
    rng = random.Random(1234)
    tracker = tracker_cls(4)
    true = [rng.randrange(8192) for _ in range(4)]
    start = list(true)
    ours = [0, 0, 0, 0]
    prev = None
    for k in range(3000):
        if k:
            true = [t + rng.randint(-2000, 2000) + 1000 * (i - 1) for i, t in enumerate(true)]
        counts = [P.decode_feedback(P.encode_feedback(t, 0, 0.0, 30)).angle_counts for t in true]
        tracker.update(counts)
        if prev is not None:
            ours = [o + P.angle_delta_counts(p, c) for o, p, c in zip(ours, prev, counts, strict=True)]
        prev = counts
    total = [int(x) for x in tracker.total_counts]
    first = [s % 8192 for s in start]
    assert [t - f for t, f in zip(total, first, strict=True)] == [a - b for a, b in zip(true, start, strict=True)]
    assert ours == [a - b for a, b in zip(true, start, strict=True)]
    assert max(abs(a - b) for a, b in zip(true, start, strict=True)) > 10 * 8192  # it did wrap, many times


def test_sim_wheel_encoders_through_the_codec():
    """odd_gym.sensors.WheelEncoders (the simulated C620 measurement) survives encode_feedback/decode_feedback."""
    sensors = pytest.importorskip("odd_gym.sensors")
    enc_cls = getattr(sensors, "WheelEncoders", None)
    if enc_cls is None:
        pytest.skip("odd_gym.sensors has no WheelEncoders yet")
    counts, rpm = enc_cls().measure([0.0, 1.0, -7.3, 123.4], [0.0, 10.0, -25.0, 55.0])
    for c, r in zip(counts, rpm, strict=True):
        fb = P.decode_feedback(P.encode_feedback(int(c), int(r), 0.0, 30))
        assert (fb.angle_counts, fb.speed_rpm) == (int(c), int(r))


def test_current_counts_agree_with_odd_gym_actuators():
    """The hot-path encoder and odd_gym.actuators.amps_to_counts (numpy, used by the motor model) round alike."""
    amps_to_counts = getattr(actuators, "amps_to_counts", None)
    if amps_to_counts is None:
        pytest.skip("odd_gym.actuators has no amps_to_counts")
    rng = random.Random(7)
    vals = [rng.uniform(-25, 25) for _ in range(2000)] + [k * LSB_A / 2 for k in range(-40, 41)] + [20.0, -20.0]
    for i in range(0, len(vals) - 3, 4):
        four = vals[i : i + 4]
        payload = P.encode_currents(four)
        counts = [int.from_bytes(payload[j : j + 2], "big", signed=True) for j in (0, 2, 4, 6)]
        assert counts == [int(amps_to_counts(a)) for a in four], four


def test_counter_steps_detect_frozen_and_lost_frames():
    assert P.counter_steps(255, 0) == 1
    assert P.counter_steps(10, 10) == 0  # frozen source
    assert P.counter_steps(10, 13) == 3  # two frames lost
    assert P.counter_steps(15, 0, modulus=16) == 1
    assert P.decode_imu_rates(P.encode_imu_rates(0, 0, 0, 256 + 7)).counter == 7
    assert P.decode_command_input(P.encode_command_input(0, 0, 0, 0, False, True, 16)).counter == 0


# ---------------------------------------------------------------------------------------------
# Round trip over python-can's virtual interface
# ---------------------------------------------------------------------------------------------
def test_round_trip_over_virtual_bus():
    can = pytest.importorskip("can")
    channel = f"odd-test-{uuid.uuid4().hex}"
    nuc = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    robot = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        # NUC -> ESCs: the current command.
        nuc.send(can.Message(arbitration_id=P.C620_COMMAND_ID, data=P.encode_currents((1.0, -2.0, 3.0, 25.0)),
                             is_extended_id=False))
        msg = robot.recv(timeout=1.0)
        assert msg is not None and msg.arbitration_id == 0x200
        assert P.decode_message(msg) == pytest.approx((1.0, -2.0, 3.0, 20.0), abs=LSB_A)

        # simulated robot -> NUC: feedback, IMU, draw-wire, heartbeat, plus foreign traffic.
        sent = [
            (0x201, P.encode_feedback(8191, 321, -1.5, 40), False),
            (0x204, P.encode_feedback(5, -321, 1.5, 41), False),
            (P.IMU_RATES_ID, P.encode_imu_rates(0.1, -0.2, 3.0, 9), False),
            (P.IMU_ATTITUDE_ID, P.encode_imu_attitude(0.05, -0.01, 3.1, 9), False),
            (P.DRAW_WIRE_ID, P.encode_draw_wire(0.32, 77), False),
            (P.HEARTBEAT_ID, P.encode_heartbeat(P.STATUS_IMU_OK, 3), False),
            (0x123, bytes(8), False),  # not ours
            (0x201, P.encode_feedback(1, 2, 0.0, 3), True),  # extended id 0x201: not a C620 frame
        ]
        for fid, data, ext in sent:
            robot.send(can.Message(arbitration_id=fid, data=data, is_extended_id=ext))
        got = []
        for _ in sent:
            m = nuc.recv(timeout=1.0)
            assert m is not None
            got.append((m.arbitration_id, P.decode_message(m)))
        assert got[0] == (0x201, P.Feedback(8191, 321, pytest.approx(-1.5, abs=LSB_A), 40))
        assert got[1][1].speed_rpm == -321
        assert got[2][1] == pytest.approx(P.ImuRates(0.1, -0.2, 3.0, 9))
        assert got[3][1].yaw == pytest.approx(3.1)
        assert got[4][1].d == pytest.approx(0.32) and got[4][1].counter == 77
        assert got[5][1].imu_ok and not got[5][1].estop
        assert got[6][1] is None and got[7][1] is None
        assert nuc.recv(timeout=0.05) is None  # nothing extra, own messages not echoed
    finally:
        nuc.shutdown()
        robot.shutdown()


# ---------------------------------------------------------------------------------------------
# Bus-load budget
# ---------------------------------------------------------------------------------------------
def test_frame_bits():
    # 8 data bytes, standard id: 1 SOF + 11 id + 3 control bits + 4 DLC + 64 data + 15 CRC + 1 + 2 ACK + 7 EOF
    # + 3 IFS = 111 bits; worst-case stuffing of the first 98 bits adds floor(97 / 4) = 24 -> 135.
    assert P.frame_bits(8, worst_case_stuffing=False) == 111
    assert P.frame_bits(8) == 135
    assert P.frame_bits(0, worst_case_stuffing=False) == 47
    assert P.frame_bits(0) == 55
    assert P.frame_bits(7) == 125
    assert P.frame_bits(3) == 85
    assert P.frame_bits(8, extended=True) == 160
    with pytest.raises(ProtocolError):
        P.frame_bits(9)


def test_bus_load_budget(db):
    # the fixed part: 4 feedback frames + 1 command frame per ms
    esc = sum(135 * 1000 for f in SPECS if f.frame_id in (0x200, 0x201, 0x202, 0x203, 0x204)) / P.BITRATE
    assert esc == pytest.approx(0.675)
    # recompute the whole budget from the DBC's lengths and cycle times, independently of FRAME_SPEC
    from_dbc = sum(P.frame_bits(m.length) * 1000 / m.cycle_time for m in db.messages if m.cycle_time) / 1e6
    assert P.bus_load() == pytest.approx(from_dbc)
    assert P.bus_load() < 0.80
    assert P.bus_load(worst_case_stuffing=False) < P.bus_load()
    # every 1 ms slot fits: the ESC traffic plus at most one STM32 frame
    assert P.peak_window_load() == pytest.approx((5 * 135 + 135) / 1000)
    assert P.peak_window_load() < 1.0


def test_slot_schedule_matters():
    """Sending all STM32 frames in the same millisecond would overflow that millisecond."""
    burst = [dataclasses.replace(f, slot_ms=0) for f in SPECS]
    assert P.peak_window_load(burst) > 1.0
    assert P.bus_load(burst) == pytest.approx(P.bus_load())


def test_stm32_frames_never_share_a_slot():
    hyper = math.lcm(*(f.period_ms for f in STM32_SPECS))
    used: dict[int, str] = {}
    for f in STM32_SPECS:
        for t in range(f.slot_ms, hyper, f.period_ms):
            assert t not in used, (f.name, used.get(t), t)
            used[t] = f.name


# ---------------------------------------------------------------------------------------------
# Runtime constraints
# ---------------------------------------------------------------------------------------------
def test_protocol_imports_no_heavy_or_tool_modules():
    code = (
        "import sys, deploy.protocol; "
        "bad = [m for m in ('mujoco', 'torch', 'cantools', 'can') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_hot_path_cost():
    us = P._benchmark(n=20_000)
    for name, t in us.items():
        assert t < 10.0, (name, t)
