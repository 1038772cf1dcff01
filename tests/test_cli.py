"""``python -m deploy`` (the robot) and ``python -m simrobot.run`` (the same command line against the simulated
robot): every refused start is one clear line on stderr and exit 2, never a traceback."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import simrobot.run as cli
from deploy.calibration import Calibration, parse_esc_signs
from deploy.runtime import Runtime, RuntimeConfig, VirtualClock
from odd_gym.params import RobotParams
from tests.test_supervisor import FakeBus, ScriptedPolicy

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, timeout=120, module="deploy"):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _sim(*args, timeout=120):
    return _cli(*args, timeout=timeout, module="simrobot.run")


def _one_line_refusal(r, *words):
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


#: The refusals a maintainer's default run keeps (one per entry point and kind); the others are integration cases.
QUICK = {("_sim", ("--seconds", "nan")), ("_sim", ("--command", "1,2")), ("_cli", ("--sim",)),
         ("_cli", ("--interface", "nosuch"))}


def _quick_first(cases):
    return [c if (c[0].__name__, tuple(c[1])) in QUICK else pytest.param(*c, marks=pytest.mark.integration)
            for c in cases]


@pytest.mark.parametrize("run,args,words", _quick_first([
    (_sim, ["--seconds", "nan"], ["--seconds", "finite"]),
    (_sim, ["--seconds", "-1"], ["--seconds"]),
    (_sim, ["--current-limit", "nan"], ["--current-limit"]),
    (_cli, ["--interface", "nosuch"], ["nosuch", "cannot open"]),
    (_cli, ["--interface", "socketcan", "--channel", "odd-no-such-can"], ["socketcan", "odd-no-such-can"]),
    (_sim, ["--params", "/nonexistent/robot.yaml"], ["--params", "no such file"]),
    (_sim, ["--command", "1,2"], ["--command", "4"]),
    (_sim, ["--command", "a,b,c,d"], ["--command"]),
    (_sim, ["--scenario", "nosuch"], ["--scenario", "a_square"]),
    (_sim, ["--current-limit", "25"], ["current_limit"]),
    (_sim, ["--inject", "nosuch=1"], ["--inject"]),
    (_sim, ["--policy", "no_such_policy"], ["refused"]),
    (_sim, ["--fallback", "nosuch"], ["fallback balancer 'nosuch'"]),
    (_sim, ["--interface", "socketcan"], ["--interface"]),
    (_cli, ["--sim"], ["python -m simrobot.run"]),
    (_cli, ["--sim", "--interface", "socketcan"], ["python -m simrobot.run"]),
    (_cli, [], ["--interface", "python -m simrobot.run"]),
    (_cli, ["--interface", "virtual", "--channel", "x", "--calibrate", "c.json", "--esc-signs", "1.5,1,1,1"],
     ["--esc-signs", "+1 or -1"]),
]))
def test_refused_starts_are_one_line(run, args, words):
    _one_line_refusal(run(*args), *words)


@pytest.mark.parametrize("text,words", [("wheel_radius: [1, 2\n", ["--params"]), ("no_such_key: 1\n", ["no_such_key"]),
                                        ("- 1\n- 2\n", ["--params"])])
def test_invalid_params_file_is_one_line(tmp_path, text, words):
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    _one_line_refusal(_sim("--params", str(p)), *words)


@pytest.mark.integration  # one subprocess per calibration problem
def test_calibration_file_problems_are_one_line(tmp_path):
    good = tmp_path / "c.json"
    Calibration().save(good)
    data = json.loads(good.read_text())
    for change, words in [(lambda d: d.pop("gyro_bias"), ["missing key gyro_bias", "recalibrate"]),
                          (lambda d: d.update(extra=1), ["extra: unknown key"]),
                          (lambda d: d.update(esc_signs=[1, 1.5, 1, 1]), ["esc_signs[1]: expected an integer"]),
                          (lambda d: d.update(tilt_offset=[0.0]), ["tilt_offset: expected 2 values"]),
                          (lambda d: d.update(esc_signs=[True, 1, 1, 1]), ["esc_signs[0]", "bool True"]),
                          (lambda d: d.update(version="odd-calib-v0"), ["calibration version 'odd-calib-v0'"])]:
        bad = dict(data)
        change(bad)
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(bad))
        _one_line_refusal(_sim("--calibration", str(path)), *words)
    Calibration(params_digest="0" * 64).save(tmp_path / "other.json")
    _one_line_refusal(_sim("--calibration", str(tmp_path / "other.json")), "recalibrate")


def test_esc_signs_are_exactly_plus_or_minus_one():
    assert parse_esc_signs("1,-1,1,-1") == (1, -1, 1, -1)
    for bad in ("1.5,1,1,1", "1,1,1", "1,1,1,0", "2,1,1,1", "x,1,1,1"):
        with pytest.raises(ValueError):
            parse_esc_signs(bad)
    with pytest.raises(ValueError):
        Calibration(esc_signs=(1.5, 1, 1, 1))


def test_sim_without_mujoco_names_the_missing_extra(monkeypatch, capsys):
    """The robot install (``.[robot]``) has no MuJoCo: the simulated robot's command says which extra to install,
    no traceback."""
    real = importlib.util.find_spec
    monkeypatch.setattr(cli.importlib.util, "find_spec", lambda name, *a: None if name == "mujoco" else real(name, *a))
    for args in ([], ["--clock", "virtual"], ["--sim-thread"]):
        assert cli.main(args + ["--seconds", "0.1"]) == 2
        err = capsys.readouterr().err
        assert 'pip install ".[sim]"' in err and len(err.strip().splitlines()) == 1


def test_seconds_nan_never_reaches_the_loop():
    rt = Runtime(FakeBus(), ScriptedPolicy([[0.0] * 4]), RobotParams.default(), RuntimeConfig(), clock=VirtualClock())
    with pytest.raises(ValueError):
        rt.run(seconds=float("nan"))
