"""Issue 19: a fuzz test of the command lines outside deploy/ (tests/test_fuzz_deploy.py has those) -- ``python -m
train`` (:func:`train.ppo.main`), ``python -m sysid``, ``python -m eval.benchmark``, ``eval.varied``,
``eval.reward_check``, ``eval.readme``, ``eval.ablation`` and ``eval.curves`` -- called in-process with random values
of their flags and random bytes (or a valid file with bytes flipped, or cut short) for every file argument, written
in ``tmp_path``. A seeded generator of our own: the same cases every run.

Each case is refused (exit 2: argparse's usage and one error line, or the command's own one line) or, for the
commands that start no heavy work (``eval.readme``, ``eval.ablation``, ``eval.curves``, ``sysid runs``), may run
(exit 0, or 1 for ``eval.readme --check``); never a traceback, within :data:`CASE_TIMEOUT_S`. A case of the heavy
commands (training, the benchmark, the long evaluations, a system-identification fit) always holds at least one
invalid value of an argument the command checks before its work; the work itself is replaced by a stub that fails the
test, so a nonsense value that gets through shows as a failure, not as an hour of training. A case with an invalid
value must be refused; no input file of a case is modified, and no file outside ``tmp_path`` changes."""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import random
import shutil
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

import eval.ablation as ablation
import eval.benchmark as benchmark
import eval.curves as curves
import eval.readme as readme
import eval.reward_check as reward_check
import eval.varied as varied
import sysid.__main__ as sysid_cli
import sysid.identify
import sysid.roundtrip
import train.ppo as ppo
from policies import learned
from tests.fuzzing import bounded

ROOT = Path(__file__).resolve().parent.parent
#: cases per command (with the seed below: the same cases every run)
CASES = 40
#: s: one case may take this long at most (a hang fails the test)
CASE_TIMEOUT_S = 20.0
#: the repository's own folders that no case may write into (checked by size and mtime before and after)
SKIP = {".git", ".venv", "__pycache__", ".hypothesis", ".mypy_cache", ".ruff_cache", ".pytest_cache", "runs", "out"}


class _Reached(Exception):
    """The command would start its heavy work here: every check passed."""


def _stub(*a, **kw):
    raise _Reached


# ------------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------------
class Files:
    """The cases' file arguments in ``root``: valid copies, random bytes, flipped bytes, cut files, folders of them,
    missing paths. ``case_inputs`` are what a case gave as input (hashed before and after it); ``uncertain`` is set
    when a value made may still be valid (a valid file with bytes flipped or cut short: a flipped weight of a policy
    is still a policy), so that its acceptance is no failure."""

    def __init__(self, root: Path, rng: random.Random) -> None:
        self.root, self.rng = root, rng
        self.n = 0
        self.case_inputs: list[Path] = []
        self.uncertain = False
        (root / "in").mkdir()
        (root / "out").mkdir()
        self.samples = [learned.SHIPPED_PATH, ROOT / "train/configs/ppo.yaml", ROOT / "odd_gym/data/robot_default.yaml",
                        ROOT / "reports/rl_ablation/summary.csv", ROOT / "reports/rl_ablation/curve_rl_s1.csv"]

    def _new(self, suffix: str) -> Path:
        self.n += 1
        return self.root / "in" / f"f{self.n}{suffix}"

    def copy(self, src: Path, suffix: str | None = None) -> Path:
        p = self._new(suffix or src.suffix)
        shutil.copyfile(src, p)
        if src == learned.SHIPPED_PATH:
            shutil.copyfile(learned.metadata_path(src), p.with_suffix(".json"))
        return p

    def junk(self, suffix: str) -> Path:
        """Random bytes, text-like junk (certainly invalid for any file the commands read), or a sample with bytes
        flipped or cut short (:attr:`uncertain`)."""
        rng = self.rng
        kind = rng.randrange(4)
        self.uncertain |= kind >= 2
        if kind == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        elif kind == 1:
            data = "".join(rng.choice("{}[]:,\"'= \n0123456789.eE-abc_") for _ in range(rng.randrange(0, 200))).encode()
        elif kind == 2:
            b = bytearray(rng.choice(self.samples).read_bytes())
            for _ in range(rng.randrange(1, 8)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        else:
            b = rng.choice(self.samples).read_bytes()
            data = b[: rng.randrange(len(b))]
        p = self._new(suffix)
        p.write_bytes(data)
        return p

    def folder(self, files: dict[str, Path | None], corrupt: bool, required: tuple[str, ...] = ()) -> Path:
        """A folder of ``files`` (name -> a file to copy, None: left out); with ``corrupt`` one of them junk or left
        out (certainly invalid only for a file in ``required``)."""
        self.n += 1
        d = self.root / "in" / f"d{self.n}"
        d.mkdir()
        names = list(files)
        bad = self.rng.choice(names) if corrupt else None
        self.uncertain |= corrupt and bad not in required
        for name, src in files.items():
            if name == bad:
                if self.rng.random() < 0.8:
                    (d / name).write_bytes(self.junk(Path(name).suffix).read_bytes())
            elif src is not None:
                shutil.copyfile(src, d / name)
        return d

    def missing(self, suffix: str = "") -> Path:
        return self.root / "missing" / f"m{suffix}"

    def use(self, p: Path | str) -> str:
        """``p`` is an input of the case: hashed before and after (a folder: every file in it)."""
        path = Path(p)
        self.case_inputs += sorted(path.rglob("*")) if path.is_dir() else [path, path.with_suffix(".json")]
        return str(p)

    def digests(self, skip: tuple[str, ...] = ()) -> dict[str, str]:
        return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in self.case_inputs
                if p.is_file() and p.name not in skip}


def _repo_state() -> dict[str, tuple[int, int]]:
    out = {}
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP]
        for f in filenames:
            p = os.path.join(dirpath, f)
            st = os.stat(p)
            out[p] = (st.st_size, st.st_mtime_ns)
    return out


# ------------------------------------------------------------------------------------------------
# The commands: each flag's valid and invalid values
# ------------------------------------------------------------------------------------------------
Value = Callable[["Files"], str]
NUMBERS_BAD = ["x", "", "nan", "1e3", "0x10", "1.5", " "]  # (int("٣") is 3: Python reads any script's digits)


def _pick(values: list) -> Value:
    return lambda files: files.rng.choice(values)


@dataclass
class Flag:
    good: Value | None
    """a valid value (None: a switch)"""
    bad: Value | None = None
    """an invalid value, checked before the command's work (None: the flag has none)"""


@dataclass
class Command:
    main: Callable[[list[str]], Any]
    flags: dict[str, Flag]
    heavy: bool
    """every case holds an invalid value (the work is stubbed to fail the test)"""
    prefix: Callable[[Files], tuple[list[str], bool]] = lambda files: ([], False)
    """the subcommand or positional arguments, always given, and whether one is invalid"""
    always: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    """names of files a case may write into an input folder (by design)"""
    ok_codes: tuple[int, ...] = (0,)
    rewrites: str | None = None
    """the flag whose file the command rewrites (an input and the output) unless ``--check`` is given"""
    stubs: list[tuple[Any, str]] = field(default_factory=list)


def _out_folder(files: Files) -> str:
    files.n += 1
    return str(files.root / "out" / f"o{files.n}")


def _out_bad(files: Files) -> str:
    """An output folder that cannot be one: an existing file (an input of the case, or another)."""
    if files.case_inputs and files.rng.random() < 0.5:
        out = files.rng.choice([p for p in files.case_inputs if p.is_file()] or [files.junk(".csv")])
    else:
        out = files.junk(".txt")
    files.uncertain = False  # whatever is in it: a file is no folder
    return str(out)


def _policy_good(files: Files) -> str:
    if files.rng.random() < 0.7:
        return files.rng.choice(["pid", "lqr", "learned"])
    return files.use(files.copy(learned.SHIPPED_PATH))


def _policy_bad(files: Files) -> str:
    r = files.rng.random()
    if r < 0.6:
        return files.use(files.junk(".onnx"))
    if r < 0.8:
        return files.use(files.junk(".yaml"))
    return files.rng.choice(["nosuch", "", "excite:nosuch", str(files.missing(".onnx"))])


def _robot_good(files: Files) -> str:
    if files.rng.random() < 0.6:
        return files.rng.choice(["default", "realistic"])
    return files.use(files.copy(ROOT / "odd_gym/data/robot_default.yaml"))


def _robot_bad(files: Files) -> str:
    if files.rng.random() < 0.7:
        return files.use(files.junk(".yaml"))
    return files.rng.choice(["nosuch", "", str(files.missing(".yaml")), str(files.root / "in")])


def _int(good: list[str], bad: list[str]) -> Flag:
    return Flag(_pick(good), _pick(bad + NUMBERS_BAD))


def _train_config_good(files: Files) -> str:
    return files.use(files.copy(ROOT / "train/configs" / files.rng.choice(["ppo.yaml", "sac.yaml", "e2e.yaml"])))


SETS_GOOD = ["seed=3", "total_timesteps=1000", "n_envs=2", "ppo.gamma=0.99", "progress=false"]
SETS_BAD = ["nosuch=1", "seed=x", "=", "seed", "", "ppo.lr_final=-1", "env.config.policy_dt=1e300", "n_envs=0",
            "env.config.max_pitch=nan", "env.config.commands.xdot_max=1e9", "total_timesteps=-5", "algo=sacc"]


def _train_resume_good(files: Files) -> str:
    """A run folder stopped before its first checkpoint: a resume starts it over (train.ppo.resume_checkpoint)."""
    return files.use(files.folder({"config.yaml": ROOT / "train/configs/ppo.yaml"}, corrupt=False))


def _train_resume_bad(files: Files) -> str:
    if files.rng.random() < 0.7:
        return files.use(files.folder({"config.yaml": None}, corrupt=True, required=("config.yaml",)))
    return str(files.missing())


TRAIN = Command(ppo.main, {
    "--config": Flag(_train_config_good,
                     lambda f: f.use(f.junk(".yaml")) if f.rng.random() < 0.8 else str(f.missing(".yaml"))),
    "--out": Flag(_out_folder, _out_bad),
    "--resume": Flag(_train_resume_good, _train_resume_bad),
    "--set": Flag(_pick(SETS_GOOD), _pick(SETS_BAD)),
    "--no-final-eval": Flag(None),
}, heavy=True, stubs=[(ppo, "train")])


def _log_bad(files: Files) -> str:
    run = files.rng.choice(["wheels_off", "stand", "d_ramps", "x_moves", "nosuch", ""])
    r = files.rng.random()
    path = files.use(files.junk(".csv")) if r < 0.7 else (str(files.missing(".csv")) if r < 0.85
                                                           else str(files.root / "in"))
    files.uncertain = False  # no sample is a runtime log: flipped or cut, it is none either
    return f"{run}={path}" if files.rng.random() < 0.9 else path


def _sysid_prefix(files: Files) -> tuple[list[str], bool]:
    return [files.rng.choice(["fit", "fit", "fit", "roundtrip", "roundtrip", "runs"])], False


SYSID_FIT = {
    "--log": Flag(None, _log_bad),
    "--params": Flag(_robot_good, _robot_bad),
    "--fields": Flag(_pick(["torque_constant", "slide_friction"]), _pick(["nosuch", ",", ""])),
    "--out": Flag(_out_folder, _out_bad),
    "--contact": Flag(_pick(["virtual", "rollers"]), _pick(["nosuch", ""])),
    "--max-iter": _int(["1", "10"], ["0", "-1"]),
    "--no-plots": Flag(None),
}
SYSID_ROUNDTRIP = {
    "--out": Flag(_out_folder, _out_bad),
    "--quick": Flag(None),
    "--max-iter": _int(["1", "10"], ["0", "-1"]),
    "--no-plots": Flag(None),
}
SYSID = Command(sysid_cli.main, {}, heavy=True, prefix=_sysid_prefix,
                stubs=[(sysid.identify, "identify"), (sysid.roundtrip, "roundtrip")])


BENCH = Command(benchmark.main, {
    "--policies": Flag(_policy_good, _policy_bad),
    "--scenarios": Flag(_pick(["all", "stand", "a_square,stand"]), _pick(["nosuch", "", ",", "all,nosuch"])),
    "--robust-scenarios": Flag(_pick(["all", "none", "stand"]), _pick(["nosuch", ","])),
    "--seeds": _int(["0", "2"], ["-1"]),
    "--seed": _int(["0", "7"], ["-1"]),
    "--quick": Flag(None), "--no-push": Flag(None), "--no-plots": Flag(None), "--no-progress": Flag(None),
    "--out": Flag(_out_folder, _out_bad),
    "--contact": Flag(_pick(["virtual", "rollers"]), _pick(["nosuch"])),
    "--workers": _int(["1", "2"], ["0", "-1"]),
    "--slots": _int(["1", "8"], ["0", "-3"]),
    "--robot": Flag(_robot_good, _robot_bad),
    "--solver": Flag(_pick(["v0", "v1"]), _pick(["v2", ""])),
    "--randomization": Flag(_pick(["default", "extended"]), _pick(["nosuch"])),
}, heavy=True, stubs=[(benchmark, "run_benchmark")])

VARIED = Command(varied.main, {
    "--policies": Flag(_policy_good, _policy_bad),
    "--schedules": _int(["1", "3"], ["0", "-1"]),
    "--segments": _int(["1", "8"], ["0", "-2"]),
    "--robots": _int(["0", "2"], ["-1"]),
    "--contact": Flag(_pick(["virtual", "rollers"]), _pick(["nosuch"])),
    "--workers": _int(["1", "2"], ["0", "-1"]),
    "--out": Flag(_out_folder, _out_bad),
}, heavy=True, stubs=[(varied, "run")])

REWARD_CHECK = Command(reward_check.main, {
    "--env": Flag(_pick(["ODD-v1", "ODD-v0"]), _pick(["nosuch", "", "CartPole-v1"])),
    "--controllers": Flag(_pick(list(reward_check.CONTROLLERS)), _pick(["nosuch"])),
    "--schedules": _int(["2", "3"], ["1", "0"]),
    "--segments": _int(["1", "8"], ["0"]),
    "--robots": _int(["0", "1"], ["-1"]),
    "--workers": _int(["1", "2"], ["0"]),
    "--out": Flag(_out_folder, _out_bad),
}, heavy=True, stubs=[(reward_check, "parallel_map")])


REPORT = ROOT / "reports/benchmark"
REPORT_FILES: dict[str, Path | None] = {n: REPORT / n for n in ("report.md", "summary.csv", "results.csv", "push.csv",
                                                                 "paper_checks.csv")}


def _folder_flag(name: str, contents: dict[str, Path | None], required: tuple[str, ...], junk: str) -> Flag:
    """A flag naming a folder of ``contents``: good, one copy per case (made once); bad, a copy with one file junk or
    left out (certainly invalid only for one in ``required``), a missing path or a junk file."""

    def good(files: Files) -> str:
        if name not in files.__dict__:
            setattr(files, name, files.folder(dict(contents), corrupt=False))
        return files.use(getattr(files, name))

    def bad(files: Files) -> str:
        r = files.rng.random()
        if r < 0.7:
            return files.use(files.folder(dict(contents), corrupt=True, required=required))
        return str(files.missing()) if r < 0.85 else files.use(files.junk(junk))

    return Flag(good, bad)


def _readme_good(files: Files) -> str:
    return files.use(files.copy(ROOT / "README.md"))


def _readme_bad(files: Files) -> str:
    r = files.rng.random()
    return files.use(files.junk(".md")) if r < 0.8 else (str(files.missing(".md")) if r < 0.9
                                                         else str(files.root / "in"))


TIMINGS_FILES: dict[str, Path | None] = {p.name: p for p in sorted((ROOT / "reports/timings").glob("*.json"))}


README = Command(readme.main, {
    "--report": _folder_flag("report", REPORT_FILES, ("report.md", "summary.csv"), ".md"),
    "--timings": _folder_flag("timings", TIMINGS_FILES, (), ".json"),
    "--readme": Flag(_readme_good, _readme_bad),
    "--check": Flag(None),
}, heavy=False, always=("--report", "--timings", "--readme"), ok_codes=(0, 1), rewrites="--readme")

ABL = ROOT / "reports/rl_ablation"
ABL_FILES = {"summary.csv": ABL / "summary.csv", "push.csv": ABL / "push.csv"}
ABL_POLICIES = [f"out/ablation/{n}.onnx" for n in ("rl_s1", "rl_s2", "rl_s3", "clone_s1")]  # the benchmark named them


def _bench_good(files: Files) -> str:
    return files.use(files.folder(dict(ABL_FILES), corrupt=False))


def _bench_bad(files: Files) -> str:
    r = files.rng.random()
    if r < 0.7:
        return files.use(files.folder(dict(ABL_FILES), corrupt=True, required=("summary.csv",)))
    return str(files.missing()) if r < 0.85 else files.use(files.junk(".csv"))


def _group_good(files: Files) -> str:
    return "g=" + ",".join(files.rng.sample(ABL_POLICIES, files.rng.randrange(1, 4)))


def _curve_good(files: Files) -> str:
    return "c=" + files.use(files.copy(ABL / "curve_rl_s1.csv"))


def _curve_bad(files: Files) -> str:
    r = files.rng.random()
    if r < 0.6:
        return "c=" + files.use(files.junk(".csv"))
    return files.rng.choice(["x", "c=" + str(files.missing(".csv")), "=", "c="])


ABLATION = Command(ablation.main, {
    "--group": Flag(_group_good, _pick(["x", "=a", "a=", "a=,", "a=nosuch", f"a={ABL_POLICIES[0]},nosuch"])),
    "--baseline": Flag(_pick(["pid"]), _pick(["nosuch", ""])),
    "--also": Flag(_pick(["lqr", ""]), _pick(["nosuch"])),
    "--curves": Flag(_curve_good, _curve_bad),
}, heavy=False, prefix=lambda files: _either(files, _bench_good, _bench_bad, 1),
    always=("--group",), outputs=("ablation.md", "curves.png"))


def _run_good(files: Files) -> str:
    return files.use(files.folder({"curve.csv": ABL / "curve_rl_s1.csv",
                                   "config.yaml": ROOT / "train/configs/ppo.yaml"}, corrupt=False))


def _run_bad(files: Files) -> str:
    r = files.rng.random()
    if r < 0.75:
        return files.use(files.folder({"curve.csv": ABL / "curve_rl_s1.csv",
                                       "config.yaml": ROOT / "train/configs/ppo.yaml"}, corrupt=True,
                                      required=("curve.csv",)))
    return str(files.missing()) if r < 0.9 else files.use(files.junk(".csv"))


def _png_bad(files: Files) -> str:
    """Onto an input (a run's curve.csv), a folder, or a folder that does not exist."""
    ins = [p for p in files.case_inputs if p.is_file()]
    r = files.rng.random()
    if ins and r < 0.5:
        return str(files.rng.choice(ins))
    return str(files.root / "in")


def _either(files: Files, good: Value, bad: Value, n: int) -> tuple[list[str], bool]:
    """``n`` positional arguments, each valid or invalid."""
    out, invalid = [], False
    for _ in range(n):
        use_bad = files.rng.random() < 0.4
        files.uncertain = False
        out.append((bad if use_bad else good)(files))
        invalid |= use_bad and not files.uncertain
    return out, invalid


CURVES = Command(curves.main, {
    "--png": Flag(lambda f: str(f.root / "out" / f"p{f.rng.randrange(10**6)}.png"), _png_bad),
    "--pid-lin-rmse": Flag(_pick(["0.05", "0"]), _pick(["nan", "inf", "-1", "x"])),
    "--title": Flag(_pick(["t", "é", ""])),
}, heavy=False, prefix=lambda files: _either(files, _run_good, _run_bad, files.rng.choice([1, 1, 2])),
    always=("--png",))


# ------------------------------------------------------------------------------------------------
# A case
# ------------------------------------------------------------------------------------------------
def _case(cmd: Command, files: Files) -> tuple[list[str], bool]:
    """The arguments of one case and whether one of them is invalid."""
    rng = files.rng
    files.case_inputs = []
    prefix, invalid = cmd.prefix(files)
    flags = cmd.flags
    if cmd is SYSID:
        flags = {"fit": SYSID_FIT, "roundtrip": SYSID_ROUNDTRIP, "runs": {}}[prefix[0]]
    rest = sorted(n for n in flags if n not in cmd.always)
    names = list(cmd.always) + rng.sample(rest, min(len(rest), rng.randrange(0, 4)))
    if cmd is SYSID and prefix[0] == "fit":
        names = ["--log", *[n for n in names if n != "--log"]]
    args: list[str] = list(prefix)
    for name in names:
        flag = flags[name]
        use_bad = flag.bad is not None and (flag.good is None or rng.random() < 0.4)
        args.append(name)
        if flag.good is None and flag.bad is None:
            continue
        files.uncertain = False
        args.append((flag.bad if use_bad else flag.good)(files))  # type: ignore[misc]
        invalid |= use_bad and not files.uncertain
    if cmd.heavy and prefix != ["runs"]:  # a heavy command's case holds a value that is certainly invalid
        choice = [n for n in flags if flags[n].bad is not None]
        for _ in range(20 if choice and not invalid else 0):
            name = rng.choice(choice)
            files.uncertain = False
            value = flags[name].bad(files)  # type: ignore[misc]
            if not files.uncertain:
                args += [name, value]
                invalid = True
                break
        if not invalid:
            args.append("--nosuch")
            invalid = True
    if rng.random() < 0.08:  # an unknown option or a stray word
        args.insert(rng.randrange(len(prefix), len(args) + 1), rng.choice(["--nosuch", "-x"]))
        invalid = True
    if cmd.rewrites in args and "--check" not in args:  # its output: no input to keep
        out = Path(args[args.index(cmd.rewrites) + 1])
        files.case_inputs = [p for p in files.case_inputs if p != out]
    return args, invalid


def _run(cmd: Command, args: list[str], invalid: bool, files: Files) -> int:
    before = files.digests(cmd.outputs)
    out, err = io.StringIO(), io.StringIO()
    with bounded(args, CASE_TIMEOUT_S):
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    code = cmd.main(args)
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else 2
        except _Reached:
            pytest.fail(f"{cmd.main.__module__}.main({args!r}) would start its work: an invalid value got through")
        except TimeoutError:
            raise
        except BaseException as exc:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{cmd.main.__module__}.main({args!r}) raised {type(exc).__name__}: {exc}\n"
                        f"{traceback.format_exc()}\n{err.getvalue()}")
    e = err.getvalue()
    assert "Traceback" not in e, (args, e)
    if code == 2:
        lines = [ln for ln in e.splitlines() if ln.strip()]
        message = [ln for ln in lines if not (ln.startswith("usage:") or ln.startswith(" "))]
        assert len(message) == 1, f"{args!r}: a refusal must be one line (after argparse's usage): {e!r}"
    else:
        assert not invalid, f"{args!r}: an invalid value accepted (exit {code}): {e}"
        assert code in cmd.ok_codes, (args, code, e)
    assert files.digests(cmd.outputs) == before, f"an input was modified by {args!r}"
    return code


def _no_wall_s(files: Files) -> str:
    d = files.folder({"config.yaml": ROOT / "train/configs/ppo.yaml"}, corrupt=False)
    (d / "curve.csv").write_text("a,b\n1,2\n")
    return files.use(d)


def _run_and_its_config(files: Files) -> list[str]:
    run = _run_good(files)
    return [run, _run_good(files), "--png", str(Path(run) / "config.yaml")]


#: What the fuzzer found (CHANGELOG, issue 19), each an invalid case run before the random ones: a traceback or an
#: accepted nonsense value before the fix.
REGRESSIONS: dict[str, list[Callable[[Files], list[str]]]] = {
    "ablation": [lambda f: [_bench_good(f), "--group", "a=,"],  # IndexError
                 lambda f: [_bench_good(f), "--group", _group_good(f), "--curves", "c=" + str(f.missing(".csv"))]],
    "benchmark": [lambda f: ["--scenarios", "all,nosuch"], lambda f: ["--robust-scenarios", ","],
                  lambda f: ["--seed", "-1"], lambda f: ["--workers", "0"], lambda f: ["--slots", "0"],
                  lambda f: ["--out", _out_bad(f)]],
    "curves": [lambda f: [_no_wall_s(f), "--png", str(f.root / "out" / "k.png")],  # KeyError: 'wall_s'
               _run_and_its_config,  # matplotlib's ValueError, and a run's file overwritten
               lambda f: [_run_good(f), "--png", str(f.root / "out" / "k.png"), "--pid-lin-rmse", "nan"]],
    "reward_check": [lambda f: ["--env", "CartPole-v1"], lambda f: ["--out", _out_bad(f)]],
    "sysid": [lambda f: ["roundtrip", "--max-iter", "0"], lambda f: ["roundtrip", "--out", _out_bad(f)],
              lambda f: ["fit", "--log", _log_bad(f), "--fields", "nosuch"]],
    "train": [lambda f: ["--resume", _train_resume_good(f), "--out", _out_folder(f)],
              lambda f: ["--config", _train_config_good(f), "--out", _out_bad(f)],
              lambda f: ["--config", _train_config_good(f), "--set", "env.config.policy_dt=1e300"]],
    "varied": [lambda f: ["--policies", ""], lambda f: ["--policies", f.use(f.junk(".onnx"))],
               lambda f: ["--segments", "0"], lambda f: ["--workers", "0"], lambda f: ["--out", _out_bad(f)]],
}

COMMANDS = {"train": TRAIN, "sysid": SYSID, "benchmark": BENCH, "varied": VARIED, "reward_check": REWARD_CHECK,
            "readme": README, "ablation": ABLATION, "curves": CURVES}


@pytest.fixture(scope="module")
def repo_unchanged():
    before = _repo_state()
    yield
    after = _repo_state()
    changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
    assert not changed, f"files outside tmp_path changed: {changed[:10]}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_fuzz_command_line(name, tmp_path, monkeypatch, repo_unchanged):
    cmd = COMMANDS[name]
    for module, attr in cmd.stubs:
        monkeypatch.setattr(module, attr, _stub)
    monkeypatch.chdir(tmp_path)  # a relative default output lands here
    rng = random.Random(f"issue-19-{name}")
    files = Files(tmp_path, rng)
    for make in REGRESSIONS.get(name, []):
        files.case_inputs = []
        assert _run(cmd, make(files), True, files) == 2
    codes = []
    for _ in range(CASES):
        args, invalid = _case(cmd, files)
        codes.append(_run(cmd, args, invalid, files))
    assert codes.count(2) >= CASES // 4, codes  # the generator reaches the refusals
    if not cmd.heavy:
        assert any(c != 2 for c in codes), codes  # and, where it may, the work
