"""``python -m simrobot.run``: the robot runtime's command line (:mod:`deploy.cli`, the same options) against the
simulated robot (see ``docs/deploy.md``)::

    python -m simrobot.run --policy pid --seconds 10 --log run.csv            # real time, robot in its own process
    python -m simrobot.run --clock virtual --scenario a_square --seconds 22   # deterministic, faster than real time
    python -m simrobot.run --sim-thread --policy pid --seconds 10             # robot in a thread of this process
    python -m simrobot.run --inject drop=0.05,jitter=0.002 --seconds 10       # fault injection

Exit status as ``python -m deploy``'s; a run that never armed exits 1. MuJoCo loads only once the options are
checked (without the sim extra this says which to install, in one line).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import threading

import can

from deploy.cli import Refused, Target, build_parser, finite_float, run
from deploy.rt import two_cpus
from deploy.runtime import RealClock, VirtualClock
from odd_gym.tasks.scenarios import SCENARIOS
from simrobot.process import SimProcess, parse_command

SIM_CHANNEL = "odd-sim"
SIM_EXTRA = 'pip install ".[sim]"'


def build_sim_parser():
    ap = build_parser(prog="python -m simrobot.run",
                      description="ODD robot runtime against the simulated robot (docs/deploy.md)")
    sim = ap.add_argument_group("simulated robot")
    sim.add_argument("--clock", choices=["real", "virtual"], default="real",
                     help="virtual = deterministic simulated time, as fast as the CPU allows")
    sim.add_argument("--sim-thread", action="store_true",
                     help="the robot in a thread of this process (python-can virtual bus; shares the GIL)")
    sim.add_argument("--sim-process", action="store_true", help=argparse.SUPPRESS)  # the default; kept working
    sim.add_argument("--sim", action="store_true", help=argparse.SUPPRESS)  # python -m deploy --sim's habit
    sim.add_argument("--arm", action="store_true",
                     help="arm without the remote's enable toggle once the checks pass")
    sim.add_argument("--scenario", default=None, help="a scenario name for the operator command (stand, a_square)")
    sim.add_argument("--command", default="0,0,0,0", help="constant operator command xdot,ydot,phidot,ddot")
    sim.add_argument("--init-pitch", type=finite_float("--init-pitch"), default=0.0)
    return ap


class SimTarget(Target):
    """The simulated robot: in its own process over a pipe bus (real clock, the default), in a thread of this
    process over a python-can virtual bus (``--sim-thread``), or stepped by a :class:`VirtualClock`
    (``--clock virtual``)."""

    simulated = True
    default_seconds = 10.0

    def __init__(self, a) -> None:
        self.a = a
        self.virtual = a.clock == "virtual"
        self.in_process = self.virtual or a.sim_thread
        self.real_time = not self.virtual
        self.robot = self.robot_thread = self.simproc = None
        self.stop = threading.Event()

    def open(self, a, params, limits, seconds, realtime):
        self.current_limit = limits.current_limit
        # runtime and simulated robot on their own cores -- only under SCHED_FIFO: a pinned normal process just waits
        # for its core when another process runs there (decided after realtime_setup)
        cpus = two_cpus() if realtime and not self.in_process else None
        if not self.in_process:
            self.simproc = SimProcess(seconds, seed=a.seed, command=a.command, scenario=a.scenario,
                                      init_pitch=a.init_pitch, params_path=a.params, realtime=realtime,
                                      cpu=cpus[1] if cpus else None,
                                      current_limit=limits.current_limit)  # launched once the runtime is built
            self.runtime_cpu = cpus[0] if cpus else None
            return self.simproc.bus, RealClock()
        from simrobot.robot import SimRobot, make_script  # noqa: PLC0415 (MuJoCo: refused in one line without it)

        channel = f"{SIM_CHANNEL}-{os.getpid()}"
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        rbus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.robot = robot = SimRobot(rbus, params, seed=a.seed, script=make_script(a.scenario, a.command),
                                      init_pitch=a.init_pitch)
        if self.virtual:
            clock = VirtualClock()
            clock.attach(robot)
            return self.bus, clock
        self.robot_thread = threading.Thread(target=robot.run_realtime, args=(seconds + 1.0, self.stop),
                                             daemon=True)
        return self.bus, RealClock(yield_spin=True)  # the robot's thread needs the GIL while the loop spins

    def launch(self) -> None:
        if self.simproc is not None:
            self.simproc.launch()

    def start(self) -> bool:
        if self.simproc is not None and not self.simproc.start():
            self.start_error = self.simproc.error
            return False
        if self.robot_thread is not None:
            self.robot_thread.start()
        return True

    def finish(self) -> dict:
        self.stop.set()
        if self.robot_thread is not None:
            self.robot_thread.join(timeout=5.0)
        summary: dict = {}
        if self.simproc is not None:
            summary = self.simproc.finish()
        else:
            self.bus.shutdown()
        if self.robot is not None:
            self.robot.bus.shutdown()
            summary = self.robot.summary(self.current_limit)
        return summary

    def close(self) -> None:
        if self.simproc is not None:
            self.simproc.kill()
        else:
            self.bus.shutdown()
        if self.robot is not None:
            self.robot.bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    try:
        a = build_sim_parser().parse_args(argv)
        if importlib.util.find_spec("mujoco") is None:
            raise Refused(f"the simulated robot needs MuJoCo: install the sim extra ({SIM_EXTRA})")
        try:
            parse_command(a.command)
            if a.scenario:
                if a.scenario not in SCENARIOS:
                    raise ValueError(f"--scenario {a.scenario!r} is not one of {', '.join(SCENARIOS)}")
        except ValueError as exc:
            raise Refused(str(exc)) from None
        return run(a, SimTarget(a))
    except Refused as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
