"""The one harness that runs the robot runtime (``deploy.runtime.Runtime``) against a simulated robot in
deterministic virtual time, over a python-can virtual bus: the tests', the fault suite's, the benchmark's and the
identification round trip's set-up.

:func:`run_virtual` takes the robot class: :class:`simrobot.SimRobot` (balancing on the floor, the default) or
:class:`simrobot.stand.StandRobot` (wheels in the air); :func:`run_stand` is that call with the stand's defaults.
The real-clock runs (the robot in its own process or a thread) are ``python -m simrobot.run``'s
(:mod:`simrobot.run`).
"""

from __future__ import annotations

from typing import Any

import can

import policies
from deploy.faults import FaultyBus
from deploy.runtime import RobotLike, RunResult, Runtime, RuntimeConfig, VirtualClock
from odd_gym.params import RobotParams
from simrobot.robot import CommandScript, SimRobot
from simrobot.stand import STAND_LIFT, StandRobot

_RUN_ID = [0]


def run_virtual(seconds: float, policy: str = "pid", script: CommandScript | None = None, inject: str | None = None,
                seed: int = 0, params: RobotParams | None = None, config: RuntimeConfig | None = None,
                log_path: str | None = None, robot_kw: dict | None = None, on_cycle=None, clock=None,
                wrap_policy=None, robot_cls: type[SimRobot] = SimRobot
                ) -> tuple[RunResult, Runtime, Any, FaultyBus | None]:
    """The runtime against ``robot_cls(bus, params, seed=seed, script=script, **robot_kw)`` in virtual time.
    Returns ``(result, runtime, robot, faulty_bus_or_None)``.

    ``inject``: faults on the runtime's end of the bus (``--inject`` syntax, :class:`deploy.faults.FaultyBus`);
    ``on_cycle(runtime, robot, t)`` is called after every cycle (tests use it to re-arm, push, ...); ``clock``: a
    :class:`deploy.runtime.VirtualClock` (or subclass: the fault suite's stalling clocks); ``wrap_policy(policy)``
    returns the policy the runtime runs (the fault suite's faulty policies)."""
    p = params if params is not None else RobotParams.default()
    _RUN_ID[0] += 1
    channel = f"odd-virtual-{id(p)}-{_RUN_ID[0]}"
    rbus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    nbus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    clock = clock if clock is not None else VirtualClock()
    robot = robot_cls(rbus, p, seed=seed, script=script, **(robot_kw or {}))
    clock.attach(robot)
    cfg = config if config is not None else RuntimeConfig()
    fbus = FaultyBus(nbus, inject, clock, seed=seed) if inject else None
    pol = policies.make(policy, RobotLike(p, cfg.policy_dt))
    if wrap_policy is not None:
        pol = wrap_policy(pol)
    printer = None if on_cycle is None else (lambda rt, t: on_cycle(rt, robot, t))
    rt = Runtime(fbus or nbus, pol, p, cfg, clock=clock, log_path=log_path, printer=printer)
    try:
        res = rt.run(seconds=seconds)
    finally:
        rbus.shutdown()
        nbus.shutdown()
    return res, rt, robot, fbus


def run_stand(seconds: float, policy: str = "excite:wheels_off", params: RobotParams | None = None, seed: int = 0,
              log_path: str | None = None, config: RuntimeConfig | None = None, script: CommandScript | None = None,
              lift: float = STAND_LIFT) -> tuple[RunResult, Runtime, Any]:
    """:func:`run_virtual` with the robot on its stand (:class:`StandRobot` lifted ``lift`` m, wheels in the air),
    no injected faults. Returns ``(result, runtime, robot)``."""
    res, rt, robot, _ = run_virtual(seconds, policy, script=script, seed=seed, params=params, config=config,
                                    log_path=log_path, robot_kw={"lift": lift}, robot_cls=StandRobot)
    return res, rt, robot


__all__ = ["run_virtual", "run_stand"]
