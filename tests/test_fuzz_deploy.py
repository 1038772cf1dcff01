"""Issue 19: a fuzz test per robot-side entry point -- ``python -m deploy`` (:func:`deploy.cli.main`), ``python -m
simrobot.run`` (:func:`simrobot.run.main`) and ``python -m simrobot`` (:func:`simrobot.robot.main`), called
in-process with random values of every flag and random bytes for every file argument (a seeded generator of our own:
reproducible, bounded). Each call ends with an exit status (a refusal: exit 2 with exactly one ``error:`` line on
stderr), never a traceback, within a few seconds; no input file is modified.

What is replaced, so that the front end is what is fuzzed and a case stays fast: the loop itself
(``Runtime.run`` sends its zeros and returns at once), the real-time setup (no SCHED_FIFO for the test process), the
log writer process (a stand-in writes the log's header, so an output that got past the checks onto an input would
still show as a modified input), the simulated robot (``simrobot.run``: a virtual bus and clock; ``python -m
simrobot``: construction is where the run would start)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import random
import traceback
from pathlib import Path

import can
import pytest

import deploy.cli as dcli
import deploy.runtime as drt
import simrobot.robot as srobot
import simrobot.run as srun
from deploy.calibration import Calibration
from odd_gym.params import RobotParams
from policies import learned, pid
from tests.fuzzing import bounded

#: the package's own files, which no case may change
PACKAGE_FILES = (learned.SHIPPED_PATH, learned.metadata_path(learned.SHIPPED_PATH),
                 learned.SHIPPED_PATH.with_name("lqr.json"), learned.SHIPPED_PATH.parents[1] / "pid_gains.yaml")
#: cases per entry point (with the seed below: the same cases every run)
CASES = 150
#: s: one case may take this long at most (a hang fails the test)
CASE_TIMEOUT_S = 10.0

NUMBERS = ["0", "1", "-1", "0.5", "1e-9", "1e300", "-1e300", "nan", "inf", "-inf", "-0", "3", "20", "25", "1e9",
           "0x10", "1_000", "", " ", "٣", "1e-320", "2**64", "9" * 40]
JUNK = ["", "-", "--", "x", "nosuch", "a,b,c,d", "1,2", "1,2,3,4,5", "0,0,0,0", "1,-1,1,-1", "1.5,1,1,1", "\x00",
        "é", "..", "/", "drop=0.1", "drop=2", "hot=esc1@1:-50", "current=esc9@1:1", "busoff=1", "gap=imu@1:0.02",
        "delay=0.1@-1", "jitter=0.002,dup=0.1", "pid", "lqr", "learned", "excite:wheels_off", "excite:stand",
        "excite:nosuch", "stand", "a_square"]


class _Reached(Exception):
    """The simulated robot's process would start its model here: every check passed."""


class _StubRobot:
    def __init__(self, *a, **kw):
        raise _Reached


class _StubLog:
    """The log writer without its process: writes the header of both files (as the real one does at once)."""

    def __init__(self, path: str, block: int = 2000) -> None:
        Path(path).write_text(",".join(drt.log_columns()) + "\n")
        drt.events_path(path).write_text(",".join(drt.EVENT_COLUMNS) + "\n")
        self.rows = self.events = 0

    def row(self, values) -> None:
        self.rows += 1

    def event(self, *a) -> None:
        self.events += 1

    def close(self) -> None:
        pass


class _StubSimTarget(dcli.Target):
    """The simulated robot's target without the robot: a virtual bus, a virtual clock."""

    simulated = True
    default_seconds = 10.0

    def __init__(self, a) -> None:
        self.bus = None

    def open(self, a, params, limits, seconds, realtime):
        self.bus = can.Bus(interface="virtual", channel=f"odd-fuzz-{os.getpid()}", receive_own_messages=False)
        return self.bus, drt.VirtualClock()

    def finish(self) -> dict:
        self.bus.shutdown()
        return {}

    def close(self) -> None:
        self.bus.shutdown()


@pytest.fixture
def harness(monkeypatch, tmp_path):
    def _no_loop(self, seconds=None, stop=None):
        self.shutdown()
        return self.result()

    # the same objects every case: the shipped robot parameters and PID gains are parsed once (YAML: most of a case's
    # time otherwise), both frozen
    params = RobotParams.default()
    monkeypatch.setattr(RobotParams, "default", classmethod(lambda cls: params))
    gains = pid.load_gains()
    monkeypatch.setattr(pid, "load_gains", lambda path=pid.TUNED_GAINS_PATH: gains)
    monkeypatch.setattr(drt.Runtime, "run", _no_loop)
    monkeypatch.setattr(drt, "CsvLog", _StubLog)
    monkeypatch.setattr(dcli, "realtime_setup", lambda prio: [])
    monkeypatch.setattr(dcli, "pin_cpu", lambda cpu: [])
    monkeypatch.setattr(srun, "SimTarget", _StubSimTarget)
    monkeypatch.setattr(srobot, "SimRobot", _StubRobot)
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    stray = sorted(learned.SHIPPED_PATH.parent.glob("fuzz*"))  # an output the checks let into the package folder
    for p in stray:
        p.unlink()
    assert not stray, f"written into the package folder: {stray}"


class Files:
    """The file arguments of the cases: random bytes, near-valid files, links, folders, missing paths."""

    def __init__(self, root: Path, rng: random.Random) -> None:
        self.root, self.rng = root, rng
        self.inputs: list[Path] = []
        """every file made so far (the pool the cases draw from)"""
        self.case_inputs: list[Path] = []
        """the files the current case gives as inputs (with a policy's metadata): these must stay as they were"""
        (root / "in").mkdir()
        (root / "out").mkdir()
        self._n = 0
        calib = root / "in" / "calib.json"
        Calibration().save(calib)
        pol = root / "in" / "pol.onnx"
        pol.write_bytes(learned.SHIPPED_PATH.read_bytes())
        (root / "in" / "pol.json").write_bytes(learned.metadata_path(learned.SHIPPED_PATH).read_bytes())
        params = root / "in" / "robot.yaml"
        params.write_text("base: default\n")  # the shipped robot: --fallback lqr uses its shipped gains (no design)
        self.inputs += [calib, pol, root / "in" / "pol.json", params]
        self.valid = {".json": calib, ".onnx": pol, ".yaml": params}
        self._file = open(root / "in" / "fd.txt", "w")  # noqa: SIM115 - an fd that is no socket (closed by close())
        self.file_fd = self._file.fileno()
        fd = os.open(root / "in" / "closed.txt", os.O_CREAT | os.O_WRONLY)
        os.close(fd)
        self.closed_fd = fd

    def close(self) -> None:
        self._file.close()

    def random_bytes(self, suffix: str) -> Path:
        self._n += 1
        p = self.root / "in" / f"r{self._n}{suffix}"
        rng = self.rng
        kind = rng.randrange(4)
        if kind == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        elif kind == 1:  # text-like junk
            data = "".join(rng.choice("{}[]:,\"' \n0123456789.eE-abc") for _ in range(rng.randrange(0, 200))).encode()
        elif kind == 2:  # a valid file with bytes flipped
            src = self.rng.choice(self.inputs)
            b = bytearray(src.read_bytes())
            for _ in range(rng.randrange(1, 8)):
                if b:
                    b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        else:  # a valid file cut short
            b = self.rng.choice(self.inputs).read_bytes()
            data = b[: rng.randrange(len(b) + 1)]
        p.write_bytes(data)
        if suffix == ".onnx" and rng.random() < 0.7:  # its metadata beside it: random too, or the shipped one
            meta = self.random_bytes(".json") if rng.random() < 0.5 else self.inputs[2]
            p.with_suffix(".json").write_bytes(meta.read_bytes())
            self.inputs.append(p.with_suffix(".json"))
        self.inputs.append(p)
        return p

    def input(self, suffix: str) -> str:
        r = self.rng.random()
        if r < 0.8:
            if r < 0.35:  # the valid file of its kind
                p = self.valid[suffix]
            else:
                p = self.random_bytes(suffix) if r < 0.65 else self.rng.choice(self.inputs)
            self.case_inputs += [p, p.with_suffix(".json")] if suffix == ".onnx" else [p]
            return str(p)
        if r < 0.8:
            return str(self.root / "in")  # a folder
        if r < 0.9:
            return str(self.root / "missing" / f"x{suffix}")
        return self.rng.choice(JUNK)

    def output(self, suffix: str) -> str:
        r = self.rng.random()
        self._n += 1
        if self.case_inputs and r < 0.3:  # onto an input of this case: must be refused
            return str(self.rng.choice(self.case_inputs))
        r = self.rng.random()
        if r < 0.4:
            return str(self.root / "out" / f"o{self._n}{suffix}")
        if r < 0.7:  # onto a file made for another case (the user's choice: it may be overwritten)
            return str(self.rng.choice(self.inputs))
        if r < 0.8:
            return str(self.root / "missing" / f"o{suffix}")
        if r < 0.9:
            return str(self.root / "out")
        return str(learned.SHIPPED_PATH.with_name(f"fuzz{suffix}"))  # inside the package

    def digests(self) -> dict[str, str]:
        """SHA-256 of the case's inputs and of the package's own files (never an output)."""
        keep = [*self.case_inputs, *PACKAGE_FILES]
        return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in keep if p.is_file()}


def _value(rng: random.Random, kind: str, files: Files) -> str:
    if kind == "num":
        return rng.choice(NUMBERS) if rng.random() < 0.7 else repr(rng.uniform(-100, 100))
    if kind == "int":
        return rng.choice(NUMBERS) if rng.random() < 0.5 else str(rng.randrange(-5, 2**33))
    if kind == "str":
        if rng.random() < 0.3:
            return "".join(chr(rng.randrange(1, 0x3000)) for _ in range(rng.randrange(0, 12)))
        return rng.choice(JUNK)
    if kind == "fd":  # never an fd of this process that could be a socket (it would be wrapped and closed)
        return rng.choice([str(files.file_fd), str(files.closed_fd), "-1", str(2**31 + 5), "x", "", "1e3"])
    if kind.startswith("in"):
        return files.input(kind[2:])
    if kind.startswith("out"):
        return files.output(kind[3:])
    raise AssertionError(kind)


#: The runtime's options (deploy.cli.build_parser) and what kind of value each takes.
RUNTIME_FLAGS = {
    "--policy": "in.onnx", "--fallback": "str", "--params": "in.yaml", "--seconds": "num", "--log": "out.csv",
    "--summary": "out.json", "--dry-run": None, "--print-every": "num", "--quiet": None, "--calibration": "in.json",
    "--calibrate": "out.json", "--d-ref": "num", "--esc-signs": "str", "--current-limit": "num",
    "--realtime": None, "--no-realtime": None, "--inject": "str", "--seed": "int",
}
ROBOT_FLAGS = {**RUNTIME_FLAGS, "--interface": "str", "--channel": "str", "--sim": None}
SIM_RUN_FLAGS = {**RUNTIME_FLAGS, "--clock": "str", "--sim-thread": None, "--arm": None, "--scenario": "str",
                 "--command": "str", "--init-pitch": "num"}
SIMROBOT_FLAGS = {"--fd": "fd", "--interface": "str", "--channel": "str", "--seconds": "num", "--scenario": "str",
                  "--command": "str", "--seed": "int", "--init-pitch": "num", "--params": "in.yaml",
                  "--realtime": None, "--cpu": "int", "--summary": "out.json", "--current-limit": "num"}
#: values that make a case reach far (a valid choice for a flag), drawn half the time
GOOD = {"--policy": ["pid", "lqr", "learned"], "--fallback": ["pid", "lqr"], "--seconds": ["0.5", "3"],
        "--interface": ["virtual"], "--clock": ["real", "virtual"], "--scenario": ["stand", "a_square"],
        "--command": ["0.3,0,0,0", "9,9,9,9"], "--esc-signs": ["1,-1,1,-1"], "--d-ref": ["0.32"],
        "--current-limit": ["3", "10"], "--inject": ["drop=0.05,jitter=0.002"], "--seed": ["0", "7"]}


def _case(rng: random.Random, flags: dict, files: Files, always: tuple[str, ...] = ()) -> list[str]:
    files.case_inputs = []
    names = list(always) + rng.sample(sorted(flags), rng.randrange(0, 5))
    ins = [n for n in sorted(flags) if str(flags[n]).startswith("in")]
    outs = [n for n in sorted(flags) if str(flags[n]).startswith("out")]
    if rng.random() < 0.5:  # an input and an output together: where a file can be lost
        names += [n for n in (rng.choice(ins), rng.choice(outs)) if n not in names]
    names.sort(key=lambda n: not str(flags[n]).startswith("in"))  # the inputs first: outputs may aim at them
    args: list[str] = []
    for name in names:
        kind = flags[name]
        args.append(name)
        if kind is None:
            continue
        if name in GOOD and rng.random() < 0.6:
            args.append(rng.choice(GOOD[name]))
        else:
            args.append(_value(rng, kind, files))
    if rng.random() < 0.1:  # a stray positional or an unknown option
        args.insert(rng.randrange(len(args) + 1), rng.choice(["--nosuch", "extra", "-x"]))
    return args


def _check(main, args: list[str], files: Files) -> int:
    """One case: an exit status, never a traceback; a refusal is exactly one ``error:`` line; no input modified."""
    before = files.digests()
    out, err = io.StringIO(), io.StringIO()
    with bounded(args, CASE_TIMEOUT_S):
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    code = main(args)
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else 2
                except _Reached:
                    code = 0
        except TimeoutError:
            raise
        except BaseException as exc:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{main.__module__}.main({args!r}) raised {type(exc).__name__}: {exc}\n"
                        f"{traceback.format_exc()}")
    e = err.getvalue()
    assert "Traceback" not in e, (args, e)
    assert code in (0, 1, 2, 3), (args, code, e)
    if code == 2:
        errors = [ln for ln in e.splitlines() if ln.strip()]
        assert errors and errors[-1].startswith("error: "), (args, e)
        assert sum(ln.startswith("error: ") for ln in errors) == 1, (args, e)
    assert files.digests() == before, f"an input was modified by {args!r}"
    return code


@pytest.mark.parametrize("entry, main, flags, always", [
    ("deploy", dcli.main, ROBOT_FLAGS, ("--interface",)),
    ("simrobot.run", srun.main, SIM_RUN_FLAGS, ()),
    ("simrobot", srobot.main, SIMROBOT_FLAGS, ("--interface",)),
], ids=["deploy", "simrobot.run", "simrobot"])
def test_fuzz_every_flag_and_file_argument(harness, entry, main, flags, always):
    rng = random.Random(f"issue-19-{entry}")
    files = Files(harness, rng)
    try:
        codes = [_check(main, _case(rng, flags, files, always), files) for _ in range(CASES)]
    finally:
        files.close()
    # the generator reaches both sides of the checks (else the test could not fail where it matters)
    assert codes.count(2) >= CASES // 4, codes
    assert any(c != 2 for c in codes), codes
