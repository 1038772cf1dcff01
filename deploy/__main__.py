"""``python -m deploy``: the ODD robot runtime (see ``docs/deploy.md``).

Against the simulated robot::

    python -m deploy --sim --policy pid --seconds 10 --log run.csv            # real time, robot in its own process
    python -m deploy --sim --clock virtual --scenario a_square --seconds 22   # deterministic, faster than real time
    python -m deploy --sim --sim-thread --policy pid --seconds 10             # robot in a thread of this process
    python -m deploy --sim --inject drop=0.05,jitter=0.002 --seconds 10       # fault injection

On the robot (SocketCAN)::

    python -m deploy --interface socketcan --channel can0 --dry-run                     # read and print, never send
    python -m deploy --interface socketcan --channel can0 --calibrate calib.json --d-ref 0.32
    python -m deploy --interface socketcan --channel can0 --policy PATH --calibration calib.json --log run.csv

Exit status: 0 when the run ended without a fault or fallback, 1 after a fault (zero current), 3 when it ended
DEGRADED (the fallback balancer kept the robot up), 2 for a refused start (bad arguments, a policy, parameter or
calibration file that does not fit, no bus). Every refusal is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import threading
import warnings

from deploy.calibration import Calibration, compute_calibration, parse_esc_signs
from deploy.faults import FaultSpec, FaultyBus
from deploy.rt import fifo_granted, pin_cpu, realtime_setup, two_cpus
from deploy.runtime import RealClock, RobotLike, Runtime, RuntimeConfig, VirtualClock, print_status
from deploy.supervisor import FAULT_NAMES, Limits
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams

SIM_CHANNEL = "odd-sim"
UDP_GROUP = "239.74.163.2"
SIM_EXTRA = 'pip install ".[sim]"'


class Refused(Exception):
    """A start refused with one line (exit 2)."""


def _finite(name: str, lo: float | None = None):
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


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m deploy", description="ODD robot runtime (docs/deploy.md)")
    src = ap.add_argument_group("bus")
    src.add_argument("--sim", action="store_true",
                     help="run against the simulated robot (needs the sim extra: MuJoCo); real clock: in its own "
                          "process over a pipe bus")
    src.add_argument("--sim-thread", action="store_true",
                     help="--sim with the robot in a thread of this process (python-can virtual bus; shares the GIL)")
    src.add_argument("--sim-process", action="store_true", help=argparse.SUPPRESS)  # the default now; kept working
    src.add_argument("--interface", default=None, help="python-can interface on the robot (socketcan)")
    src.add_argument("--channel", default=None, help="python-can channel (can0)")
    src.add_argument("--clock", choices=["real", "virtual"], default="real",
                     help="--sim only: virtual = deterministic simulated time, as fast as the CPU allows")
    ap.add_argument("--policy", default="pid", help="a name or path, as policies.make takes")
    ap.add_argument("--fallback", default="pid",
                    help="the fallback balancer, a name policies.make takes (numpy; default pid)")
    ap.add_argument("--params", default=None, help="robot parameters YAML (default: the package's)")
    ap.add_argument("--seconds", type=_finite("--seconds", 0.0), default=None,
                    help="run length (default: 10 with --sim, else until Ctrl-C)")
    ap.add_argument("--log", default=None, help="CSV log of every cycle (+ LOG.events.csv: every event)")
    ap.add_argument("--summary", default=None, help="write a JSON summary of the run here (benchmarks)")
    ap.add_argument("--dry-run", action="store_true", help="read, decode and print; never send a frame")
    ap.add_argument("--print-every", type=_finite("--print-every", 0.0), default=None,
                    help="s between status lines (default 0.5 in dry-run)")
    ap.add_argument("--quiet", action="store_true", help="no console line per event")
    ap.add_argument("--calibration", default=None, help="calibration JSON to apply")
    ap.add_argument("--calibrate", default=None, metavar="FILE",
                    help="collect --seconds (default 3) of readings in dry-run mode and save a calibration")
    ap.add_argument("--d-ref", type=_finite("--d-ref", 0.0), default=None,
                    help="--calibrate: true spacing d (m) during calibration")
    ap.add_argument("--esc-signs", default="1,1,1,1", help="--calibrate: +-1 per ESC (-1 = mirror-mounted motor)")
    ap.add_argument("--current-limit", type=_finite("--current-limit"), default=None,
                    help="A, <= 20 (default params.max_current)")
    ap.add_argument("--arm", action="store_true",
                    help="arm without the remote's enable toggle once the checks pass (simulation only)")
    ap.add_argument("--realtime", action="store_true", help=argparse.SUPPRESS)  # the default now; kept working
    ap.add_argument("--no-realtime", action="store_true",
                    help="do not ask for SCHED_FIFO / mlockall / CPU pinning (asked by default in real time)")
    sim = ap.add_argument_group("simulated robot")
    sim.add_argument("--scenario", default=None, help="a scenario name for the operator command (stand, a_square)")
    sim.add_argument("--command", default="0,0,0,0", help="constant operator command xdot,ydot,phidot,ddot")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--init-pitch", type=_finite("--init-pitch"), default=0.0)
    sim.add_argument("--inject", default=None, help="faults on the runtime's bus, e.g. drop=0.05,jitter=0.002")
    return ap


def _load_params(path: str | None) -> RobotParams:
    if path is None:
        return RobotParams.default()
    if not os.path.isfile(path):
        raise Refused(f"--params {path}: no such file")
    try:
        return RobotParams.from_yaml(path)
    except Exception as exc:  # noqa: BLE001 - YAML errors, InvalidParamsError, wrong types: one line
        text = " ".join(str(exc).split())
        raise Refused(f"--params {path}: {type(exc).__name__}: {text}") from None


def _need_sim_extra() -> None:
    if importlib.util.find_spec("mujoco") is None:
        raise Refused(f"--sim needs the simulated robot, which needs MuJoCo: install the sim extra ({SIM_EXTRA})")


def _open_bus(interface: str, channel: str | None):
    import can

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


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except Refused as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    a = build_parser().parse_args(argv)
    sim = a.sim or a.sim_process or a.sim_thread
    if not sim and not a.interface:
        raise Refused("give --sim, or --interface (and --channel) for the robot")
    if sim and a.interface:
        raise Refused("give --sim or --interface, not both")
    params = _load_params(a.params)
    seconds = a.seconds
    if seconds is None:
        seconds = 3.0 if a.calibrate else (10.0 if sim else None)
    dry = a.dry_run or bool(a.calibrate)
    virtual = sim and a.clock == "virtual"
    in_process = virtual or a.sim_thread
    if sim:
        _need_sim_extra()
        from deploy.sim_process import parse_command

        try:
            parse_command(a.command)
            if a.scenario:
                from odd_gym.tasks.scenarios import SCENARIOS

                if a.scenario not in SCENARIOS:
                    raise ValueError(f"--scenario {a.scenario!r} is not one of {', '.join(SCENARIOS)}")
        except ValueError as exc:
            raise Refused(str(exc)) from None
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
    cfg = RuntimeConfig(limits=limits, dry_run=dry, auto_arm=a.arm and sim, require_cmd_input=True,
                        fallback=a.fallback, console=not a.quiet)
    try:
        import policies

        policy = policies.make(a.policy, RobotLike(params, cfg.policy_dt))
        cfg.action_mode = getattr(policy, "action_mode", cfg.action_mode)
        if cfg.action_mode not in ("speed", "current"):
            raise PolicyMismatchError(f"policy action mode {cfg.action_mode!r} is not supported by the runtime")
    except (PolicyMismatchError, ValueError, OSError, TypeError) as exc:
        raise Refused(f"refused: policy {a.policy!r}: {exc}") from None

    realtime = not a.no_realtime and not virtual
    # runtime and simulated robot on their own cores -- only under SCHED_FIFO: a pinned normal process just waits
    # for its core when another process runs there (decided after realtime_setup, below)
    cpus = two_cpus() if realtime and sim and not in_process else None

    import can

    robot = robot_thread = simproc = None
    stop = threading.Event()
    if sim and not in_process:
        from deploy.sim_process import SimProcess

        simproc = SimProcess(seconds, seed=a.seed, command=a.command, scenario=a.scenario, init_pitch=a.init_pitch,
                             params_path=a.params, realtime=realtime, cpu=cpus[1] if cpus else None,
                             current_limit=limits.current_limit)  # launched once the runtime is built
        bus = simproc.bus
        clock = RealClock()
    elif sim:
        from simrobot import SimRobot, make_script

        channel = f"{SIM_CHANNEL}-{os.getpid()}"
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        rbus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        robot = SimRobot(rbus, params, seed=a.seed, script=make_script(a.scenario, a.command),
                         init_pitch=a.init_pitch)
        if virtual:
            clock = VirtualClock()
            clock.attach(robot)
        else:
            clock = RealClock(yield_spin=True)  # the robot's thread needs the GIL while the loop spins
            robot_thread = threading.Thread(target=robot.run_realtime, args=(seconds + 1.0, stop), daemon=True)
    else:
        bus = _open_bus(a.interface, a.channel)
        clock = RealClock()
    if spec is not None:
        bus = FaultyBus(bus, spec, clock, seed=a.seed)

    samples = {"tilt": [], "gyro": [], "d": [], "angles": []}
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

    def _close() -> None:
        if simproc is not None:
            simproc.kill()
        else:
            bus.shutdown()
        if robot is not None:
            robot.bus.shutdown()

    try:
        rt = Runtime(bus, policy, params, cfg, clock=clock, calibration=cal, log_path=a.log, printer=printer)
    except (PolicyMismatchError, OSError) as exc:
        _close()
        raise Refused(f"refused: {exc}") from None
    if simproc is not None:
        simproc.launch()  # under the normal scheduler: it builds its model, then asks for its own priority
    notes = realtime_setup(80) if realtime else []
    if cpus and fifo_granted():  # the child pins itself only if it got SCHED_FIFO too
        notes += pin_cpu(cpus[0])
    for note in notes:
        warnings.warn(note, stacklevel=1)
    if simproc is not None and not simproc.start():
        _close()
        raise Refused("the simulated robot's process did not start (see its error above)")
    if robot_thread is not None:
        robot_thread.start()
    sim_summary: dict = {}
    try:
        res = rt.run(seconds=seconds)
    except KeyboardInterrupt:
        res = rt.result()
    finally:
        stop.set()
        if robot_thread is not None:
            robot_thread.join(timeout=5.0)
        if simproc is not None:
            sim_summary = simproc.finish()
        else:
            bus.shutdown()
        if robot is not None:
            robot.bus.shutdown()
            sim_summary = robot.summary(limits.current_limit)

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


if __name__ == "__main__":
    sys.exit(main())
