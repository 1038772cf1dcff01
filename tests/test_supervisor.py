"""Safety supervisor: arming sequence, limits, watchdogs, latched faults, and the current bound (hypothesis)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deploy import protocol as P
from deploy.runtime import Runtime, RuntimeConfig, VirtualClock
from deploy.state import RobotState
from deploy.supervisor import (
    ARMED,
    ARMING,
    DEGRADED,
    DEGRADES,
    DISARMED,
    FAULT,
    FAULTS,
    CycleReport,
    Limits,
    Supervisor,
    round_toward_zero,
)
from odd_gym import layout
from odd_gym.params import RobotParams

PARAMS = RobotParams.default()


def frames(k: int, pitch=0.0, rpm=0, d=0.32, enable=True, status=None, cmd=(0.0, 0.0, 0.0, 0.0), temp=30,
           current=None):
    """One millisecond's frames of a healthy robot at ms ``k`` (all sources, every ms: simple and fresh)."""
    st_bits = P.STATUS_IMU_OK | P.STATUS_DRAW_WIRE_OK | P.STATUS_REMOTE_OK if status is None else status
    cur = 0.1 * (k % 5) if current is None else current
    out = [(0x201 + i, P.encode_feedback((k * 7) % 8192, rpm, cur, temp)) for i in range(4)]
    out += [
        (P.IMU_RATES_ID, P.encode_imu_rates(0.0, 0.0, 0.0, k)),
        (P.IMU_ATTITUDE_ID, P.encode_imu_attitude(pitch, 0.0, 0.0, k)),
        (P.IMU_ACCEL_ID, P.encode_imu_accel(0.0, 0.0, 9.81, k)),
        (P.DRAW_WIRE_ID, P.encode_draw_wire(d, k)),
        (P.COMMAND_INPUT_ID, P.encode_command_input(*cmd, enable, True, k)),
        (P.HEARTBEAT_ID, P.encode_heartbeat(st_bits, k)),
    ]
    return out


def feed(state: RobotState, sup: Supervisor, k: int, **kw) -> int:
    t = k * 1e-3
    for fid, data in frames(k, **kw):
        state.ingest(fid, data, t)
    state.end_of_drain()
    return sup.update(state, t)


def armed_pair(limits=None):
    state, sup = RobotState(PARAMS), Supervisor(PARAMS, limits)
    k = 0
    for k in range(1, 10):
        feed(state, sup, k, enable=False)
    for k in range(10, 200):
        if feed(state, sup, k) == ARMED:
            break
    assert sup.state == ARMED
    return state, sup, k


def test_arming_needs_an_enable_toggle_and_the_hold_time():
    state, sup = RobotState(PARAMS), Supervisor(PARAMS)
    for k in range(1, 300):  # enable on from the start: never arms
        assert feed(state, sup, k) == DISARMED
    for k in range(300, 310):
        feed(state, sup, k, enable=False)
    assert feed(state, sup, 310) == ARMING
    hold = int(sup.limits.arm_hold_s * 1000)
    for k in range(311, 310 + hold):
        assert feed(state, sup, k) == ARMING
    assert feed(state, sup, 310 + hold) == ARMED


def test_arming_refused_when_tilted_or_stale():
    state, sup = RobotState(PARAMS), Supervisor(PARAMS)
    for k in range(1, 10):
        feed(state, sup, k, enable=False, pitch=0.3)
    assert feed(state, sup, 10, pitch=0.3) == DISARMED
    assert any("refused" in e for _, e in sup.events)


@pytest.mark.parametrize("kw,name", [
    ({"pitch": 0.6}, "tilt"), ({"pitch": -0.6}, "tilt"), ({"rpm": 20000}, "wheel_speed"),
    ({"status": P.STATUS_ESTOP | P.STATUS_IMU_OK | P.STATUS_DRAW_WIRE_OK}, "estop"),
    ({"status": P.STATUS_DRAW_WIRE_OK}, "imu_not_ok"), ({"enable": False}, "disabled"),
    ({"temp": 100}, "over_temperature"),
])
def test_limits_trip_and_latch(kw, name):
    state, sup, k = armed_pair()
    assert feed(state, sup, k + 1, **kw) == FAULT
    assert sup.fault == FAULTS[name] and sup.just_tripped
    for j in range(k + 2, k + 50):  # healthy again: still latched
        assert feed(state, sup, j) == FAULT
    assert sup.clamp([5.0, 5.0, 5.0, 5.0], 1.0) == [0.0] * 4
    assert sup.rearm(1.0) and sup.state == DISARMED and sup.fault == 0


@pytest.mark.parametrize("kw,name", [
    ({"d": 0.199}, "spacing"), ({"status": P.STATUS_IMU_OK}, "draw_wire_not_ok"), ({"temp": 80}, "esc_hot"),
])
def test_fallback_conditions_degrade_and_latch_without_cutting_current(kw, name):
    state, sup, k = armed_pair()
    assert feed(state, sup, k + 1, **kw) == DEGRADED
    assert sup.degraded == DEGRADES[name] and sup.fault == 0 and sup.just_degraded
    for j in range(k + 2, k + 50):  # healthy again: still degraded, currents still flow
        assert feed(state, sup, j) == DEGRADED
    assert sup.clamp([5.0, 5.0, 5.0, 5.0], 1.0) == [round_toward_zero(5.0)] * 4
    assert feed(state, sup, k + 50, pitch=0.6) == FAULT  # a zero-current fault still trips from DEGRADED
    assert sup.fault == FAULTS["tilt"]


def _silence(state, sup, k, fid, n):
    """Feed ``n`` ms of healthy frames except ``fid``; return the time of the trip / degrade or None."""
    for j in range(k + 1, k + n):
        t = j * 1e-3
        for f, data in frames(j):
            if f != fid:
                state.ingest(f, data, t)
        if sup.update(state, t) != ARMED:
            return t
    return None


def test_a_silent_esc_is_tolerated_for_the_gap_budget_then_trips():
    """Gap budget: tau ln 1.25 = 0.223 s x 0.223 = 50 ms (docs/deploy.md); a gap starts after 5 ms."""
    state, sup, k = armed_pair()
    t = _silence(state, sup, k, 0x203, 200)
    assert sup.fault == FAULTS["stale_esc3"]
    assert 0.050 - 1e-9 <= t - k * 1e-3 <= 0.050 + 1e-3 + 1e-9
    gaps = [e for e in sup.log if e.kind == "GAP"]
    assert gaps and gaps[0].name == "esc3" and gaps[0].t - k * 1e-3 <= 0.006 + 1e-9


@pytest.mark.parametrize("fid,name,bound", [(P.DRAW_WIRE_ID, "stale_draw_wire", 0.050),
                                            (P.COMMAND_INPUT_ID, "stale_cmd_input", 0.100),
                                            (P.HEARTBEAT_ID, "stale_heartbeat", 0.200)])
def test_a_lost_auxiliary_source_degrades_after_its_bound(fid, name, bound):
    state, sup, k = armed_pair()
    t = _silence(state, sup, k, fid, 400)
    assert sup.state == DEGRADED and sup.degraded == DEGRADES[name] and sup.fault == 0
    assert bound - 1e-9 <= t - k * 1e-3 <= bound + 1e-3 + 1e-9


def test_late_cycles_tolerated_up_to_the_gap_budget_and_on_average():
    state, sup, k = armed_pair()
    sup.note_late(0.049, 1.0)
    assert sup.state == ARMED
    sup.note_late(0.051, 1.001)
    assert sup.state == DEGRADED and sup.degraded == DEGRADES["loop_stall"]
    state, sup, k = armed_pair()
    for j in range(2000):  # 0.8 ms late on average: tolerated
        sup.note_late(0.0008, 1.0 + j * 1e-3)
    assert sup.state == ARMED
    for j in range(2000):  # 1.2 ms: lasting degraded timing
        sup.note_late(0.0012, 3.0 + j * 1e-3)
    assert sup.state == DEGRADED and sup.degraded == DEGRADES["timing"]


def test_policy_cpu_budget():
    state, sup, k = armed_pair()
    sup.note_policy_time(0.9e-3, 1.0)
    sup.note_policy_time(1.1e-3, 1.0)
    sup.note_policy_time(1.1e-3, 1.5)
    assert sup.state == ARMED
    sup.note_policy_time(1.1e-3, 2.6)  # the first two left the 1 s window
    sup.note_policy_time(1.1e-3, 2.7)
    assert sup.state == ARMED
    sup.note_policy_time(1.1e-3, 2.8)
    assert sup.state == DEGRADED and sup.degraded == DEGRADES["policy_overtime"]
    state, sup, k = armed_pair()
    sup.note_policy_time(3e-3, 1.0)  # one slow call: a late cycle, tolerated
    assert sup.state == ARMED
    sup.note_policy_time(0.026, 1.0)  # one call blocking the loop for half the gap budget
    assert sup.state == DEGRADED


def _actuate(sup, state, k0, n, current, rpm=0, fb=None):
    """``n`` ms of healthy frames reporting torque current ``fb`` (default: ``current``) and rotor speed ``rpm``;
    the supervisor's actuation check sees ``current`` (callable of j or a number) sent on all four wheels."""
    for j in range(k0, k0 + n):
        t = j * 1e-3
        i = current(j) if callable(current) else current
        f = i if fb is None else fb
        for fid, data in frames(j, rpm=rpm, current=f):
            state.ingest(fid, data, t)
        state.end_of_drain()
        if sup.update(state, t) in (FAULT,):
            return t
        sup.check_actuation([i] * 4, state, t)
        if sup.state == FAULT:
            return t
    return None


def test_an_oscillating_current_degrades_then_trips_if_it_lasts():
    state, sup, k = armed_pair()
    square = lambda j: 18.0 if (j // 10) % 2 else -18.0  # noqa: E731 - 50 Hz at +-18 A
    _actuate(sup, state, k + 1, 300, square, rpm=300)
    assert sup.state == DEGRADED and sup.degraded == DEGRADES["oscillation"]
    t0 = sup.degraded_time
    t = _actuate(sup, state, int(t0 * 1000) + 1, 1500, square, rpm=300)
    assert sup.fault == FAULTS["oscillation"] and t - t0 >= 1.0 - 1e-9


def test_a_decaying_oscillation_in_the_fallback_does_not_trip():
    state, sup, k = armed_pair()
    _actuate(sup, state, k + 1, 300, lambda j: 18.0 if (j // 10) % 2 else -18.0, rpm=300)
    assert sup.state == DEGRADED
    j0 = int(sup.degraded_time * 1000) + 1
    _actuate(sup, state, j0, 1500, lambda j: (18.0 if (j // 10) % 2 else -18.0) * (j < j0 + 600), rpm=300)
    assert sup.state == DEGRADED and sup.fault == 0


def test_a_push_saturating_one_way_is_not_an_oscillation():
    state, sup, k = armed_pair()
    _actuate(sup, state, k + 1, 300, lambda j: 20.0 if j < k + 150 else -20.0 if j < k + 250 else 0.0, rpm=300)
    assert sup.state == ARMED


def test_a_stalled_wheel_trips():
    state, sup, k = armed_pair()
    t = _actuate(sup, state, k + 1, 1000, 15.0, rpm=0)
    assert sup.fault == FAULTS["stall"] and 0.5 - 1e-9 <= t - (k + 1) * 1e-3 <= 0.5 + 2e-3


def test_current_feedback_contradicting_the_commands_trips():
    state, sup, k = armed_pair()
    t = _actuate(sup, state, k + 1, 200, 2.0, rpm=300, fb=-8.0)
    assert sup.fault == FAULTS["current_mismatch"] and t - (k + 1) * 1e-3 <= 0.025 + 3e-3
    state, sup, k = armed_pair()  # the feedback the C620 model predicts: no trip
    assert _actuate(sup, state, k + 1, 200, 2.0, rpm=300) is None and sup.state == ARMED


def test_clamp_bounds_and_nan():
    sup = Supervisor(PARAMS, Limits(current_limit=7.0))
    sup.state = ARMED
    out = sup.clamp([100.0, -100.0, 3.0, -3.0], 0.0)
    assert out == [5734 * 20 / 16384, -5734 * 20 / 16384, 2457 * 20 / 16384, -2457 * 20 / 16384]
    assert sup.clamp([math.nan, 0.0, 0.0, 0.0], 0.0) == [0.0] * 4 and sup.state == FAULT
    with pytest.raises(ValueError):
        Limits(current_limit=25.0)


@pytest.mark.parametrize("limit", [3.0, 7.0, 0.5, 20.0, 19.9999, 1e-3])
def test_frames_never_decode_above_the_limit(limit):
    """3 A is 2457.6 counts: rounding to nearest would send 2458 = 3.000488 A; toward zero sends 2457 = 2.99927 A."""
    sup = Supervisor(PARAMS, Limits(current_limit=limit))
    sup.state = ARMED
    for v in (limit, -limit, 1e9, -1e9, limit * 0.999999, np.nextafter(limit, 0)):
        cur = P.decode_currents(P.encode_currents(sup.clamp([v] * 4, 0.0)))
        assert all(abs(i) <= limit for i in cur), (v, cur)
    if limit == 3.0:
        assert P.decode_currents(P.encode_currents(sup.clamp([3.0] * 4, 0.0)))[0] == pytest.approx(2.99927, abs=1e-5)


# ------------------------------------------------------------------------------------------------
# Property: whatever arrives on the bus and whatever the policy returns, no 0x200 payload exceeds the limit.
# ------------------------------------------------------------------------------------------------
class _Msg:
    def __init__(self, fid, data, err=False):
        self.arbitration_id, self.data = fid, data
        self.is_extended_id = self.is_remote_frame = False
        self.is_error_frame = err


class FakeBus:
    def __init__(self):
        self.rx: list = []
        self.sent: list[bytes] = []

    def recv(self, timeout=None):
        return self.rx.pop(0) if self.rx else None

    def send(self, msg, timeout=None):
        assert msg.arbitration_id == P.C620_COMMAND_ID
        self.sent.append(bytes(msg.data))

    def shutdown(self):
        pass


class ScriptedPolicy:
    action_mode = "speed"
    obs_version = layout.OBS_VERSION
    dt = 0.005

    def __init__(self, outputs):
        self.outputs = list(outputs)
        self.k = 0

    def reset(self):
        pass

    def act(self, obs):
        out = self.outputs[self.k % len(self.outputs)]
        self.k += 1
        return np.array(out, dtype=float)


class SaneAtStartup(ScriptedPolicy):
    """Answers the runtime's start-up check (one call before the first reset) with zeros, then its outputs."""

    started = False

    def reset(self):
        self.started = True

    def act(self, obs):
        return super().act(obs) if self.started else np.zeros(4)


wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6), st.just(0.0))
action = st.lists(wild, min_size=4, max_size=4)
junk = st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=9))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(outputs=st.lists(action, min_size=1, max_size=5), limit=st.floats(0.5, 20.0),
       mode=st.sampled_from(["speed", "current"]), pitch=st.floats(-0.09, 0.09), rpm=st.integers(-400, 400),
       noise=st.lists(junk, max_size=40), nan_at=st.integers(0, 400))
def test_no_current_beyond_the_limit_whatever_the_inputs(outputs, limit, mode, pitch, rpm, noise, nan_at):
    pol = SaneAtStartup(outputs)
    pol.action_mode = mode
    bus = FakeBus()
    clock = VirtualClock()
    cfg = RuntimeConfig(limits=Limits.for_params(PARAMS, current_limit=limit), action_mode=mode)
    rt = Runtime(bus, pol, PARAMS, cfg, clock=clock)
    noise = list(noise)
    for k in range(1, 400):
        t = k * 1e-3
        clock.t = t
        fr = frames(k, pitch=pitch, rpm=rpm, enable=k > 5)
        bus.rx = [_Msg(f, d) for f, d in fr]
        if noise and k % 7 == 0:
            f, d = noise.pop()
            bus.rx.append(_Msg(f, d, err=(f % 13 == 0)))
        if k == nan_at:  # corrupt the state itself
            rt.state.wheel_speed[1] = math.nan
        rt.step(t)
    rt.shutdown()
    assert bus.sent
    for data in bus.sent:
        cur = P.decode_currents(data)
        assert all(abs(i) <= limit for i in cur), (cur, limit)
    assert bus.sent[-1] == P.ZERO_CURRENTS


def test_sustained_saturation_degrades_then_trips():
    """A wheel at the current limit (turning, its feedback as expected: no stall, no mismatch) for 1 s: fallback
    (the command ramps to zero); for 3 s: zero current."""
    state, sup, k = armed_pair()
    t = _actuate(sup, state, k + 1, 1005, 20.0, rpm=3000)
    assert t is None and sup.state == DEGRADED and sup.degraded == DEGRADES["saturation"]
    assert 1.0 - 1e-9 <= sup.degraded_time - (k + 1) * 1e-3 <= 1.0 + 2e-3
    t = _actuate(sup, state, k + 1006, 2500, 20.0, rpm=3000)
    assert sup.fault == FAULTS["saturation"] and 3.0 - 1e-9 <= t - (k + 1) * 1e-3 <= 3.0 + 2e-3


def test_rearm_from_degraded_returns_to_armed_and_from_fault_to_disarmed():
    state, sup, k = armed_pair()
    assert feed(state, sup, k + 1, d=0.199) == DEGRADED
    assert sup.rearm(0.5) and sup.state == ARMED and sup.degraded == 0
    assert feed(state, sup, k + 2, pitch=0.7) == FAULT
    assert sup.rearm(0.6) and sup.state == DISARMED and sup.fault == 0
    assert not sup.rearm(0.7)
    kinds = [e.kind for e in sup.log]
    assert kinds.count("STATE") >= 4 and "DEGRADED" in kinds and "FAULT" in kinds


def test_an_enable_toggle_refused_for_a_moment_keeps_asking_for_the_grace_time():
    state, sup = RobotState(PARAMS), Supervisor(PARAMS)
    for k in range(1, 10):
        feed(state, sup, k, enable=False)
    assert feed(state, sup, 10, pitch=0.3) == DISARMED  # toggled while tilted: refused ...
    for k in range(11, 250):
        feed(state, sup, k, pitch=0.3 if k < 100 else 0.0)
    assert sup.state == ARMED  # ... armed once upright, within 0.5 s, without a second toggle
    state, sup = RobotState(PARAMS), Supervisor(PARAMS)
    for k in range(1, 10):
        feed(state, sup, k, enable=False)
    for k in range(10, 800):  # tilted for longer than the grace: never armed
        feed(state, sup, k, pitch=0.3 if k < 700 else 0.0)
    assert sup.state == DISARMED and any(e.name == "arming given up" for e in sup.log)


# ---------------------------------------------------------------------------------------------
# One decision per cycle: judge (inputs) -> judge_output (the controllers' report) -> record_sends
# ---------------------------------------------------------------------------------------------
def _judge(state, sup, k, **kw):
    t = k * 1e-3
    for fid, data in frames(k, **kw):
        state.ingest(fid, data, t)
    state.end_of_drain()
    return sup.judge(state, t)


def test_the_decision_names_the_controller_and_the_limit():
    state, sup = RobotState(PARAMS), Supervisor(PARAMS)
    d = _judge(state, sup, 1, enable=False)
    assert d.state == DISARMED and d.controller is None and d.current_limit == 0.0 and d.reason == ""
    k = 10
    while _judge(state, sup, k).state != ARMED:
        k += 1
    d = sup.judge(state, k * 1e-3)  # the same inputs once more: still armed
    assert d.controller == "policy" and d.current_limit == sup.limits.current_limit
    d = sup.judge_output([100.0, -100.0, 3.0, -3.0], CycleReport(), state, k * 1e-3)
    lim = sup.limits.current_limit
    assert d.currents == [round_toward_zero(lim), -round_toward_zero(lim), round_toward_zero(3.0),
                          -round_toward_zero(3.0)] and not d.safe_stop
    # a policy that raises: DEGRADED in the same cycle, the fallback in control, currents still flow
    k += 1
    d = _judge(state, sup, k)
    rep = CycleReport()
    rep.policy_error = "RuntimeError: boom"
    d = sup.judge_output([1.0] * 4, rep, state, k * 1e-3)
    assert d.state == DEGRADED and d.reason == "policy_error" and d.controller == "fallback"
    assert d.currents == [round_toward_zero(1.0)] * 4
    d = _judge(state, sup, k + 1)
    assert d.controller == "fallback" and d.state == DEGRADED
    # a non-finite current: FAULT, zeros and the safe-stop burst once
    d = sup.judge_output([math.nan] * 4, CycleReport(), state, (k + 1) * 1e-3)
    assert d.state == FAULT and d.reason == "non_finite" and d.currents == [0.0] * 4 and d.safe_stop
    d = _judge(state, sup, k + 2)
    assert d.controller is None and d.current_limit == 0.0
    d = sup.judge_output([1.0] * 4, CycleReport(), state, (k + 2) * 1e-3)
    assert d.currents == [0.0] * 4 and not d.safe_stop  # one burst per latch


def test_the_policy_cpu_limit_is_what_note_policy_time_degrades_on():
    lim = Limits.for_params(PARAMS)
    state, sup, k = armed_pair()
    assert sup._policy_cpu_limit(1.0) == lim.policy_cpu_hard_s
    sup.note_policy_time(1.1e-3, 1.0)
    sup.note_policy_time(1.1e-3, 1.5)
    assert sup.state == ARMED
    assert sup._policy_cpu_limit(1.9) == lim.policy_cpu_budget_s  # a third call over budget within 1 s degrades
    assert sup._policy_cpu_limit(2.01) == lim.policy_cpu_hard_s  # the first left the window


def test_a_failed_send_one_too_many_is_announced_and_trips():
    state, sup, k = armed_pair()
    t = k * 1e-3
    for _ in range(sup.limits.max_send_failures - 1):
        sup.judge(state, t)
        d = sup.judge_output([0.0] * 4, CycleReport(), state, t)
        assert not d.stop_if_send_fails
        sup.record_sends([False], t)
    sup.judge(state, t)
    d = sup.judge_output([0.0] * 4, CycleReport(), state, t)
    assert d.stop_if_send_fails
    sup.record_sends([False] + [True] * sup.limits.safe_stop_frames, t)  # the runtime's burst at once
    assert sup.state == FAULT and sup.fault == FAULTS["send_failed"]
    sup.judge(state, t)
    d = sup.judge_output([0.0] * 4, CycleReport(), state, t)
    assert not d.safe_stop  # the burst went out already


def test_the_runtime_changes_the_supervisor_only_through_the_three_calls():
    """deploy/runtime.py never trips, degrades, clamps or notes anything on the supervisor itself."""
    src = Path(__file__).resolve().parents[1] / "deploy" / "runtime.py"
    allowed = {"judge", "judge_output", "record_sends", "warm_up", "request_arm", "limits", "log", "state", "fault",
               "fault_time", "fault_detail", "degraded", "degraded_time", "degraded_detail", "armed_at", "events",
               "gaps", "late_max", "_arm_request"}
    used = set()
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.Attribute) and isinstance(node.value, (ast.Name, ast.Attribute)):
            base = node.value.id if isinstance(node.value, ast.Name) else node.value.attr
            if base in ("sup", "supervisor"):
                used.add(node.attr)
    assert used <= allowed, sorted(used - allowed)
