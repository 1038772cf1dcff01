"""The robot runtime: import hygiene, clocks, policy refusal, observation equivalence, logging, safe stop, CLI."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import deploy.rt
from deploy import protocol as P
from deploy.calibration import Calibration, compute_calibration
from deploy.runtime import (
    HoldingSpeedLoop,
    RealClock,
    Runtime,
    RuntimeConfig,
    VirtualClock,
    check_policy,
    coerce_action,
    events_path,
    log_columns,
)
from deploy.state import RobotState
from deploy.supervisor import ARMED, FAULT
from odd_gym import layout
from odd_gym.actuators import rotor_rpm_to_wheel_speed
from odd_gym.errors import InvalidActionError, PolicyMismatchError
from odd_gym.params import RobotParams
from tests.test_supervisor import FakeBus, ScriptedPolicy, _Msg, frames

ROOT = Path(__file__).resolve().parents[1]
PARAMS = RobotParams.default()


def test_the_robot_side_loads_no_simulation_stack():
    """Every module of deploy/ and the CLI, with the shipped controllers made (the fallback's PID, the LQR), loads
    neither MuJoCo, numba, Gymnasium nor torch."""
    code = ("import deploy.runtime, deploy.supervisor, deploy.state, deploy.faults, deploy.calibration, policies; "
            "import deploy.budgets, deploy.rt, deploy.log_writer, deploy.cli, deploy.__main__; "
            "from deploy.runtime import RobotLike; from odd_gym.params import RobotParams; "
            "[policies.make(n, RobotLike(RobotParams.default(), 0.005)) for n in ('pid', 'lqr')]; "
            "import sys; bad = [m for m in ('mujoco', 'numba', 'gymnasium', 'torch') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_real_clock_never_returns_early_and_virtual_clock_advances_participants():
    c = RealClock()
    for _ in range(20):
        d = c.now() + 1e-3
        c.sleep_until(d)
        assert c.now() >= d
    seen = []

    class P_:
        def advance_to(self, t):
            seen.append(t)

    v = VirtualClock()
    v.attach(P_())
    v.sleep_until(0.002)
    assert v.now() == 0.002 and seen == [0.002]


def test_policy_mismatch_is_refused_with_a_clear_message():
    cfg = RuntimeConfig()
    good = ScriptedPolicy([[0.0] * 4])
    check_policy(good, cfg, PARAMS)
    for attr, val, words in [("obs_version", "odd-obs-v0", "observation version"), ("dt", 0.01, "policy dt"),
                             ("action_mode", "current", "action mode"), ("params_digest", "abc", "configuration")]:
        p = ScriptedPolicy([[0.0] * 4])
        setattr(p, attr, val)
        with pytest.raises(PolicyMismatchError, match=words):
            Runtime(FakeBus(), p, PARAMS, cfg, clock=VirtualClock())


def test_observation_matches_the_env_layout_from_frames():
    st = RobotState(PARAMS)
    t = 0.0
    for fid, data in frames(1, pitch=0.05, rpm=300, d=0.3, cmd=(0.2, -0.1, 0.5, 0.02)):
        st.ingest(fid, data, t)
    st.ingest(P.IMU_RATES_ID, P.encode_imu_rates(0.1, -0.2, 0.3, 2), t)
    st.ingest(P.DRAW_WIRE_ID, P.encode_draw_wire(0.301, 2), t)
    obs = st.observation([0.1, 0.2, 0.3, 0.4], t)
    o = layout.split_observation(obs)
    np.testing.assert_allclose(o["command"], [0.2, -0.1, 0.5, 0.02], atol=1e-6)
    np.testing.assert_allclose(o["tilt"], [0.05, 0.0], atol=1e-4)
    np.testing.assert_allclose(o["gyro"], [0.1, -0.2, 0.3], atol=1e-3)
    np.testing.assert_allclose(o["accel"], [0.0, 0.0, 9.81], atol=2e-3)
    np.testing.assert_allclose(o["wheel_speed"], [rotor_rpm_to_wheel_speed(300)] * 4, rtol=1e-6)
    np.testing.assert_allclose(o["spacing"], [0.301], atol=1e-5)
    assert o["spacing_rate"][0] > 0  # RateEstimator on the 1 mm step over 10 ms
    np.testing.assert_allclose(o["prev_action"], [0.1, 0.2, 0.3, 0.4], atol=1e-6)
    assert obs.shape == (layout.OBS_SIZE,) and obs.dtype == np.float32


def test_mirrored_esc_sign_from_calibration():
    st = RobotState(PARAMS, Calibration(esc_signs=(1, -1, 1, -1)))
    for fid, data in frames(1, rpm=100):
        st.ingest(fid, data, 0.0)
    w = st.wheel_speed
    assert w[0] == -w[1] and w[2] == -w[3] and w[0] > 0


def test_mirrored_esc_gets_the_opposite_current_on_the_bus():
    """A mirror-mounted motor (sign -1) must receive the negated current: otherwise its feedback (flipped)
    and its command (not flipped) would form a positive feedback loop."""
    bus = FakeBus()
    clock = VirtualClock()
    cfg = RuntimeConfig(action_mode="current")
    rt = Runtime(bus, CurrentPolicy([[0.25, 0.25, 0.25, 0.25]]), PARAMS, cfg, clock=clock,
                 calibration=Calibration(esc_signs=(1, -1, 1, -1)))
    sent = None
    for k in range(1, 400):
        clock.t = k * 1e-3
        bus.rx = [_Msg(f, d) for f, d in frames(k, enable=k > 5)]
        rt.step(clock.t)
        if rt.supervisor.state == ARMED and any(rt.i_cmd):
            sent = P.decode_currents(bus.sent[-1])
            break
    assert sent is not None, "never armed"
    assert rt.i_cmd[0] > 0 and rt.i_cmd[1] > 0  # the robot's convention: all four drive forward
    assert sent[0] > 0 and sent[1] < 0 and sent[2] > 0 and sent[3] < 0
    assert abs(sent[1]) == pytest.approx(abs(sent[0]), abs=0.01)


class CurrentPolicy(ScriptedPolicy):
    action_mode = "current"


def test_safe_stop_sends_several_zero_frames_then_zeros_until_rearm():
    bus = FakeBus()
    clock = VirtualClock()
    rt = Runtime(bus, CurrentPolicy([[0.1, 0.1, 0.1, 0.1]]), PARAMS, RuntimeConfig(action_mode="current"),
                 clock=clock)
    nonzero_before = 0
    trip_k = None
    for k in range(1, 600):
        t = k * 1e-3
        clock.t = t
        bus.rx = [_Msg(f, d) for f, d in frames(k, enable=k > 5, pitch=0.7 if k >= 400 else 0.0)]
        n0 = len(bus.sent)
        rt.step(t)
        if rt.supervisor.state != FAULT:
            nonzero_before += any(x != 0 for x in P.decode_currents(bus.sent[-1]))
        elif trip_k is None:
            trip_k = k
            assert len(bus.sent) - n0 == rt.supervisor.limits.safe_stop_frames
    assert nonzero_before > 100 and trip_k == 400
    tail = bus.sent[-(599 - 400 + 5):]
    assert all(d == P.ZERO_CURRENTS for d in tail)
    assert rt.supervisor.rearm(0.6)


class OddOutput(ScriptedPolicy):
    """Answers as ``inner`` (or zeros) for ``after`` calls, then with ``bad``."""

    def __init__(self, bad, after=100, inner=None):
        super().__init__([[0.0] * 4])
        self.bad, self.after, self.inner = bad, after, inner

    def reset(self):
        if self.inner is not None:
            self.inner.reset()

    def act(self, obs):
        self.k += 1
        if self.k > self.after:
            return self.bad
        return np.zeros(4) if self.inner is None else self.inner.act(obs)


BAD_OUTPUTS = {"str": "0.1,0.1,0.1,0.1", "dict": {"a": 1}, "object": object(), "complex": np.ones(4) * (0.1 + 1e-9j),
               "complex list": [0.1j] * 4, "None": None, "nan": np.full(4, np.nan), "shape": np.zeros(5),
               "strings in a list": ["0.1"] * 4, "bool": np.ones(4, bool), "scalar": 0.1}


@pytest.mark.parametrize("kind", list(BAD_OUTPUTS))
def test_odd_policy_outputs_are_refused(kind):
    with pytest.raises(InvalidActionError):
        coerce_action(BAD_OUTPUTS[kind])


def test_coerce_action_accepts_real_arrays_and_lists():
    assert coerce_action([0.5, -2, 0, 1]).tolist() == [0.5, -1.0, 0.0, 1.0]
    assert coerce_action(np.array([1, 0, 0, 0], np.int32)).dtype == np.float64
    assert coerce_action(np.float32([0.1, 0.2, 0.3, 0.4])).shape == (4,)


@pytest.mark.parametrize("kind", ["nan", "shape", *(pytest.param(k, marks=pytest.mark.integration)
                                                  for k in ("str", "dict", "object", "complex", "None"))])
def test_a_policy_turning_odd_while_armed_hands_over_to_the_fallback(kind):
    """No traceback out of Runtime.run, no truncated complex: DEGRADED, the fallback balances."""
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)

    res, rt, robot, _ = run_virtual(1.5, config=RuntimeConfig(console=False),
                                    wrap_policy=lambda p: OddOutput(BAD_OUTPUTS[kind], after=150, inner=p))
    assert res.fault == 0 and res.state == "DEGRADED" and res.degraded_name == "policy_output", res.degraded_detail
    assert rt.using_fallback and np.abs(robot.truth["pitch"]).max() < 0.05


@pytest.mark.parametrize("kind", ["str", "dict", "complex", "nan"])
def test_a_policy_answering_odd_from_the_start_is_refused_before_arming(kind):
    with pytest.raises(PolicyMismatchError, match="standing robot"):
        Runtime(FakeBus(), OddOutput(BAD_OUTPUTS[kind], after=0), PARAMS, RuntimeConfig(), clock=VirtualClock())


def test_the_fallback_is_pluggable_and_checked():
    rt = Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(fallback="pid"), clock=VirtualClock())
    assert type(rt.fallback).__name__ == "CascadePid"
    with pytest.raises(PolicyMismatchError, match="fallback balancer 'nosuch'"):
        Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(fallback="nosuch"), clock=VirtualClock())
    bad = OddOutput("x", after=0)
    with pytest.raises(PolicyMismatchError, match="fallback"):
        Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(), clock=VirtualClock(), fallback=bad)


def test_the_lqr_can_be_the_fallback():
    """``--fallback lqr``: the LQR (policies.make("lqr")) takes over from a failing policy and balances."""
    from simrobot import fault_suite as fs  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)

    clock = VirtualClock()
    res, rt, robot, _ = run_virtual(1.6, seed=1, config=RuntimeConfig(console=False, fallback="lqr"), clock=clock,
                                    wrap_policy=lambda p: fs.FaultyPolicy(p, "raises", 0.8, clock.now))
    assert type(rt.fallback).__name__ == "LqrPolicy" and res.degraded_name == "policy_error" and res.fault == 0
    assert np.abs(robot.truth["pitch"]).max() < 0.05


def test_run_refuses_a_non_finite_duration():
    rt = Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(), clock=VirtualClock())
    for bad in (math.nan, math.inf, -1.0):
        with pytest.raises(ValueError, match="seconds"):
            rt.run(seconds=bad)


def test_every_transition_is_a_log_row_and_a_console_line(tmp_path, capsys):
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)

    log = tmp_path / "ev.csv"
    res, rt, robot, _ = run_virtual(1.2, log_path=str(log), inject="silence=heartbeat@0.7",
                                    wrap_policy=lambda p: OddOutput("x", after=80, inner=p))
    out = capsys.readouterr().out
    with open(events_path(log)) as f:
        rows = list(csv.DictReader(f))
    kinds = [(r["kind"], r["name"]) for r in rows]
    assert ("STATE", "ARMED") in kinds and ("DEGRADED", "policy_output") in kinds
    assert ("INFO", "stale_heartbeat") in kinds  # a second reason while degraded is logged, not lost
    for r in rows:
        assert f"{r['kind']} {r['name']}" in out
    with open(log) as f:
        per_cycle = list(csv.DictReader(f))
    assert {float(r["state"]) for r in per_cycle} >= {2.0, 4.0} and any(float(r["controller"]) for r in per_cycle)


def test_virtual_sim_run_balances_and_logs_csv(tmp_path):
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)

    log = tmp_path / "run.csv"
    res, rt, robot, _ = run_virtual(2.0, log_path=str(log))
    assert res.fault == 0 and res.armed_at < 0.5 and res.cycles == 2000
    assert np.abs(robot.truth["pitch"]).max() < 0.05
    with open(log) as f:
        rows = list(csv.reader(f))
    assert rows[0] == log_columns()
    for col in ("t", "pitch", "fault", "i_cmd1", "i_cmd4", "late_us", "obs_tilt[0]", "obs_wheel_speed[3]"):
        assert col in rows[0]
    assert len(rows) == 2001
    i = rows[0].index("i_cmd1")
    assert any(abs(float(r[i])) > 0 for r in rows[1:])


def test_dry_run_never_sends():
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: the robot-side tests run without it)

    res, rt, robot, _ = run_virtual(0.5, config=RuntimeConfig(dry_run=True))
    assert robot.rx_commands == [] and rt.counters["sent"] == 0 and rt.counters["frames"] > 2000


@pytest.mark.integration  # a subprocess: the whole command line against the simulated robot
def test_cli_sim_virtual_exits_zero(tmp_path):
    log = tmp_path / "cli.csv"
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--clock", "virtual", "--policy", "pid",
                        "--seconds", "1.5", "--log", str(log)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert log.exists() and "ARMED" in r.stdout


@pytest.mark.integration  # subprocesses
def test_cli_refuses_unknown_policy_and_wrong_calibration(tmp_path):
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--policy", "no_such_policy"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "refused" in r.stderr
    Calibration(params_digest="0" * 64).save(tmp_path / "c.json")
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--calibration", str(tmp_path / "c.json")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "recalibrate" in r.stderr


def test_calibration_round_trip(tmp_path):
    c = compute_calibration({"tilt": [[0.01, -0.02]] * 10, "gyro": [[0.001, 0.0, -0.002]] * 10, "d": [0.318] * 10,
                             "angles": [[1, 2, 3, 4]]}, 0.32, PARAMS.digest())
    c.save(tmp_path / "c.json")
    c2 = Calibration.load(tmp_path / "c.json", PARAMS.digest())
    assert np.allclose(c2.tilt_offset, (0.01, -0.02)) and math.isclose(c2.draw_wire_offset, 0.002)
    st = RobotState(PARAMS, c2)
    st.ingest(P.IMU_ATTITUDE_ID, P.encode_imu_attitude(0.01, -0.02, 0.0, 1), 0.0)
    st.ingest(P.DRAW_WIRE_ID, P.encode_draw_wire(0.318, 1), 0.0)
    assert abs(st.tilt[0]) < 1e-4 and abs(st.spacing - 0.32) < 1e-5


@pytest.mark.integration
def test_cli_sim_real_clock_runs_the_robot_in_its_own_process(tmp_path):
    """The README's first command, shortened: real clock, the simulated robot in a child process over the pipe bus
    (this process never imports MuJoCo). How many cycles ran on time depends on the machine's load (timing figures
    are the benchmark's, python -m simrobot.bench), so nothing here is a timing bound: what is checked holds for
    any load -- no frame over the limit, the process split, the logs -- and the outcome is the reaction the
    runtime documents: upright with no fallback, or the fallback with its reason named, or a named fault."""
    summ = tmp_path / "s.json"
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--policy", "pid", "--seconds", "2", "--log",
                        str(tmp_path / "run.csv"), "--summary", str(summ)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode in (0, 1, 3), r.stdout + r.stderr  # 1: never armed or a fault; 3: ended DEGRADED
    s = json.loads(summ.read_text())
    assert s["runtime_imported_mujoco"] is False  # MuJoCo lives in the robot's process only
    assert s["sim"]["over_limit"] == 0 and s["sim"]["rx_bad"] == 0
    assert s["exit"] == r.returncode and s["cycles"] > 0
    assert (tmp_path / "run.csv").exists() and (tmp_path / "run.events.csv").exists()
    if r.returncode == 0:  # on time enough: no fallback, upright
        assert s["state"] == "ARMED" and s["fault"] == s["degraded"] == "none"
        assert s["sim"]["released"] and not s["sim"]["fell"]
    elif r.returncode == 3:  # the fallback took over for a named reason (a late loop: timing, loop_stall, ...)
        assert s["state"] == "DEGRADED" and s["degraded"] != "none" and s["fault"] == "none"
    else:  # a named fault latched (zero current from its cycle on: the fault suite's check), or it never armed
        assert s["fault"] != "none" or s["armed_at"] is None, s


@pytest.mark.slow
def test_cli_sim_real_time_exits_zero(tmp_path):
    """Real time (needs an unloaded machine or SCHED_FIFO): the issue's command."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--realtime", "--policy", "pid", "--seconds", "10",
                        "--log", str(tmp_path / "rt.csv")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert time.perf_counter() - t0 >= 10.0


def test_the_fallback_speed_loop_takes_over_bumplessly():
    """Preloaded with the nominal loop's integrators, the fallback's first output at zero speed error is them."""
    loop = HoldingSpeedLoop(PARAMS)
    loop.preload([1.5, -2.0, 30.0, 0.0])
    out = loop.call_list([3.0] * 4, [3.0] * 4, 1e-3)
    assert out == pytest.approx([1.5, -2.0, PARAMS.max_current, 0.0])


def test_pm_qos_hold_notes_refusal_and_opt_out(tmp_path, monkeypatch) -> None:
    """The 0 us wake-up latency (deploy.rt.hold_cpu_awake): a path it cannot open comes back as a note (never an
    exception: the run goes on), ``$ODD_RT_PMQOS=0`` skips it with a note, and a writable file gets the 4-byte 0
    and stays open (the hold lasts while the file is open)."""
    monkeypatch.setattr(deploy.rt, "_LATENCY_FD", None)
    notes = deploy.rt.hold_cpu_awake(str(tmp_path / "missing" / "cpu_dma_latency"))
    assert len(notes) == 1 and "refused" in notes[0] and deploy.rt._LATENCY_FD is None
    monkeypatch.setenv("ODD_RT_PMQOS", "0")
    assert "ODD_RT_PMQOS=0" in deploy.rt.hold_cpu_awake(str(tmp_path / "qos"))[0]
    monkeypatch.delenv("ODD_RT_PMQOS")
    f = tmp_path / "qos"
    f.write_bytes(b"")
    assert deploy.rt.hold_cpu_awake(str(f)) == []
    fd = deploy.rt._LATENCY_FD
    assert fd is not None and f.read_bytes() == (0).to_bytes(4, "little")
    assert deploy.rt.hold_cpu_awake(str(f)) == [] and deploy.rt._LATENCY_FD == fd  # held once per process
    os.close(fd)
