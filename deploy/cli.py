"""``python -m deploy``: the ODD robot runtime on the robot (see ``docs/deploy.md``)::

    python -m deploy --interface socketcan --channel can0 --dry-run                     # read and print, never send
    python -m deploy --interface socketcan --channel can0 --calibrate calib.json --d-ref 0.32
    python -m deploy --interface socketcan --channel can0 --policy PATH --calibration calib.json --log run.csv

The same command line against the simulated robot is ``python -m simrobot.run`` (the simulation side builds its
:class:`Target` and calls :func:`run`; this module never imports it, nor MuJoCo, numba, Gymnasium or torch).

Exit status: 0 when the run ended without a fault or fallback, 1 after a fault (zero current), 3 when it ended
DEGRADED (the fallback balancer kept the robot up), 2 for a refused start (bad arguments, a policy, parameter or
calibration file that does not fit, no bus). Every refusal is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any

import can

import odd_gym
import policies
from deploy.budgets import friction_current, hold_current
from deploy.calibration import Calibration, compute_calibration, parse_esc_signs
from deploy.faults import FaultSpec, FaultyBus
from deploy.rt import fifo_granted, pin_cpu, realtime_setup
from deploy.runtime import (
    RealClock,
    RobotLike,
    Runtime,
    RuntimeConfig,
    check_fallback,
    events_path,
    print_status,
)
from deploy.supervisor import FAULT_NAMES, Limits
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams

SIM_COMMAND = "python -m simrobot.run"
#: s: the longest ``--seconds``: a day (for longer, give no ``--seconds`` on the robot and stop with Ctrl-C).
MAX_SECONDS = 86400.0
#: the largest ``--seed`` (numpy's and Python's generators take any whole number >= 0; 63 bits keep it printable).
MAX_SEED = 2**63 - 1
#: The project's package folders: no output (``--log``, ``--summary``, ``--calibrate``) may land inside them (the
#: shipped policies, gains and robot parameters are inputs of every run).
PACKAGE_DIRS = (*(Path(str(m.__file__)).resolve().parent for m in (policies, odd_gym)),
                Path(__file__).resolve().parent)


class Refused(Exception):
    """A start refused with one line (exit 2)."""


def finite_float(name: str, lo: float | None = None, hi: float | None = None):
    """argparse type: a finite float (>= ``lo``, <= ``hi``)."""

    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} needs a number, got {text!r}") from None
        if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = (f" in [{lo:g}, {hi:g}]" if lo is not None and hi is not None
                   else f" >= {lo:g}" if lo is not None else f" <= {hi:g}" if hi is not None else "")
            raise argparse.ArgumentTypeError(f"{name} needs a finite number{rng}, got {text!r}")
        return v

    return conv


def whole_number(name: str, lo: int, hi: int):
    """argparse type: a whole number in [``lo``, ``hi``]."""

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} needs a whole number, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} needs a whole number in [{lo}, {hi}], got {text!r}")
        return v

    return conv


class OneLineParser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block): ``error: ... (python -m deploy --help)``."""

    def error(self, message: str):
        self.exit(2, f"error: {message} ({self.prog} --help)\n")


_Parser = OneLineParser


def build_parser(prog: str = "python -m deploy", description: str = "ODD robot runtime (docs/deploy.md)"
                 ) -> argparse.ArgumentParser:
    """The runtime's options (every target's); the simulation side adds its own (``simrobot.run``)."""
    ap = _Parser(prog=prog, description=description)
    ap.add_argument("--policy", default="pid", help="a name or path, as policies.make takes")
    ap.add_argument("--fallback", default="pid",
                    help="the fallback balancer, a name policies.make takes (numpy; default pid)")
    ap.add_argument("--params", default=None, help="robot parameters YAML (default: the package's)")
    ap.add_argument("--seconds", type=finite_float("--seconds", 0.0, MAX_SECONDS), default=None,
                    help="run length, at most a day (default: until Ctrl-C on the robot, 10 s in simulation)")
    ap.add_argument("--log", default=None, help="CSV log of every cycle (+ LOG.events.csv: every event)")
    ap.add_argument("--summary", default=None, help="write a JSON summary of the run here (benchmarks)")
    ap.add_argument("--dry-run", action="store_true", help="read, decode and print; never send a frame")
    ap.add_argument("--print-every", type=finite_float("--print-every", 0.0, MAX_SECONDS), default=None,
                    help="s between status lines (default 0.5 in dry-run)")
    ap.add_argument("--quiet", action="store_true", help="no console line per event")
    ap.add_argument("--calibration", default=None, help="calibration JSON to apply")
    ap.add_argument("--calibrate", default=None, metavar="FILE",
                    help="collect --seconds (default 3) of readings in dry-run mode and save a calibration")
    ap.add_argument("--d-ref", type=finite_float("--d-ref", 0.0), default=None,
                    help="--calibrate: true spacing d (m) during calibration")
    ap.add_argument("--esc-signs", default="1,1,1,1", help="--calibrate: +-1 per ESC (-1 = mirror-mounted motor)")
    ap.add_argument("--current-limit", type=finite_float("--current-limit"), default=None,
                    help="A, <= 20 (default params.max_current)")
    ap.add_argument("--realtime", action="store_true", help=argparse.SUPPRESS)  # the default now; kept working
    ap.add_argument("--no-realtime", action="store_true",
                    help="do not ask for SCHED_FIFO / mlockall / CPU pinning (asked by default in real time)")
    ap.add_argument("--inject", default=None, help="faults on the runtime's bus, e.g. drop=0.05,jitter=0.002")
    ap.add_argument("--seed", type=whole_number("--seed", 0, MAX_SEED), default=0,
                    help="random seed of --inject (and of the simulated robot), >= 0")
    return ap


def _robot_parser() -> argparse.ArgumentParser:
    ap = build_parser()
    bus = ap.add_argument_group("bus")
    bus.add_argument("--interface", default=None, help="python-can interface on the robot (socketcan)")
    bus.add_argument("--channel", default=None, help="python-can channel (can0)")
    for moved in ("--sim", "--sim-thread", "--sim-process"):  # the simulated robot's command is the sim side's now
        bus.add_argument(moved, action="store_true", help=argparse.SUPPRESS)
    return ap


def _identity(path: str | os.PathLike) -> tuple:
    """What makes two paths the same file: (device, inode) of an existing file, else the resolved path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", str(Path(path).resolve()))


def policy_files(policy: Any) -> list[Path]:
    """The files a policy object was loaded from (a learned policy's ``path`` and its metadata JSON beside it)."""
    p = getattr(policy, "path", None)
    if not isinstance(p, (str, os.PathLike)):
        return []
    p = Path(p)
    return [p, p.with_suffix(".json")]


def check_files(outputs: dict[str, str | None], inputs: dict[str, Any]) -> None:
    """Refuse (:class:`Refused`, before anything runs or is written) an output that would lose a file or be lost
    itself: an output equal to an input (the same resolved path or inode: a hard link counts) or to another
    output, one inside the project's package folders (:data:`PACKAGE_DIRS`), one whose folder does not exist or
    cannot be written, one that is a folder. ``outputs``/``inputs``: {what (an option), path or None}."""
    outs = {k: v for k, v in outputs.items() if v}
    ins = {k: v for k, v in inputs.items() if v}
    seen: dict[tuple, str] = {}
    for what, path in ins.items():
        seen.setdefault(_identity(path), what)
    for what, path in outs.items():
        ident = _identity(path)
        if ident in seen:
            raise Refused(f"{what} {path} is the same file as {seen[ident]}: it would be overwritten (choose another "
                          "file)")
        seen[ident] = f"{what} {path}"
        full = Path(path).resolve()
        for pkg in PACKAGE_DIRS:
            if full.is_relative_to(pkg):
                raise Refused(f"{what} {path} lies inside the package folder {pkg}: it would overwrite the "
                              "package's own files (write it elsewhere)")
        if full.is_dir():
            raise Refused(f"{what} {path} is a folder, not a file")
        parent = full.parent
        if not parent.is_dir():
            raise Refused(f"{what} {path}: the folder {parent} does not exist (create it first)")
        if not os.access(parent, os.W_OK | os.X_OK) or (full.exists() and not os.access(full, os.W_OK)):
            raise Refused(f"{what} {path}: not writable")


def load_params(path: str | None) -> RobotParams:
    if path is None:
        return RobotParams.default()
    if not os.path.isfile(path):
        raise Refused(f"--params {path}: no such file")
    try:
        return RobotParams.from_yaml(path)
    except Exception as exc:  # noqa: BLE001 - YAML errors, InvalidParamsError, wrong types: one line
        text = " ".join(str(exc).split())
        raise Refused(f"--params {path}: {type(exc).__name__}: {text}") from None


def _open_bus(interface: str, channel: str | None):
    kw: dict[str, Any] = {"interface": interface, "receive_own_messages": False}
    if channel:
        kw["channel"] = channel
    try:
        return can.Bus(**kw)
    except Exception as exc:  # noqa: BLE001 - unknown interface, no such device, missing driver: one line
        text = " ".join(str(exc).split()) or type(exc).__name__
        known = ""
        if "interface" in text.lower() and "not" in text.lower():
            known = f" (python-can interfaces: {', '.join(sorted(can.interfaces.VALID_INTERFACES))})"
        raise Refused(f"cannot open CAN interface {interface!r}"
                      f"{f' channel {channel!r}' if channel else ''}: {text}{known}") from None


# =============================================================================================
# What the runtime runs against
# =============================================================================================
class Target:
    """What the runtime runs against: a bus and its clock, set up by :meth:`open` after the runtime's options are
    checked; ``simulated`` targets (``simrobot.run``) arm on ``--arm``, default to 10 s and count a run that never
    armed as a failure. The robot's target is :class:`RobotTarget`."""

    simulated = False
    default_seconds: float | None = None
    #: the clock is the wall clock (SCHED_FIFO, mlockall and pinning are asked for unless ``--no-realtime``)
    real_time = True
    #: the CPU to pin the runtime to under SCHED_FIFO (None: no pinning)
    runtime_cpu: int | None = None
    #: why :meth:`start` returned False (one line; the refusal says it)
    start_error: str = ""

    def open(self, a: argparse.Namespace, params: RobotParams, limits: Limits, seconds: float | None,
             realtime: bool) -> tuple[Any, Any]:
        """``(bus, clock)`` for the run (raise :class:`Refused` with one line if there is none)."""
        raise NotImplementedError

    def launch(self) -> None:
        """Once the runtime is built, before this process asks for SCHED_FIFO."""

    def start(self) -> bool:
        """Just before the loop starts; False: the target did not come up (a refused start)."""
        return True

    def finish(self) -> dict:
        """After the loop (always): release the bus; what the target has to say about the run (JSON)."""
        return {}

    def close(self) -> None:
        """A start refused after :meth:`open`: release everything."""


class RobotTarget(Target):
    """The robot: a python-can bus (``--interface`` / ``--channel``) on the real clock."""

    def open(self, a, params, limits, seconds, realtime):
        self.bus = _open_bus(a.interface, a.channel)
        return self.bus, RealClock()

    def finish(self) -> dict:
        self.bus.shutdown()
        return {}

    def close(self) -> None:
        self.bus.shutdown()


# =============================================================================================
# The run
# =============================================================================================
def main(argv: list[str] | None = None) -> int:
    try:
        a = _robot_parser().parse_args(argv)
        if a.sim or a.sim_thread or a.sim_process:
            raise Refused(f"the simulated robot is the simulation side's: {SIM_COMMAND} [options] "
                          "(same options, without --sim)")
        if not a.interface:
            raise Refused(f"give --interface (and --channel) for the robot; the simulated robot: {SIM_COMMAND}")
        return run(a, RobotTarget())
    except Refused as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def run(a: argparse.Namespace, target: Target) -> int:
    """Check the options, build the runtime against ``target``, run it, report; the exit status (module
    docstring). A refused start raises :class:`Refused`."""
    sim = target.simulated
    params = load_params(a.params)
    seconds = a.seconds
    if seconds is None:
        seconds = 3.0 if a.calibrate else target.default_seconds
    dry = a.dry_run or bool(a.calibrate)
    signs = None
    if a.calibrate:
        try:
            signs = parse_esc_signs(a.esc_signs)
        except ValueError as exc:
            raise Refused(f"--esc-signs: {exc}") from None
        if a.calibration:
            raise Refused("--calibrate collects raw readings: give no --calibration with it")
        if a.d_ref is not None and not params.d_min <= a.d_ref <= params.d_max:
            raise Refused(f"--d-ref {a.d_ref} m lies outside the slides' range [d_min, d_max] = [{params.d_min}, "
                          f"{params.d_max}] m (measure d in metres)")
    elif a.d_ref is not None:
        raise Refused("--d-ref is the spacing during --calibrate: give --calibrate FILE with it")
    if a.calibration and not os.path.isfile(a.calibration):
        raise Refused(f"--calibration {a.calibration}: no such file")
    try:
        cal = Calibration.load(a.calibration, params.digest(), params) if a.calibration else None
    except (PolicyMismatchError, ValueError, OSError) as exc:
        raise Refused(f"refused: {exc}") from None
    if a.current_limit is not None:
        i_min = friction_current(params)
        if not a.current_limit > i_min:
            raise Refused(f"--current-limit {a.current_limit:g} A cannot turn a wheel: it must exceed the "
                          f"{i_min:.2f} A that overcome the gearbox friction (motor_coulomb_friction / "
                          "torque_constant)")
    try:
        limits = Limits.for_params(params, **({} if a.current_limit is None else {"current_limit": a.current_limit}))
    except ValueError as exc:
        raise Refused(str(exc)) from None
    if a.current_limit is not None and a.current_limit < hold_current(params):
        print(f"note: --current-limit {a.current_limit:g} A is below the {hold_current(params):.1f} A the four motors "
              "need to hold the robot at 0.6 rad of tilt: for the wheels-off bring-up, not for balancing",
              file=sys.stderr)
    spec = None
    if a.inject:
        try:
            spec = FaultSpec.parse(a.inject)
        except ValueError as exc:
            raise Refused(str(exc)) from None
    cfg = RuntimeConfig(limits=limits, dry_run=dry, auto_arm=bool(getattr(a, "arm", False)) and sim,
                        require_cmd_input=True, fallback=a.fallback, console=not a.quiet)
    try:
        policy = policies.make(a.policy, RobotLike(params, cfg.policy_dt))
        cfg.action_mode = getattr(policy, "action_mode", cfg.action_mode)
        if cfg.action_mode not in ("speed", "current"):
            raise PolicyMismatchError(f"policy action mode {cfg.action_mode!r} is not supported by the runtime")
    except (PolicyMismatchError, ValueError, OSError, TypeError) as exc:
        raise Refused(f"refused: policy {a.policy!r}: {exc}") from None
    try:  # the fallback before the bus: what it is decides whether the robot may arm at all
        fallback = policies.make(a.fallback, RobotLike(params, cfg.policy_dt))
        check_fallback(fallback, params)
    except (PolicyMismatchError, ValueError, OSError, TypeError) as exc:
        raise Refused(f"refused: fallback balancer {a.fallback!r}: {exc}") from None
    inputs: dict[str, Any] = {"--params": a.params, "--calibration": a.calibration}
    for opt, pol in (("--policy", policy), ("--fallback", fallback)):
        for k, f in enumerate(policy_files(pol)):
            inputs[opt if k == 0 else f"the {opt}'s metadata"] = str(f)
    check_files({"--log": a.log, "--log's events file": str(events_path(a.log)) if a.log else None,
                 "--summary": a.summary, "--calibrate": a.calibrate}, inputs)

    realtime = not a.no_realtime and target.real_time
    bus, clock = target.open(a, params, limits, seconds, realtime)
    if spec is not None:
        bus = FaultyBus(bus, spec, clock, seed=a.seed)

    samples: dict[str, list] = {"tilt": [], "gyro": [], "d": [], "angles": []}
    printer = None
    every = a.print_every if a.print_every is not None else (0.5 if dry else None)
    status = print_status(every) if every else None

    def _printer(rt, t):
        if status is not None:
            status(rt, t)
        if a.calibrate and rt.cycle % 5 == 0:
            st = rt.state
            if not st.stale(t):
                samples["tilt"].append(list(st.tilt))
                samples["gyro"].append(list(st.gyro))
                samples["d"].append(st.spacing)
                samples["angles"].append(list(st.esc_angle))

    if status is not None or a.calibrate:
        printer = _printer

    try:
        rt = Runtime(bus, policy, params, cfg, clock=clock, calibration=cal, log_path=a.log, printer=printer,
                     fallback=fallback)
    except (PolicyMismatchError, ValueError, OSError) as exc:
        target.close()
        raise Refused(f"refused: {exc}") from None
    target.launch()  # a simulated robot's process: under the normal scheduler, it asks for its own priority
    notes = realtime_setup(80) if realtime else []
    if target.runtime_cpu is not None and fifo_granted():  # the child pins itself only if it got SCHED_FIFO too
        notes += pin_cpu(target.runtime_cpu)
    for note in notes:
        warnings.warn(note, stacklevel=1)
    if not target.start():
        target.close()
        raise Refused(f"the simulated robot's process did not start: {target.start_error or 'no reason given'}")
    try:
        res = rt.run(seconds=seconds)
    except KeyboardInterrupt:
        res = rt.result()
    finally:
        sim_summary = target.finish()

    if a.calibrate:
        try:
            c = compute_calibration(samples, a.d_ref, params.digest(), signs or (1, 1, 1, 1), params)
        except ValueError as exc:
            print(f"calibration failed: {exc}", file=sys.stderr)
            return 1
        try:
            c.save(a.calibrate)
        except OSError as exc:  # checked before the run; the folder went away since: keep the readings
            print(f"error: calibration not saved to {a.calibrate} ({exc.strerror or exc}); its values: "
                  f"{json.dumps(asdict(c))}", file=sys.stderr)
            return 1
        print(f"calibration saved to {a.calibrate}: tilt offset {c.tilt_offset}, gyro bias {c.gyro_bias}, "
              f"draw-wire offset {c.draw_wire_offset:+.5f} m, encoder offsets {c.encoder_offsets}")
        return 0
    pst = res.period_stats
    print(f"cycles {res.cycles}, overruns {res.overruns} (missed {res.missed}, latest {res.late_max_ms:.2f} ms), "
          f"armed at {res.armed_at - res.t_start:.3f} s, "
          f"period p99 |dev| {pst.get('period_p99_dev_ms', float('nan')):.3f} ms, "
          f"frames {res.counters['frames']}, sent {res.counters['sent']}, foreign {res.counters['foreign']}, "
          f"malformed {res.counters['malformed']}, bus errors "
          f"{res.counters['recv_errors'] + res.counters['error_frames']}, gaps "
          f"{sum(res.gaps.values())}, SCHED_FIFO {'yes' if fifo_granted() else 'no'}")
    if sim_summary.get("released"):
        print(f"simulated robot: max |pitch| {sim_summary['max_pitch']:.4f} rad, final |pitch| "
              f"{sim_summary['final_pitch']:.4f} rad, {'FELL' if sim_summary['fell'] else 'upright'}, "
              f"frames over the limit {sim_summary['over_limit']}")
    code = 0
    if res.fault:
        print(f"FAULT {FAULT_NAMES.get(res.fault, res.fault)} at {res.fault_time - res.t_start:.3f} s: "
              f"{res.fault_detail}")
        code = 1
    elif res.degraded:
        print(f"DEGRADED {res.degraded_name} at {res.degraded_time - res.t_start:.3f} s: {res.degraded_detail} "
              f"(the fallback balancer kept control)")
        code = 3
    elif not dry and sim and res.armed_at != res.armed_at:  # never armed
        print("run ended without arming", file=sys.stderr)
        code = 1
    if a.summary:
        try:
            _write_summary(a.summary, {
                "exit": code, "state": res.state, "fault": res.fault_name, "degraded": res.degraded_name,
                "armed_at": res.armed_at - res.t_start, "cycles": res.cycles, "overruns": res.overruns,
                "missed": res.missed, "late_max_ms": res.late_max_ms, "gaps": res.gaps, **pst,
                "fifo": fifo_granted(), "policy_cpu_us": res.policy_cpu_us, "sim": sim_summary,
                "events": [[round(t - res.t_start, 6), e] for t, e in res.events[:50]],
                "runtime_imported_mujoco": "mujoco" in sys.modules})
        except OSError as exc:  # checked before the run; the folder went away since
            print(f"error: --summary {a.summary} not written ({exc.strerror or exc})", file=sys.stderr)
    return code


def _write_summary(path: str, summary: dict) -> None:
    with open(path, "w") as f:
        json.dump(summary, f)


__all__ = ["Refused", "Target", "RobotTarget", "build_parser", "check_files", "finite_float", "load_params", "main",
           "policy_files", "run", "whole_number"]
