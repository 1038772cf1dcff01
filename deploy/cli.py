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
from typing import Any

import can

import policies
from deploy.calibration import Calibration, compute_calibration, parse_esc_signs
from deploy.faults import FaultSpec, FaultyBus
from deploy.rt import fifo_granted, pin_cpu, realtime_setup
from deploy.runtime import RealClock, RobotLike, Runtime, RuntimeConfig, print_status
from deploy.supervisor import FAULT_NAMES, Limits
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams

SIM_COMMAND = "python -m simrobot.run"


class Refused(Exception):
    """A start refused with one line (exit 2)."""


def finite_float(name: str, lo: float | None = None):
    """argparse type: a finite float (>= ``lo``)."""

    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} needs a number, got {text!r}") from None
        if not math.isfinite(v) or (lo is not None and v < lo):
            raise argparse.ArgumentTypeError(f"{name} needs a finite number{f' >= {lo}' if lo is not None else ''}, "
                                             f"got {text!r}")
        return v

    return conv


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block): ``error: ... (python -m deploy --help)``."""

    def error(self, message: str):
        self.exit(2, f"error: {message} ({self.prog} --help)\n")


def build_parser(prog: str = "python -m deploy", description: str = "ODD robot runtime (docs/deploy.md)"
                 ) -> argparse.ArgumentParser:
    """The runtime's options (every target's); the simulation side adds its own (``simrobot.run``)."""
    ap = _Parser(prog=prog, description=description)
    ap.add_argument("--policy", default="pid", help="a name or path, as policies.make takes")
    ap.add_argument("--fallback", default="pid",
                    help="the fallback balancer, a name policies.make takes (numpy; default pid)")
    ap.add_argument("--params", default=None, help="robot parameters YAML (default: the package's)")
    ap.add_argument("--seconds", type=finite_float("--seconds", 0.0), default=None,
                    help="run length (default: until Ctrl-C on the robot, 10 s in simulation)")
    ap.add_argument("--log", default=None, help="CSV log of every cycle (+ LOG.events.csv: every event)")
    ap.add_argument("--summary", default=None, help="write a JSON summary of the run here (benchmarks)")
    ap.add_argument("--dry-run", action="store_true", help="read, decode and print; never send a frame")
    ap.add_argument("--print-every", type=finite_float("--print-every", 0.0), default=None,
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
    ap.add_argument("--seed", type=int, default=0, help="random seed of --inject (and of the simulated robot)")
    return ap


def _robot_parser() -> argparse.ArgumentParser:
    ap = build_parser()
    bus = ap.add_argument_group("bus")
    bus.add_argument("--interface", default=None, help="python-can interface on the robot (socketcan)")
    bus.add_argument("--channel", default=None, help="python-can channel (can0)")
    for moved in ("--sim", "--sim-thread", "--sim-process"):  # the simulated robot's command is the sim side's now
        bus.add_argument(moved, action="store_true", help=argparse.SUPPRESS)
    return ap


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
    kw = {"interface": interface, "receive_own_messages": False}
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
    try:
        cal = Calibration.load(a.calibration, params.digest()) if a.calibration else None
    except (PolicyMismatchError, ValueError, OSError) as exc:
        raise Refused(f"refused: {exc}") from None
    try:
        limits = Limits.for_params(params, **({} if a.current_limit is None else {"current_limit": a.current_limit}))
    except ValueError as exc:
        raise Refused(str(exc)) from None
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
        rt = Runtime(bus, policy, params, cfg, clock=clock, calibration=cal, log_path=a.log, printer=printer)
    except (PolicyMismatchError, OSError) as exc:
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
        raise Refused("the simulated robot's process did not start (see its error above)")
    try:
        res = rt.run(seconds=seconds)
    except KeyboardInterrupt:
        res = rt.result()
    finally:
        sim_summary = target.finish()

    if a.calibrate:
        try:
            c = compute_calibration(samples, a.d_ref, params.digest(), signs)
        except ValueError as exc:
            print(f"calibration failed: {exc}", file=sys.stderr)
            return 1
        c.save(a.calibrate)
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
        with open(a.summary, "w") as f:
            json.dump({"exit": code, "state": res.state, "fault": res.fault_name, "degraded": res.degraded_name,
                       "armed_at": res.armed_at - res.t_start, "cycles": res.cycles, "overruns": res.overruns,
                       "missed": res.missed, "late_max_ms": res.late_max_ms, "gaps": res.gaps, **pst,
                       "fifo": fifo_granted(), "policy_cpu_us": res.policy_cpu_us, "sim": sim_summary,
                       "events": [[round(t - res.t_start, 6), e] for t, e in res.events[:50]],
                       "runtime_imported_mujoco": "mujoco" in sys.modules}, f)
    return code


__all__ = ["Refused", "Target", "RobotTarget", "build_parser", "finite_float", "load_params", "main", "run"]
