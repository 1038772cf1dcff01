"""How long the README's commands take, measured by running them: ``reports/timings/<name>.json``.

``python -m eval.timings measure NAME ...`` runs each named command of :data:`COMMANDS` (from the repository
root, as a user types it) and records what it took: the wall clock, the machine's 1-minute load average at the
start and at the end over its CPUs, what ran beside it (nothing of ours, or one CPU-bound process started for
the measurement: ``python3 -c "while True: pass"``), the date, the commit and the machine; it prints one line per
command. A command that writes a ``pipeline.json`` (``./odd pipeline``) has its phases' times recorded too.
``python -m eval.timings list`` shows the commands; ``python -m eval.readme`` renders the README's timings table
from the records (``--check`` fails when the README disagrees with them; tests/test_readme_results.py).

Times on a shared 2-core VM vary by +-30 % from hour to hour (docs/benchmark.md); the records say when and with
which load they were taken, so a reader can judge them.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
#: Where the records live (committed).
DEFAULT_DIR = ROOT / "reports" / "timings"
#: The scratch folder the measured commands write their outputs into.
SCRATCH = "out/timings"
FORMAT = "odd-timing-v1"
#: What ran beside a measured command.
QUIET = "quiet"
BUSY = "one CPU-bound process"
#: The CPU-bound process a :data:`BUSY` measurement runs beside the command.
HOG = (sys.executable, "-c", "while True: pass")


@dataclass(frozen=True)
class Measured:
    """A command the README states a time for: ``argv`` as typed from the repository root, ``beside``
    (:data:`QUIET` or :data:`BUSY`), and what it is, in the README's words."""

    argv: tuple[str, ...]
    what: str
    beside: str = QUIET

    @property
    def command(self) -> str:
        return " ".join(self.argv)


#: The commands whose time the README gives (``{out}``: a scratch folder for the command's output).
COMMANDS: dict[str, Measured] = {
    # the committed report itself: its time is measured as it is regenerated
    "benchmark": Measured(("./odd", "benchmark", "--no-progress", "--out", "reports/benchmark"),
                          "the benchmark: PID, LQR and learned, every scenario, 20 robots each, pushes"),
    "benchmark_busy": Measured(("./odd", "benchmark", "--no-progress", "--out", "{out}"),
                               "the same, one CPU-bound process beside it", BUSY),
    "benchmark_quick": Measured(("./odd", "benchmark", "--quick", "--no-progress", "--out", "{out}"),
                                "the benchmark's smoke run (3 robots per scenario, a coarse push test)"),
    "pipeline": Measured(("./odd", "pipeline", "--config", "train/configs/e2e.yaml", "--out", "{out}"),
                         "train the shipped config, export, benchmark beside the PID and the shipped policy"),
    "test": Measured(("./odd", "test"), "ruff, mypy and the default test suite"),
    "integration": Measured(("./odd", "integration"), "the subprocess, training and end-to-end tests"),
}


class TimingError(Exception):
    """A record that cannot be read, or a command that cannot be measured: one line."""


@dataclass(frozen=True)
class Timing:
    """One measurement (see the module docstring). Times in s; loads: the 1-minute load average."""

    name: str
    command: str
    what: str
    beside: str
    wall_s: float
    exit_code: int
    load_start: float
    load_end: float
    cpus: int
    date: str
    commit: str
    machine: str
    phases: dict[str, float] = dataclasses.field(default_factory=dict)
    """for ``./odd pipeline``: the wall clock of each phase (its ``pipeline.json``)."""

    def to_json(self) -> str:
        return json.dumps({"format": FORMAT, **dataclasses.asdict(self)}, indent=1) + "\n"

    @classmethod
    def read(cls, path: Path) -> Timing:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise TimingError(f"{path}: cannot read a timing record: {exc}") from exc
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise TimingError(f"{path}: not a timing record (format {FORMAT!r} expected)")
        names = {f.name: f for f in dataclasses.fields(cls)}
        missing = sorted(set(names) - set(data) - {"phases"})
        if missing:
            raise TimingError(f"{path}: missing {', '.join(missing)}")
        kw: dict[str, Any] = {}
        for key, f in names.items():
            if key not in data:
                continue
            value = data[key]
            if f.type in ("float",) and not (isinstance(value, (int, float)) and not isinstance(value, bool)):
                raise TimingError(f"{path}: {key} must be a number, got {value!r}")
            if f.type == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
                raise TimingError(f"{path}: {key} must be an integer, got {value!r}")
            if f.type == "str" and not isinstance(value, str):
                raise TimingError(f"{path}: {key} must be text, got {value!r}")
            kw[key] = value
        phases = kw.get("phases", {})
        if not isinstance(phases, dict) or not all(isinstance(v, (int, float)) for v in phases.values()):
            raise TimingError(f"{path}: phases must map names to seconds")
        if not kw["wall_s"] >= 0:
            raise TimingError(f"{path}: wall_s must be >= 0, got {kw['wall_s']!r}")
        return cls(**kw)


def read_all(folder: Path) -> dict[str, Timing]:
    """Every record in ``folder`` by name (a record's name must be its file's)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TimingError(f"{folder}: no timing records (python -m eval.timings measure NAME writes them)")
    out = {}
    for path in sorted(folder.glob("*.json")):
        t = Timing.read(path)
        if t.name != path.stem:
            raise TimingError(f"{path}: records {t.name!r}, not {path.stem!r}")
        out[t.name] = t
    return out


def _load() -> float:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return float("nan")


def git_commit() -> str:
    """This checkout's short commit, `` (modified)`` when tracked files differ from it; ``unknown`` without git."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (sha + (" (modified)" if dirty else "")) if sha else "unknown"


def machine() -> str:
    """The machine in a few words: CPUs, architecture, CPU model where Linux names it, Python."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = ", " + line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} CPUs {platform.machine()}{model}, Python {platform.python_version()}"


def measure(name: str, spec: Measured, cwd: Path = ROOT, log: Path | None = None) -> Timing:
    """Run ``spec`` in ``cwd`` (its ``{out}`` replaced by ``out/timings/<name>``, emptied first) and time it;
    ``log``: where its output goes (else nowhere)."""
    out = Path(cwd) / SCRATCH / name
    if out.exists() and "{out}" in spec.argv:
        shutil.rmtree(out)
    argv = [a.replace("{out}", f"{SCRATCH}/{name}") for a in spec.argv]
    hog = None
    if spec.beside == BUSY:
        hog = subprocess.Popen(list(HOG))
    commit = git_commit()  # before the run: what ran, whatever is edited meanwhile
    load0 = _load()
    date = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    t0 = time.perf_counter()
    try:
        with open(log, "w") if log is not None else open(os.devnull, "w") as sink:
            rc = subprocess.run(argv, cwd=cwd, stdout=sink, stderr=subprocess.STDOUT).returncode
    except OSError as exc:
        raise TimingError(f"{name}: cannot run {' '.join(argv)}: {exc}") from exc
    finally:
        wall = time.perf_counter() - t0
        load1 = _load()
        if hog is not None:
            hog.kill()
            hog.wait()
    phases: dict[str, float] = {}
    pj = out / "pipeline.json"
    if pj.is_file():
        try:
            rec = json.loads(pj.read_text())
            phases = {str(ph["name"]): round(float(ph["wall_s"]), 1) for ph in rec.get("phases", [])
                      if isinstance(ph, dict) and ph.get("wall_s") is not None}
        except (ValueError, TypeError, AttributeError):
            phases = {}
    return Timing(name=name, command=" ".join(argv), what=spec.what, beside=spec.beside, wall_s=round(wall, 1),
                  exit_code=rc, load_start=load0, load_end=load1, cpus=os.cpu_count() or 0, date=date,
                  commit=commit, machine=machine(), phases=phases)


def summary(t: Timing) -> str:
    """One line: the name, the wall clock, what ran beside it, the load."""
    phases = "".join(f", {k} {v:.0f} s" for k, v in t.phases.items())
    beside = "nothing else of ours" if t.beside == QUIET else t.beside
    return (f"{t.name}: {t.wall_s:.0f} s wall clock{phases} (exit {t.exit_code}), {beside} beside it, "
            f"load average {t.load_start:.1f} at the start, {t.load_end:.1f} at the end on {t.cpus} CPU(s)")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.timings", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    m = sub.add_parser("measure", help="run and time the named commands; write their records")
    m.add_argument("names", nargs="+", help=f"commands: {', '.join(COMMANDS)}, or 'all'")
    m.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="where the records go (default reports/timings)")
    sub.add_parser("list", help="the commands and their records")
    args = ap.parse_args(argv)
    if args.what == "list":
        for name, spec in COMMANDS.items():
            print(f"{name:16s} {spec.command}  ({spec.beside} beside it): {spec.what}")
        return 0
    names = list(COMMANDS) if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in COMMANDS]
    if unknown:
        ap.error(f"unknown command(s) {', '.join(unknown)}; known: {', '.join(COMMANDS)}")
    args.dir.mkdir(parents=True, exist_ok=True)
    worst = 0
    for name in names:
        log = ROOT / SCRATCH / f"{name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        shown = COMMANDS[name].command.replace("{out}", f"{SCRATCH}/{name}")
        print(f"{name}: {shown} ... (output in {log.relative_to(ROOT)})", flush=True)
        try:
            t = measure(name, COMMANDS[name], log=log)
        except TimingError as exc:
            print(f"eval.timings: error: {exc}", file=sys.stderr)
            return 2
        if t.exit_code != 0:
            print(f"{name}: exit {t.exit_code}; no record written (see {log})", file=sys.stderr)
            worst = 1
            continue
        (args.dir / f"{name}.json").write_text(t.to_json())
        print(summary(t), flush=True)
    return worst


if __name__ == "__main__":
    raise SystemExit(main())
