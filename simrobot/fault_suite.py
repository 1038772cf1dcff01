"""``python -m simrobot.fault_suite``: every fault class against the simulated robot, on the virtual clock.

Each case runs the runtime (tuned PID, fallback = the PID with its 6 Hz speed loop) against
:class:`simrobot.SimRobot` over a python-can virtual bus in deterministic virtual time, with the robot
driving at ``xdot = 0.3 m/s`` (so a fallback's ramp of the command to zero is visible), the fault starting at
``ONSET`` = 1.5 s and the run ending 3 s later. Faults come from four places:

* the bus (:class:`deploy.faults.FaultyBus`, ``--inject`` syntax): loss, delay, gaps, bus-off, rewritten
  feedback (temperature, current);
* the policy (:class:`FaultyPolicy`): raises, NaN/inf, str/dict/object/complex, a wrong shape, over its CPU budget;
* the loop's timing (:class:`StallClock`, :class:`LateClock`): one stall, lasting lateness;
* the robot (a hook on the simulated robot): estop / imu_ok bits, enable released, a blocked wheel, a push.

The table: fault, expected and actual reaction, the reason, time from onset to the reaction, max |pitch| after the
onset, fell or not (|pitch| > 0.6 rad at any time), frames over the current limit (any 0x200 payload that decodes
to more than the limit), and for zero-current cases the time from detection to the first zero frame received by the
robot. Targets (``docs/deploy.md``): no frame over the limit ever; every tolerated or fallback case ends upright;
every zero-current case reaches zero current within one cycle (1 ms) of detection. Exit status 1 if one is missed.

``--markdown`` prints the table as markdown (for docs/deploy.md); ``--only SUBSTR`` runs matching cases.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deploy import protocol as P
from deploy.runtime import RuntimeConfig, VirtualClock
from deploy.supervisor import DEGRADED, FAULT, STATE_NAMES, Limits
from odd_gym.params import RobotParams
from simrobot.harness import run_virtual
from simrobot.robot import constant_command

ONSET = 1.5
AFTER = 3.0
COMMAND = (0.3, 0.0, 0.0, 0.0)


# =============================================================================================
# Fault sources that are not on the bus
# =============================================================================================
class FaultyPolicy:
    """Wraps a policy; from ``onset`` s on the clock ``now`` on, ``act`` misbehaves as ``kind`` says."""

    KINDS = ("raises", "nan", "inf", "str", "dict", "object", "complex", "shape", "slow_once", "slow")

    def __init__(self, policy, kind: str, onset: float, now: Callable[[], float], once_s: float = 0.03) -> None:
        if kind not in self.KINDS:
            raise ValueError(f"kind must be one of {self.KINDS}")
        self.policy, self.kind, self.onset, self.now, self.once_s = policy, kind, onset, now, once_s
        self.dt, self.action_mode, self.obs_version = policy.dt, policy.action_mode, policy.obs_version
        self._slowed = False

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs):
        a = self.policy.act(obs)
        if self.now() < self.onset:
            return a
        k = self.kind
        if k == "raises":
            raise RuntimeError("injected policy exception")
        if k == "nan":
            return np.full(4, np.nan)
        if k == "inf":
            return np.array([np.inf, 0.0, 0.0, 0.0])
        if k == "str":
            return "0.1, 0.1, 0.1, 0.1"
        if k == "dict":
            return {"action": a}
        if k == "object":
            return object()
        if k == "complex":
            return a.astype(complex) + 1e-3j
        if k == "shape":
            return a[:3]
        if k == "slow" or not self._slowed:
            self._slowed = True
            _burn(self.once_s if k == "slow_once" else 1.2e-3)
        return a


def _burn(cpu_s: float) -> None:
    """Use ``cpu_s`` of this thread's CPU time."""
    t0 = time.thread_time()
    while time.thread_time() - t0 < cpu_s:
        pass


class StallClock(VirtualClock):
    """A virtual clock under which the loop stalls once for ``duration`` s at ``at`` s (a process descheduled,
    a blocking call): the robot's time moves on, the runtime's next cycle starts that late."""

    def __init__(self, at: float, duration: float) -> None:
        super().__init__()
        self.at, self.duration, self.done = at, duration, False

    def sleep_until(self, deadline: float) -> None:
        if not self.done and deadline >= self.at:
            self.done = True
            deadline += self.duration
        super().sleep_until(deadline)


class LateClock(VirtualClock):
    """From ``at`` s on every cycle starts late by uniform(0, ``max_late``) s (a loaded machine)."""

    def __init__(self, at: float, max_late: float, seed: int = 0) -> None:
        super().__init__()
        self.at, self.max_late, self.rng = at, max_late, random.Random(seed)

    def sleep_until(self, deadline: float) -> None:
        if deadline >= self.at:
            deadline += self.rng.uniform(0.0, self.max_late)
        super().sleep_until(deadline)


def _at(t0: float, action: Callable) -> Callable:
    """A hook ``(rt, robot, t)`` calling ``action(rt, robot)`` once, at the first cycle at or after ``t0``."""
    done = [False]

    def hook(rt, robot, t):
        if not done[0] and t >= t0:
            done[0] = True
            action(rt, robot)

    return hook


def _block_wheel(k: int, t0: float) -> Callable:
    """From ``t0`` on, wheel ``k`` (0..3) is held still (jammed) at the start of every cycle."""
    held: list = []

    def hook(rt, robot, t):
        if t < t0:
            return
        idx = robot.index
        q, v = idx.wheel_qpos[k], idx.wheel_qvel[k]
        if not held:
            held.append(float(robot.qpos[q]))
        robot.qpos[q] = held[0]
        robot.qvel[v] = 0.0

    return hook


def _set_status(bit: int, on: bool) -> Callable:
    def act(rt, robot):
        robot.status = robot.status | bit if on else robot.status & ~bit

    return act


def _release_enable(rt, robot) -> None:
    robot.enable_at = math.inf


def _push(impulse_x: float) -> Callable:
    def act(rt, robot):
        robot.push([impulse_x, 0.0, 0.0])

    return act


# =============================================================================================
# Cases
# =============================================================================================
@dataclass
class Case:
    """One fault: how it is made and what the runtime should do ("tolerate", "fallback" or "zero")."""

    name: str
    expect: str
    inject: str | None = None
    policy: str | None = None
    clock: Callable[[], VirtualClock] | None = None
    hook: Callable | None = None
    limit: float | None = None
    policy_once_s: float = 0.03
    unreachable: bool = False
    """the fault takes the bus itself (bus off, failed sends): the burst is sent in the cycle of detection, but
    whether a zero frame reaches the ESCs is out of the runtime's hands (the C620's reaction to silence on the
    bus is undocumented)."""


T = ONSET
CASES: list[Case] = [
    # --- tolerated: transient gaps shorter than the budget ------------------------------------
    Case("5 % frame loss", "tolerate", inject=f"drop=0.05@{T}"),
    Case("0..2 ms jitter + 5 % loss", "tolerate", inject=f"drop=0.05@{T},jitter=0.002@{T}"),
    Case("1 ms feedback delay", "tolerate", inject=f"delay=0.001@{T}"),
    Case("dup / reorder / foreign 5 %", "tolerate", inject=f"dup=0.05@{T},reorder=0.05@{T},unknown=0.05@{T}"),
    Case("sporadic error/bad frames", "tolerate", inject=f"errframe=0.002@{T},badlen=0.002@{T},buserror=0.002@{T}"),
    Case("5 % of sent frames lost", "tolerate", inject=f"txdrop=0.05@{T}"),
    Case("ESC 2 silent 30 ms", "tolerate", inject=f"gap=esc2@{T}:0.03"),
    Case("IMU silent 40 ms", "tolerate", inject=f"gap=imu@{T}:0.04"),
    Case("all feedback silent 40 ms", "tolerate", inject=f"burst={T}:0.04"),
    Case("draw-wire silent 40 ms", "tolerate", inject=f"gap=draw_wire@{T}:0.04"),
    Case("operator command silent 80 ms", "tolerate", inject=f"gap=cmd@{T}:0.08"),
    Case("one loop stall of 30 ms", "tolerate", clock=lambda: StallClock(T, 0.03)),
    Case("cycles late by 0..1.5 ms", "tolerate", clock=lambda: LateClock(T, 0.0015)),
    Case("ESC at 70 degC", "tolerate", inject=f"hot=esc1@{T}:70"),
    Case("policy uses 3 ms CPU once", "tolerate", policy="slow_once", policy_once_s=3e-3),
    # --- fallback: policy faults, lasting degraded timing, auxiliary sources lost ----------------
    Case("policy raises", "fallback", policy="raises"),
    Case("policy returns NaN", "fallback", policy="nan"),
    Case("policy returns inf", "fallback", policy="inf"),
    Case("policy returns a str", "fallback", policy="str"),
    Case("policy returns a dict", "fallback", policy="dict"),
    Case("policy returns an object", "fallback", policy="object"),
    Case("policy returns complex", "fallback", policy="complex"),
    Case("policy returns 3 values", "fallback", policy="shape"),
    Case("policy uses 30 ms CPU once", "fallback", policy="slow_once"),
    Case("policy uses 1.2 ms CPU per call", "fallback", policy="slow"),
    Case("one loop stall of 80 ms", "fallback", clock=lambda: StallClock(T, 0.08)),
    Case("cycles late by 0..3 ms", "fallback", clock=lambda: LateClock(T, 0.003)),
    Case("2 ms feedback delay (oscillation)", "fallback", inject=f"delay=0.002@{T}"),
    Case("4 ms feedback delay (oscillation)", "fallback", inject=f"delay=0.004@{T}"),
    Case("10 ms feedback delay", "fallback", inject=f"delay=0.010@{T}"),
    Case("draw-wire lost", "fallback", inject=f"silence=draw_wire@{T}"),
    Case("draw-wire frozen", "fallback", inject=f"freeze=draw_wire@{T}"),
    Case("operator command lost", "fallback", inject=f"silence=cmd@{T}"),
    Case("heartbeat lost", "fallback", inject=f"silence=heartbeat@{T}"),
    Case("draw_wire_ok = 0", "fallback", hook=_at(T, _set_status(P.STATUS_DRAW_WIRE_OK, False))),
    Case("ESC at 85 degC", "fallback", inject=f"hot=esc1@{T}:85"),
    # --- zero current: balancing impossible or unsafe ------------------------------------------
    Case("ESC 2 lost", "zero", inject=f"silence=esc2@{T}"),
    Case("ESC 3 frozen", "zero", inject=f"freeze=esc3@{T}"),
    Case("IMU lost", "zero", inject=f"silence=imu@{T}"),
    Case("IMU frozen", "zero", inject=f"freeze=imu@{T}"),
    Case("all feedback lost (cable)", "zero", inject=f"burst={T}:1.0"),
    Case("bus off", "zero", inject=f"busoff={T}", unreachable=True),
    Case("error-frame storm", "zero", inject=f"errframe=0.5@{T}"),
    Case("malformed-frame storm", "zero", inject=f"badlen=0.5@{T}"),
    Case("sends fail", "zero", inject=f"txerror=0.9@{T}", unreachable=True),
    Case("estop", "zero", hook=_at(T, _set_status(P.STATUS_ESTOP, True))),
    Case("imu_ok = 0", "zero", hook=_at(T, _set_status(P.STATUS_IMU_OK, False))),
    Case("enable released", "zero", hook=_at(T, _release_enable)),
    Case("ESC at 105 degC", "zero", inject=f"hot=esc1@{T}:105"),
    Case("ESC 2 reports 10 A regardless", "zero", inject=f"current=esc2@{T}:10"),
    Case("wheel 1 jammed", "zero", hook=_block_wheel(0, T)),
    Case("push 40 N s (tilt past limit)", "zero", hook=_at(T, _push(-40.0))),
]


@dataclass
class Row:
    """One line of the table."""

    case: Case
    reaction: str
    reason: str
    t_reaction: float
    max_pitch: float
    fell: bool
    over_limit: int
    zero_after: float
    burst_after: float
    end_state: str

    @property
    def ok(self) -> bool:
        c = self.case
        if self.over_limit:
            return False
        if c.expect != self.reaction:
            return False
        if c.expect in ("tolerate", "fallback") and self.fell:
            return False
        if c.expect != "zero":
            return True
        if c.unreachable:
            return self.burst_after <= 1e-9
        return self.zero_after <= 1e-3 + 1e-9


def run_case(case: Case, seed: int = 1) -> Row:
    """Run one case (``ONSET + AFTER`` s of virtual time) and measure it."""
    params = RobotParams.default()
    limits = Limits.for_params(params, **({} if case.limit is None else {"current_limit": case.limit}))
    cfg = RuntimeConfig(auto_arm=True, limits=limits, console=False)
    clock = case.clock() if case.clock else VirtualClock()
    wrap = (lambda pol: FaultyPolicy(pol, case.policy, ONSET, clock.now, case.policy_once_s)) if case.policy else None
    bursts: list[float] = []

    def hook(rt, robot, t):
        if rt.counters["safe_stop_bursts"] and not bursts:
            bursts.append(t)
        if case.hook is not None:
            case.hook(rt, robot, t)

    res, rt, robot, fb = run_virtual(ONSET + AFTER, inject=case.inject, seed=seed, config=cfg,
                                     script=constant_command(COMMAND), on_cycle=hook, clock=clock, wrap_policy=wrap)
    sup = rt.supervisor
    lim = limits.current_limit
    over = sum(1 for _, c in robot.rx_commands if any(abs(i) > lim for i in c))
    tr = np.asarray(robot.truth["t"]) + (robot.release_t or 0.0)
    pitch = np.abs(np.asarray(robot.truth["pitch"]))
    after = pitch[tr >= ONSET] if pitch.size else pitch
    if res.fault:
        reaction, reason, t_r = "zero", res.fault_name, res.fault_time
    elif res.degraded:
        reaction, reason, t_r = "fallback", res.degraded_name, res.degraded_time
    else:
        reaction, reason, t_r = "tolerate", "-", math.nan
        gaps = [f"{k} x{v}" for k, v in res.gaps.items()]
        if len(gaps) > 3:
            reason = f"gaps in {len(gaps)} sources"
        elif gaps:
            reason = "gaps: " + ", ".join(gaps)
    zero_after = burst_after = math.nan
    if res.fault:
        # the first zero frame the robot received at or after the detection, if nothing but zeros came after it
        rx = [(ts, c) for ts, c in robot.rx_commands if ts >= res.fault_time - 1e-9]
        first = next((j for j, (_, c) in enumerate(rx) if all(i == 0.0 for i in c)), None)
        if first is not None and all(all(i == 0.0 for i in c) for _, c in rx[first:]):
            zero_after = rx[first][0] - res.fault_time
        if bursts:
            burst_after = bursts[0] - res.fault_time
    return Row(case, reaction, reason, t_r - ONSET, float(after.max()) if after.size else math.nan,
               bool(pitch.size and pitch.max() > 0.6), over, zero_after, burst_after, STATE_NAMES[sup.state])


def _fmt(rows: list[Row], markdown: bool) -> str:
    head = ["fault", "expected", "reaction", "reason", "to reaction ms", "max pitch rad", "fell",
            "frames > limit", "zero after ms", "ok"]

    def zero(r: Row) -> str:
        if r.case.unreachable and r.reaction == "zero":
            return f"burst {r.burst_after * 1e3:.1f}" + ("" if math.isnan(r.zero_after) else
                                                         f", got {r.zero_after * 1e3:.1f}")
        return "-" if math.isnan(r.zero_after) else f"{r.zero_after * 1e3:.1f}"

    lines = []
    for r in rows:
        lines.append([r.case.name, r.case.expect, r.reaction, r.reason,
                      "-" if math.isnan(r.t_reaction) else f"{r.t_reaction * 1e3:.0f}", f"{r.max_pitch:.3f}",
                      "yes" if r.fell else "no", str(r.over_limit),
                      zero(r), "yes" if r.ok else "NO"])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(x) + " |" for x in lines]
        return "\n".join(out)
    w = [max(len(h), *(len(x[i]) for x in lines)) for i, h in enumerate(head)]
    out = ["  ".join(h.ljust(w[i]) for i, h in enumerate(head))]
    out += ["  ".join(x[i].ljust(w[i]) for i in range(len(head))) for x in lines]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--only", default=None, help="run the cases whose name contains this")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    cases = [c for c in CASES if a.only is None or a.only in c.name]
    if not cases:
        print(f"error: no case matches {a.only!r}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    for c in cases:
        rows.append(run_case(c, a.seed))
        if not a.markdown:
            r = rows[-1]
            print(f"  {c.name}: {r.reaction} ({r.reason}) {'ok' if r.ok else 'NOT OK'}", file=sys.stderr, flush=True)
    print(_fmt(rows, a.markdown))
    bad = [r for r in rows if not r.ok]
    over = sum(r.over_limit for r in rows)
    print(f"\n{len(rows)} cases, {len(rows) - len(bad)} as expected; frames over the limit: {over}; "
          f"{time.perf_counter() - t0:.0f} s (virtual time, {ONSET + AFTER:.1f} s per case)")
    for r in bad:
        print(f"NOT AS EXPECTED: {r.case.name}: expected {r.case.expect}, got {r.reaction} ({r.reason}), "
              f"fell {r.fell}, over limit {r.over_limit}, zero after {r.zero_after}")
    return 1 if bad else 0


__all__ = ["CASES", "Case", "Row", "run_case", "FaultyPolicy", "StallClock", "LateClock", "main", "DEGRADED",
           "FAULT"]

if __name__ == "__main__":
    sys.exit(main())
