"""Issue 19, the robot side (deploy/ and simrobot/): whatever would drop the robot or lose a file is refused before
arming, in one line (exit 2 for a CLI, never a traceback), and nothing that was there is written or lost. The CLIs
are called in-process (their ``main``); the simulated robot never starts (every refusal comes before the bus)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import deploy.cli as dcli
import policies
import simrobot.robot as srobot
import simrobot.run as srun
from deploy.budgets import friction_current, hold_current
from deploy.calibration import MAX_GYRO_BIAS, Calibration, compute_calibration
from deploy.faults import FaultSpec
from deploy.runtime import RobotLike, Runtime, RuntimeConfig, VirtualClock, check_fallback, command_limits
from odd_gym.config import CommandRanges
from odd_gym.errors import CalibrationError, PolicyMismatchError
from odd_gym.params import RobotParams
from policies import learned
from policies.action_map import IK_SCALE, ActionMapSpec
from policies.pid import CascadePid
from simrobot.process import SimProcess
from tests.test_supervisor import FakeBus, ScriptedPolicy, _Msg, frames

PARAMS = RobotParams.default()


def call(main, args) -> tuple[int, str, str]:
    """``main(args)`` in-process: (exit status, stdout, stderr); an argparse exit counts as its status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def refused(main, *args, words=()) -> str:
    """Assert ``main(args)`` is a one-line refusal (exit 2, one stderr line, no traceback) containing ``words``."""
    code, out, err = call(main, args)
    lines = err.strip().splitlines()
    assert code == 2, (code, out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def robot(*args):
    """``python -m deploy`` on a python-can virtual bus (refusals happen before it is opened)."""
    return ["--interface", "virtual", "--channel", f"odd-refuse-{os.getpid()}", *args]


def digest(*paths: Path) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


# ------------------------------------------------------------------------------------------------
# 1. The fallback must be a balancer
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["excite:wheels_off", "excite:x_moves", "excite:stand", "learned"])
def test_a_fallback_that_is_no_balancer_is_refused_before_arming(name):
    refused(srun.main, "--fallback", name, words=[f"fallback balancer {name!r}", "is no balancer",
                                                  "declares balancer = False"])
    refused(dcli.main, *robot("--fallback", name), words=["is no balancer"])


class _NegatedPid:
    """The tuned PID with its output negated: declares itself a balancer, pushes the robot over."""

    def __init__(self):
        self._pid = CascadePid(PARAMS, 0.005)
        self.dt, self.action_mode, self.obs_version, self.balancer = 0.005, "speed", self._pid.obs_version, True

    def reset(self):
        self._pid.reset()

    def act(self, obs):
        return -self._pid.act(obs)


def test_the_fallback_check_looks_at_what_it_is_and_what_it_does():
    for name in ("pid", "lqr"):
        check_fallback(policies.make(name, RobotLike(PARAMS, 0.005)), PARAMS)  # the designed balancers pass
    with pytest.raises(PolicyMismatchError, match="does not catch a lean of \\+0.05 rad"):
        check_fallback(_NegatedPid(), PARAMS)
    undeclared = ScriptedPolicy([[0.0] * 4])  # answers with actions, says nothing of what it is
    with pytest.raises(PolicyMismatchError, match="does not declare balancer = True"):
        Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(), clock=VirtualClock(),
                fallback=undeclared)
    with pytest.raises(PolicyMismatchError, match="is no balancer"):
        Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(fallback="excite:wheels_off"),
                clock=VirtualClock())


# ------------------------------------------------------------------------------------------------
# 2. Calibration plausibility bounds
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("change, words", [
    (dict(gyro_bias=[0.0, 2.0, 0.0]), ["gyro_bias y +2.0000 rad/s exceeds 0.349 rad/s"]),
    (dict(tilt_offset=[0.3, 0.0]), ["tilt_offset pitch +0.3000 rad exceeds the arming tilt 0.1 rad"]),
    (dict(draw_wire_offset=5.0), ["draw_wire_offset +5.0000 m exceeds the slides' travel"]),
    (dict(encoder_offsets=[0, 9000, 0, 0]), ["encoder_offsets", "0..8191"]),
])
def test_an_implausible_calibration_file_is_refused(tmp_path, change, words):
    f = tmp_path / "calib.json"
    data = json.loads(json.dumps(Calibration().__dict__, default=list))
    data.update(change)
    f.write_text(json.dumps(data))
    with pytest.raises(CalibrationError) as exc:
        Calibration.load(f, PARAMS.digest(), PARAMS)
    assert "\n" not in str(exc.value)
    before = digest(f)
    refused(srun.main, "--calibration", str(f), words=["implausible", *words])
    assert digest(f) == before


def test_calibrate_refuses_an_absurd_d_ref_before_the_run_and_saves_nothing(tmp_path):
    out = tmp_path / "calib.json"
    refused(dcli.main, *robot("--calibrate", str(out), "--d-ref", "1000"),
            words=["--d-ref 1000.0 m lies outside the slides' range [d_min, d_max] = [0.2, 0.5] m"])
    refused(dcli.main, *robot("--calibrate", str(out), "--d-ref", "0.32", "--calibration", str(out)),
            words=["--calibrate collects raw readings"])
    refused(dcli.main, *robot("--d-ref", "0.32"), words=["--d-ref", "--calibrate"])
    assert not out.exists()


def test_the_runtime_refuses_an_implausible_calibration_object():
    with pytest.raises(CalibrationError, match="gyro_bias x"):
        Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(), clock=VirtualClock(),
                calibration=Calibration(gyro_bias=(1.0, 0.0, 0.0)))


def test_compute_calibration_never_returns_implausible_readings():
    ok = {"tilt": [[0.01, -0.02]] * 5, "gyro": [[0.001, 0.0, -0.002]] * 5, "d": [0.318] * 5, "angles": [[1, 2, 3, 4]]}
    compute_calibration(ok, 0.32, PARAMS.digest(), params=PARAMS)
    spinning = dict(ok, gyro=[[0.0, 1.0, 0.0]] * 5)  # the robot turned during the window
    with pytest.raises(CalibrationError, match="gyro_bias y"):
        compute_calibration(spinning, 0.32, PARAMS.digest(), params=PARAMS)
    wrong_sensor = dict(ok, d=[5.0] * 5)
    with pytest.raises(CalibrationError, match="draw_wire_offset"):
        compute_calibration(wrong_sensor, 0.32, PARAMS.digest(), params=PARAMS)
    assert math.isclose(MAX_GYRO_BIAS, math.radians(20.0))


# ------------------------------------------------------------------------------------------------
# 3. Policy metadata outside the digest
# ------------------------------------------------------------------------------------------------
@pytest.fixture
def policy_copy(tmp_path):
    """A copy of the shipped learned policy (graph + metadata) that a test may change."""
    onnx = tmp_path / "pol.onnx"
    shutil.copy(learned.SHIPPED_PATH, onnx)
    shutil.copy(learned.metadata_path(learned.SHIPPED_PATH), tmp_path / "pol.json")
    return onnx


def _edit_meta(onnx: Path, **changes) -> None:
    mp = learned.metadata_path(onnx)
    meta = json.loads(mp.read_text())
    meta.update(changes)
    mp.write_text(json.dumps(meta))


@pytest.mark.parametrize("changes, words", [
    (dict(decimation=2.5), ["decimation 2.5 must be a whole number >= 1"]),
    (dict(decimation=True), ["decimation True"]),
    (dict(decimation="4"), ["decimation '4'"]),
    (dict(ik_scale=[1e6, 0.3, 1.0, 0.3]), ["forward acceleration", "more than the action range 50 rad/s"]),
    (dict(ik_cubic=[60.0, 0.0, 0.0, 100.0]), ["ddot (m/s) 100.3"]),
    (dict(v_max=100.0), ["v_max 100.0 m/s asks", "v_max <= 3.82 m/s"]),
    (dict(ik_scale=[20.0, float("nan"), 1.0, 0.3]), ["ik_scale[1]: expected a finite number, got float nan"]),
    (dict(ik_cubic=[float("inf"), 0.0, 0.0, 0.0]), ["ik_cubic[0]: expected a finite number, got float inf"]),
    (dict(v_max="fast"), ["v_max: expected a number, got str 'fast'"]),
    (dict(inputs="v_cmd"), ["inputs: expected a list, got str 'v_cmd'"]),
    (dict(input=["obs"]), ["input ['obs'] is no name"]),
])
def test_absurd_policy_metadata_is_refused_at_load(policy_copy, changes, words):
    _edit_meta(policy_copy, **changes)
    for runtime in ("numpy", "onnxruntime"):
        with pytest.raises(PolicyMismatchError) as exc:
            learned.load(policy_copy, PARAMS, 0.005, runtime=runtime)
        msg = str(exc.value)
        assert "\n" not in msg and all(w in msg for w in words), msg
    refused(srun.main, "--policy", str(policy_copy), words=["refused: policy", *words])


def test_a_decision_held_longer_than_the_gap_budget_is_refused_before_arming(policy_copy):
    _edit_meta(policy_copy, decimation=100)  # a whole number: loads; 500 ms per decision cannot balance
    pol = learned.load(policy_copy, PARAMS, 0.005, runtime="numpy")
    with pytest.raises(PolicyMismatchError, match="holds each decision 500 ms .* longer than the gap budget 50 ms"):
        Runtime(FakeBus(), pol, PARAMS, RuntimeConfig(), clock=VirtualClock())
    refused(srun.main, "--policy", str(policy_copy), words=["gap budget"])


def test_the_shipped_and_default_maps_are_in_range():
    assert learned.load(learned.SHIPPED_PATH, PARAMS, 0.005, runtime="numpy").action_spec.range_problems(
        PARAMS, 0.005) == []
    assert ActionMapSpec(base="ik", ik_scale=IK_SCALE).range_problems(PARAMS, 0.005) == []
    assert ActionMapSpec(base="pid", correction="loops").range_problems(PARAMS, 0.005) == []
    with pytest.raises(ValueError, match="residual_scale must lie in"):
        ActionMapSpec(residual_scale=5.0)
    assert ActionMapSpec(base="pid", correction="loops", loop_scale=(1.0, 0.3, 0.3)).range_problems(PARAMS, 0.005)


@pytest.mark.parametrize("content", [b"[1, 2, 3]", b'"a string"', b"\x89PNG\r\n\x00", b"{not json", b"[" * 100000])
def test_metadata_that_is_no_json_object_is_one_line(policy_copy, content):
    learned.metadata_path(policy_copy).write_bytes(content)
    with pytest.raises(PolicyMismatchError) as exc:
        learned.load(policy_copy, PARAMS, 0.005)
    assert "not a policy metadata file" in str(exc.value) and "\n" not in str(exc.value)


def test_a_corrupt_onnx_whose_metadata_hash_matches_is_one_line(policy_copy):
    rng = np.random.default_rng(3)
    policy_copy.write_bytes(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes())
    _edit_meta(policy_copy, onnx_sha256=hashlib.sha256(policy_copy.read_bytes()).hexdigest())
    for runtime in ("numpy", "onnxruntime"):
        with pytest.raises(PolicyMismatchError) as exc:
            learned.load(policy_copy, PARAMS, 0.005, runtime=runtime)
        assert "\n" not in str(exc.value) and str(policy_copy) in str(exc.value)
    refused(srun.main, "--policy", str(policy_copy), words=["refused: policy"])


# ------------------------------------------------------------------------------------------------
# 4. The operator command is clamped to the robot's ranges
# ------------------------------------------------------------------------------------------------
def test_the_operator_command_is_clamped_with_one_console_line(capsys):
    cmax = command_limits()
    c = CommandRanges()
    assert cmax == (c.xdot_max, c.ydot_max, c.phidot_max, c.ddot_max)  # the env's ranges, not a copy
    bus = FakeBus()
    rt = Runtime(bus, ScriptedPolicy([[0.0] * 4]), PARAMS, RuntimeConfig(), clock=VirtualClock())
    capsys.readouterr()
    seen = []
    for k, cmd in enumerate([(5.0, 0.0, -9.0, 0.5)] * 30 + [(0.3, 0.0, 0.0, 0.0)] * 20 + [(-3.0, 0.0, 0.0, 0.0)] * 20,
                            start=1):
        bus.rx = [_Msg(f, d) for f, d in frames(k, cmd=cmd)]
        rt.step(k * 1e-3)
        seen.append(list(rt.command_used))
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "command_clamped" in ln]
    assert len(lines) == 2, lines  # once when clamping starts, again after it stopped and started again
    assert "clamped to the robot's ranges +-[0.8, 0.5, 1.5, 0.12]" in lines[0]
    assert np.allclose(seen[25], [0.8, 0.0, -1.5, 0.12]) and np.allclose(seen[45], [0.3, 0, 0, 0], atol=1e-3)
    assert np.allclose(seen[-1], [-0.8, 0, 0, 0])
    assert all(abs(v[i]) <= cmax[i] + 1e-12 for v in seen for i in range(4))
    assert rt.counters["command_clamped"] > 0


# ------------------------------------------------------------------------------------------------
# 5. Files lost
# ------------------------------------------------------------------------------------------------
def _params_file(tmp_path: Path) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text("base: default\n")
    return p


def test_an_output_onto_an_input_or_another_output_is_refused(tmp_path, policy_copy):
    params = _params_file(tmp_path)
    calib = tmp_path / "calib.json"
    Calibration(params_digest=RobotParams.from_yaml(params).digest()).save(calib)
    link = tmp_path / "hard.yaml"
    os.link(params, link)
    inputs = [params, calib, policy_copy, learned.metadata_path(policy_copy)]
    before = digest(*inputs)
    cases = [
        (["--params", str(params), "--log", str(params)], "--log", "--params"),
        (["--params", str(params), "--summary", str(link)], "--summary", "--params"),  # a hard link: same inode
        (["--calibration", str(calib), "--log", str(calib)], "--log", "--calibration"),
        (["--policy", str(policy_copy), "--log", str(policy_copy)], "--log", "--policy"),
        (["--policy", str(policy_copy), "--summary", str(learned.metadata_path(policy_copy))], "--summary",
         "metadata"),
        (["--log", str(tmp_path / "run.csv"), "--summary", str(tmp_path / "run.csv")], "--summary", "--log"),
        (["--log", str(tmp_path / "run.csv"), "--summary", str(tmp_path / "run.events.csv")], "--summary",
         "events file"),
        (["--log", str(learned.SHIPPED_PATH)], "--log", "--policy"),  # the shipped learned policy is no --policy
    ]
    for args, out, what in cases[:-1]:
        line = refused(srun.main, *args, words=[out, "is the same file as", what, "would be overwritten"])
        assert "Traceback" not in line
    refused(srun.main, "--log", str(learned.SHIPPED_PATH), words=["inside the package folder"])
    refused(srun.main, "--log", str(Path(dcli.__file__).with_name("x.csv")), words=["inside the package folder"])
    assert digest(*inputs) == before
    assert not (tmp_path / "run.csv").exists() and not (tmp_path / "run.events.csv").exists()


def test_an_output_into_a_missing_folder_is_refused_before_the_run(tmp_path):
    missing = tmp_path / "no" / "such"
    for opt in ("--summary", "--log"):
        refused(srun.main, opt, str(missing / "f.json"), words=[opt, "does not exist (create it first)"])
    refused(dcli.main, *robot("--calibrate", str(missing / "c.json"), "--d-ref", "0.32"),
            words=["--calibrate", "does not exist"])
    refused(srun.main, "--summary", str(tmp_path), words=["is a folder"])
    assert not missing.exists()


# ------------------------------------------------------------------------------------------------
# 6. One line where a traceback was
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (["--seconds", "1e300"], ["--seconds", "[0, 86400]"]),
    (["--seconds", "nan"], ["--seconds"]),
    (["--seconds", "-1"], ["--seconds"]),
    (["--seed", "-1"], ["--seed", "whole number"]),
    (["--seed", "1.5"], ["--seed"]),
    (["--current-limit", "1e-9"], ["cannot turn a wheel", "0.43 A"]),
    (["--current-limit", "0.4"], ["cannot turn a wheel"]),
    (["--inject", "hot=esc1@1:-50"], ["--inject", "hot C in 0..255"]),
    (["--inject", "current=esc2@1:-30"], ["--inject", "+-20"]),
    (["--inject", "delay=-0.01"], ["--inject"]),
    (["--print-every", "inf"], ["--print-every"]),
])
def test_bad_numbers_are_one_line(args, words):
    refused(srun.main, *args, words=words)
    refused(dcli.main, *robot(*args), words=words)


def test_a_low_current_limit_for_the_bring_up_is_a_note_not_a_refusal():
    assert 0.4 < friction_current(PARAMS) < 0.45 and 6.9 < hold_current(PARAMS) < 7.1
    code, out, err = call(dcli.main, robot("--dry-run", "--seconds", "0", "--no-realtime", "--current-limit", "3"))
    assert code == 0, (out, err)
    assert err.strip() == ("note: --current-limit 3 A is below the 7.0 A the four motors need to hold the robot at "
                           "0.6 rad of tilt: for the wheels-off bring-up, not for balancing")
    assert FaultSpec.parse("current=esc1@1:-5").current  # a signed current is a reading, not a refusal


@pytest.mark.parametrize("args, words", [
    (["--command", "1,2"], ["--command", "4"]),
    (["--command", "a,b,c,d"], ["--command"]),
    (["--scenario", "nosuch"], ["--scenario", "a_square"]),
    (["--params", "/nonexistent/robot.yaml"], ["--params", "no such file"]),
    (["--seconds", "nan"], ["--seconds"]),
    (["--seconds", "-1"], ["--seconds"]),
    (["--seed", "-1"], ["--seed"]),
    (["--fd", "-3"], ["--fd"]),
    (["--fd", "987654"], ["--fd 987654: not an open file descriptor"]),
    (["--current-limit", "nan"], ["--current-limit"]),
    (["--interface", "nosuch"], ["cannot open CAN interface 'nosuch'"]),
    (["--summary", "/nonexistent/s.json"], ["--summary", "does not exist"]),
])
def test_the_simulated_robots_own_cli_is_one_line(args, words):
    refused(srobot.main, *args, words=words)


def test_the_simulated_robots_cli_refuses_an_fd_that_is_no_socket(tmp_path):
    with open(tmp_path / "f", "w") as f:
        refused(srobot.main, "--fd", str(f.fileno()), words=["not a socket"])
        assert not f.closed  # never wrapped, never closed


def test_the_childs_error_is_the_refusals_reason_whole():
    """When the simulated robot's process fails before it is ready, its own last line (not a cut traceback) is the
    reason the runtime's one-line refusal gives."""
    sp = SimProcess(1.0)
    sp._cmd = [sys.executable, "-c", "import sys; print('warming up', file=sys.stderr); "
               "sys.exit('error: --params x.yaml: the model cannot be built (a long reason, kept whole)')"]
    assert not sp.start(timeout=30)
    assert sp.error == "exit 1: error: --params x.yaml: the model cannot be built (a long reason, kept whole)"
    sp.kill()


def test_the_simulated_robots_summary_never_overwrites_its_params(tmp_path):
    params = _params_file(tmp_path)
    before = digest(params)
    refused(srobot.main, "--params", str(params), "--summary", str(params), "--interface", "virtual",
            words=["--summary", "is the same file as --params"])
    assert digest(params) == before
