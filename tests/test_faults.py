"""The runtime against the simulated robot under injected faults (deterministic virtual time, python-can virtual bus).

Three reactions by consequence (docs/deploy.md): tolerated faults leave the robot balancing with no state change;
fallback faults switch to the fallback balancer (DEGRADED), ramp the command to zero and keep the robot up;
zero-current faults latch FAULT and every 0x200 the robot receives from the cycle of detection on is zero.
The time bounds are written here from the spec (gap budget 50 ms = 0.223 s x ln 1.25, docs/deploy.md), not read
from the code under test.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

from deploy.faults import FaultSpec, FaultyBus
from deploy.runtime import RuntimeConfig, VirtualClock
from simrobot import fault_suite as fs
from simrobot.harness import run_virtual
from simrobot.robot import constant_command

pytest.importorskip("mujoco")

SECONDS = 2.5
ONSET = 1.2
T = ONSET
MS = 1e-3
CFG = RuntimeConfig(console=False)


def _sampled(cases, keep):
    """``cases`` for ``parametrize``: those in ``keep`` run in the default suite, the others under the integration
    marker (``./odd integration``, CI): each case is a 2.5 s simulated run, ~1.3 s of wall clock."""
    missing = set(keep) - set(cases)
    assert not missing, missing
    return [c if c in keep else pytest.param(c, marks=pytest.mark.integration) for c in cases]


def _run(inject=None, **kw):
    return run_virtual(SECONDS, inject=inject, seed=1, config=kw.pop("config", CFG), **kw)


def _pitch(robot):
    return np.abs(np.asarray(robot.truth["pitch"]))


TOLERATED = [
    "drop=0.05", "jitter=0.002", "delay=0.001", "dup=0.05", "reorder=0.05", "unknown=0.05", "errframe=0.002",
    "badlen=0.002", "buserror=0.002", "txdrop=0.05", "drop=0.05,jitter=0.002",
    f"gap=esc2@{T}:0.03", f"gap=imu@{T}:0.04", f"burst={T}:0.04", f"gap=draw_wire@{T}:0.04", f"gap=cmd@{T}:0.08",
    f"hot=esc1@{T}:70",
]


@pytest.mark.parametrize("inject", _sampled(TOLERATED, ["drop=0.05,jitter=0.002", f"gap=imu@{T}:0.04"]))
def test_tolerated_faults_keep_balancing_with_no_state_change(inject):
    res, rt, robot, fb = _run(inject)
    assert res.fault == 0 and res.degraded == 0, (inject, res.fault_name, res.degraded_name, res.degraded_detail)
    assert res.state == "ARMED" and res.armed_at < 0.5
    pitch = _pitch(robot)
    assert pitch.size > 300 and pitch.max() < 0.05


def test_a_gap_is_logged_when_it_starts_and_ends_and_the_wheel_current_is_held():
    seen = {}

    def hook(rt, robot, t):
        if ONSET + 0.010 <= t <= ONSET + 0.025:  # ESC 2 silent: its current is the one sent before the gap
            seen.setdefault("held", []).append(rt.i_cmd[1])

    res, rt, robot, fb = _run(f"gap=esc2@{T}:0.03", on_cycle=hook)
    kinds = [(e.kind, e.name) for e in rt.supervisor.log]
    assert ("GAP", "esc2") in kinds and ("GAP_END", "esc2") in kinds
    assert len(set(seen["held"])) == 1 and rt.counters["wheel_holds"] > 10
    assert res.gaps == {"esc2": 1}


# fault -> (reason, latest reaction after onset in s)
FALLBACK = {
    f"silence=draw_wire@{T}": ("stale_draw_wire", 0.050 + 2 * MS),
    f"freeze=draw_wire@{T}": ("stale_draw_wire", 0.050 + 2 * MS),
    f"silence=cmd@{T}": ("stale_cmd_input", 0.100 + 2 * MS),
    f"silence=heartbeat@{T}": ("stale_heartbeat", 0.200 + 2 * MS),
    f"delay=0.004@{T}": ("oscillation", 0.5),
    f"hot=esc1@{T}:85": ("esc_hot", 2 * MS),
}


@pytest.mark.parametrize("inject", _sampled(list(FALLBACK), [f"silence=cmd@{T}"]))
def test_fallback_faults_switch_to_the_fallback_and_keep_the_robot_up(inject):
    name, bound = FALLBACK[inject]
    res, rt, robot, fb = _run(inject, script=constant_command((0.3, 0.0, 0.0, 0.0)))
    assert res.fault == 0 and res.degraded_name == name, (res.fault_name, res.degraded_name, res.degraded_detail)
    assert ONSET <= res.degraded_time <= ONSET + bound, res.degraded_time
    assert rt.using_fallback and res.state == "DEGRADED"
    pitch = _pitch(robot)
    assert pitch.max() < 0.1 and pitch[-20:].max() < 0.05
    # the command ramps from 0.3 m/s to zero over 1 s after the switch (the run ends before it reaches zero
    # for the slow detections): never above its value at the switch, strictly decreasing
    k = 1.0 - (SECONDS - res.degraded_time) / 1.0
    assert rt.command_used[0] == pytest.approx(0.3 * max(k, 0.0), abs=0.01)


@pytest.mark.integration
def test_the_delay_oscillation_stops_in_the_fallback():
    """``--inject delay=0.004``: the nominal speed loop oscillates at the current limit (some wheel >= 10 A in 44 % of
    the cycles between the onset and the switch on ODD-v1's contact settings, 54 % on ODD-v0's: the oscillation
    builds up 39 ms slower with the noslip pass); the fallback's 6 Hz speed loop does not."""
    cur = []

    def hook(rt, robot, t):
        cur.append(list(rt.i_cmd))

    res, rt, robot, fb = run_virtual(3.5, inject=f"delay=0.004@{T}", seed=1, config=CFG, on_cycle=hook)
    c = np.abs(np.asarray(cur))
    k = int(res.degraded_time * 1000)
    before = c[int(ONSET * 1000) + 50: k]
    assert res.degraded_name == "oscillation" and (before.max(axis=1) >= 10).mean() > 0.4
    tail = c[-1000:]
    assert np.sqrt((tail ** 2).mean()) < 2.0 and tail.max() < 5.0
    assert res.fault == 0 and _pitch(robot)[-20:].max() < 0.05


# fault -> (fault name, latest detection after onset in s)
STOPS = {
    f"silence=esc2@{T}": ("stale_esc2", 0.050 + 2 * MS),
    f"burst={T}:0.2": (None, 0.050 + 2 * MS),
    f"silence=imu@{T}": ("stale_imu_rates", 0.050 + 5 * MS + 2 * MS),
    f"freeze=imu@{T}": ("stale_imu_rates", 0.050 + 5 * MS + 2 * MS),
    f"freeze=esc3@{T}": ("frozen_esc", 0.025 + 2 * MS),
    f"hot=esc1@{T}:105": ("over_temperature", 2 * MS),
    f"current=esc2@{T}:10": ("current_mismatch", 0.025 + 3 * MS),
    f"errframe=0.5@{T}": ("bus_errors", 0.1),
    f"badlen=0.5@{T}": ("malformed_frames", 0.1),
}


def _zero_from(robot, t_fault):
    """(time of the first zero frame the robot received at or after ``t_fault``, all frames after it zero)."""
    rx = [(ts, c) for ts, c in robot.rx_commands if ts >= t_fault - 1e-9]
    first = next(j for j, (_, c) in enumerate(rx) if all(i == 0.0 for i in c))
    return rx[first][0], all(all(i == 0.0 for i in c) for _, c in rx[first:]), len(rx) - first


@pytest.mark.parametrize("inject", _sampled(list(STOPS), [f"freeze=imu@{T}", f"current=esc2@{T}:10"]))
def test_zero_current_faults_stop_within_one_cycle_of_detection(inject):
    name, bound = STOPS[inject]
    res, rt, robot, fb = _run(inject)
    if name is None:
        assert res.fault_name.startswith("stale_"), res.fault_name
    else:
        assert res.fault_name == name, (res.fault_name, res.fault_detail)
    assert res.armed_at < ONSET and ONSET <= res.fault_time <= ONSET + bound, res.fault_time
    t0, only_zeros, n = _zero_from(robot, res.fault_time)
    assert t0 - res.fault_time <= 1 * MS + 1e-9 and only_zeros and n >= 5
    assert rt.supervisor.state == 3  # latched to the end of the run


@pytest.mark.parametrize("inject", _sampled([f"txerror=0.9@{T}", f"busoff={T}"], [f"busoff={T}"]))
def test_failed_sends_trip_and_try_the_zero_burst_in_the_same_cycle(inject):
    sent_at = []

    def hook(rt, robot, t):
        if rt.counters["safe_stop_bursts"] and not sent_at:
            sent_at.append(t)

    res, rt, robot, fb = _run(inject, on_cycle=hook)
    assert res.fault_name == "send_failed" and ONSET < res.fault_time <= ONSET + 0.01
    assert sent_at == [res.fault_time]
    assert rt.counters["send_errors"] >= 3


def test_overrun_trip_sends_the_burst():
    """A fault latched outside the supervisor's update (here: a failed send after a late cycle) still gets the
    documented burst of zero frames, in that cycle."""
    res, rt, robot, fb = _run(f"txerror=1.0@{T}", clock=fs.StallClock(T, 0.08))
    assert res.fault_name == "send_failed" and rt.counters["safe_stop_bursts"] == 1


@pytest.mark.integration
def test_policy_faults_hand_over_to_the_fallback():
    for kind in fs.FaultyPolicy.KINDS:
        clock = VirtualClock()
        res, rt, robot, fb = run_virtual(
            ONSET + 0.6, seed=1, config=CFG, clock=clock,
            wrap_policy=lambda pol, k=kind, c=clock: fs.FaultyPolicy(pol, k, ONSET, c.now))
        assert res.fault == 0, (kind, res.fault_name)
        want = {"raises": "policy_error", "slow_once": "policy_overtime", "slow": "policy_overtime"}
        assert res.degraded_name == want.get(kind, "policy_output"), (kind, res.degraded_name)
        bound = {"slow": 0.02, "slow_once": 0.04}.get(kind, 0.006)
        assert res.degraded_time - ONSET <= bound, (kind, res.degraded_time)
        assert _pitch(robot)[-20:].max() < 0.05, kind


@pytest.mark.integration
def test_loop_timing_stall_and_lateness():
    res, rt, robot, fb = _run(clock=fs.StallClock(T, 0.03))
    assert res.degraded == 0 and res.fault == 0 and res.late_max_ms == pytest.approx(30, abs=1.5)
    res, rt, robot, fb = _run(clock=fs.StallClock(T, 0.08))
    assert res.degraded_name == "loop_stall" and res.fault == 0
    res, rt, robot, fb = run_virtual(3.0, seed=1, config=CFG, clock=fs.LateClock(T, 0.003))
    assert res.degraded_name == "timing" and res.fault == 0 and _pitch(robot)[-20:].max() < 0.05


def test_fault_spec_parsing():
    s = FaultSpec.parse("drop=0.05,jitter=0.002,silence=esc2@1.5,freeze=imu@2,burst=1:0.1,delay=0.004@0.5,"
                        "gap=esc1@1:0.02,busoff=3,hot=esc@1:90,current=esc2@1:5")
    assert s.probs["drop"] == 0.05 and s.times["jitter"] == 0.002 and s.onsets["delay"] == 0.5
    assert s.onset() == 0.5 and s.busoff == 3.0 and len(s.gaps) == len(s.hot) == len(s.current) == 1
    for bad in ("drop=2", "nosuch=1", "silence=foo@1", "drop", "delay=nan", "burst=1:inf", "hot=imu@1:90",
                "gap=esc1@1", "drop=0.1@-1"):
        with pytest.raises(ValueError):
            FaultSpec.parse(bad)


def test_faulty_bus_drops_and_delays_deterministically():
    clock = VirtualClock()
    a = can.Bus(interface="virtual", channel="fb-test", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="fb-test", receive_own_messages=False)
    try:
        fb = FaultyBus(b, "delay=0.003", clock)
        a.send(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False))
        assert fb.recv(0) is None
        clock.t = 0.003
        assert fb.recv(0).arbitration_id == 0x201
        fb2 = FaultyBus(b, "drop=1.0", clock)
        a.send(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False))
        assert fb2.recv(0) is None and fb2.stats["dropped"] == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_corrupted_payloads_are_absorbed_or_stop_safely():
    """A bit flip the CAN CRC did not catch (a faulty sender): plausible values are absorbed, implausible ones
    trip a limit or switch to the fallback; never a current above the limit."""
    res, rt, robot, fb = _run("corrupt=0.002")
    assert fb.stats["corrupted"] > 0
    lim = rt.supervisor.limits.current_limit
    assert all(abs(i) <= lim for _, c in robot.rx_commands for i in c)
    if res.fault:
        assert all(c == (0.0, 0.0, 0.0, 0.0) for ts, c in robot.rx_commands if ts > res.fault_time + 1e-9)
    else:
        assert _pitch(robot)[-20:].max() < 0.05


@pytest.mark.slow
def test_fault_suite_meets_its_targets():
    """Every case of ``python -m simrobot.fault_suite``: the reaction expected, no frame over the limit, tolerated
    and fallback cases upright, zero-current cases at zero within one cycle."""
    rows = [fs.run_case(c) for c in fs.CASES]
    bad = [(r.case.name, r.reaction, r.reason) for r in rows if not r.ok]
    assert not bad
