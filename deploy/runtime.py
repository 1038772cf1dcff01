"""The robot runtime: a fixed-rate loop that turns CAN frames into observations, runs the policy and the motor
speed loop, and sends the four currents -- under the safety supervisor, with a fallback balancer always loaded.

One cycle every ``RuntimeConfig.period`` (1 ms, the C620 feedback and command rate):

1. **Wait** for the cycle's absolute deadline ``t0 + k * period`` with the injected clock (real time: sleep until
   ``spin_s`` before it, then busy-wait; missed deadlines are skipped and counted as overruns -- the schedule never
   drifts, and the supervisor rates the lateness against the gap budget).
2. **Drain** the bus without blocking (``recv(timeout=0)`` until empty, at most ``max_frames`` per cycle) into
   :class:`deploy.state.RobotState`. Foreign ids, error frames and malformed frames are counted.
3. **Judge** (:meth:`deploy.supervisor.Supervisor.judge`, once): watchdogs, limits, timing, arming, the reaction by
   consequence -- a :class:`~deploy.supervisor.Decision`: state, reason, which controller computes the currents
   (policy, fallback, none), their limit, the policy's CPU limit. The runtime acts on it: a fresh start on arming,
   the bumpless hand-over when it names the fallback, the policy restarted after a rearm.
4. **Policy** every ``policy_every`` cycles (policy.dt / period = 5): the observation
   (:func:`odd_gym.layout.build_observation`, same as ``ODD-v0``) -> ``policy.act`` -> :func:`coerce_action`. The
   **fallback balancer** (``RuntimeConfig.fallback``, the tuned PID by default; numpy) runs beside it every period
   on the same observation, so its filters are warm when it takes over. A policy fault (exception, NaN/inf, wrong
   type or shape, complex, over the decision's CPU limit) switches to it in the same cycle (DEGRADED, latched, once
   the supervisor has the report), the operator command then ramps to zero over ``Limits.command_ramp_s`` and the
   speed loop becomes the delay-tolerant one (``fallback_speed_hz``).
5. **Motor speed loop** every cycle (:class:`odd_gym.drive.SpeedLoop`, the env's law) on the rpm feedback ->
   currents (action mode "speed"); mode "current" scales the action by ``max_current``. A wheel whose ESC frame is
   older than ``Limits.esc_hold_after_s`` keeps its last current and its integrator holds.
6. **Send** what :meth:`~deploy.supervisor.Supervisor.judge_output` decided from the controllers' report
   (:class:`~deploy.supervisor.CycleReport`) and currents -- one 0x200 frame from the loop itself (no periodic sender
   task that could repeat a stale current): the clamped currents (rounded toward zero), zeros unless ARMED or
   DEGRADED. In the cycle a fault latches -- whatever detected it: a watchdog, a late cycle, a controller, the
   actuation checks, a failed send -- the loop sends ``safe_stop_frames`` zero frames, and zeros every cycle after,
   until :meth:`Supervisor.rearm`; the sends' outcome goes back once
   (:meth:`~deploy.supervisor.Supervisor.record_sends`).
7. **Log** one row into a preallocated block; full blocks are written as CSV by a writer thread, the rest at the
   end (no per-cycle formatting or fsync on the hot path). Every supervisor event (state change, fault, fallback,
   tolerated gap) is a row of ``<log>.events.csv`` and a console line.

The clock and the bus are injected, so the same code runs in real time on the robot and against the simulated
robot in virtual time (:class:`VirtualClock`, deterministic: tests) or real time (:class:`RealClock`).
This module imports neither MuJoCo, numba, Gymnasium nor torch (tests/test_layers.py checks it).
"""

from __future__ import annotations

import csv
import gc
import math
import os
import queue
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import policies
from deploy import protocol as P
from deploy.calibration import Calibration
from deploy.state import RobotState
from deploy.supervisor import (
    ACTIVE,
    DEGRADE_NAMES,
    DEGRADED,
    FAULT,
    FAULT_NAMES,
    FAULTS,
    STATE_NAMES,
    CycleReport,
    Event,
    Limits,
    Supervisor,
)
from odd_gym import layout
from odd_gym.config import CommandRanges
from odd_gym.drive import SpeedLoop, SpeedLoopGains
from odd_gym.errors import InvalidActionError, PolicyMismatchError
from odd_gym.params import RobotParams
from policies.base import Policy

_PKG_ROOT = str(Path(__file__).resolve().parents[1])

try:  # python-can is the robot extra; the runtime only needs its Message class
    import can
except ImportError:  # pragma: no cover
    can = None  # type: ignore[assignment]  # (an optional extra: the runtime refuses to send without it)


# =============================================================================================
# Clocks
# =============================================================================================
class RealClock:
    """Monotonic wall clock. ``sleep_until`` sleeps until ``spin_s`` before the deadline, then busy-waits; with
    ``yield_spin`` each spin turn is ``time.sleep(0)`` (hands the GIL to a thread sharing the process, e.g. the
    in-process simulated robot), else a bare loop (lowest jitter when the loop has its process to itself)."""

    def __init__(self, spin_s: float = 2e-4, yield_spin: bool = False) -> None:
        self.spin_s = float(spin_s)
        self.yield_spin = bool(yield_spin)
        self.now = time.perf_counter

    def sleep_until(self, deadline: float) -> None:
        now = time.perf_counter
        rest = deadline - now() - self.spin_s
        if rest > 0:
            time.sleep(rest)
        if self.yield_spin:
            while now() < deadline:
                time.sleep(0)
        else:
            while now() < deadline:
                pass


class VirtualClock:
    """Simulated time for deterministic runs: ``sleep_until(t)`` advances every registered participant
    (e.g. :class:`simrobot.SimRobot`) to ``t`` and then sets the time. Never waits."""

    def __init__(self, t0: float = 0.0) -> None:
        self.t = float(t0)
        self.participants: list[Any] = []

    def now(self) -> float:
        return self.t

    def attach(self, participant: Any) -> None:
        """``participant.advance_to(t)`` is called on every ``sleep_until``."""
        self.participants.append(participant)

    def sleep_until(self, deadline: float) -> None:
        if deadline > self.t:
            for p in self.participants:
                p.advance_to(deadline)
            self.t = deadline


# =============================================================================================
# Configuration
# =============================================================================================
@dataclass
class RuntimeConfig:
    """Rates and options of the runtime (the robot itself is :class:`RobotParams`)."""

    period: float = 0.001
    """s: loop period (1 kHz: the C620 feedback and command rate)."""
    policy_dt: float = 0.005
    """s: policy period; must equal ``policy.dt`` and be a whole multiple of ``period``."""
    action_mode: str = "speed"
    """the runtime's action mode; must equal the policy's."""
    limits: Limits | None = None
    """supervisor limits; None -> ``Limits.for_params(params)``."""
    fallback: str = "pid"
    """the fallback balancer, a name ``policies.make`` takes (numpy only: ``"pid"``, or ``"lqr"`` with its shipped
    gains)."""
    fallback_speed_hz: float = 6.0
    """Hz: crossover of the fallback's speed loop (``SpeedLoopGains.design``). The nominal 25 Hz loop (the env's)
    oscillates at the current limit with 2 ms of added feedback delay while driving; at 6 Hz the robot balances
    with 10 ms and survives the same pushes as at 10 Hz (``simrobot.fault_suite``, docs/deploy.md)."""
    require_cmd_input: bool = True
    """arming needs the remote's enable toggle and a fresh command frame (False: arm via ``auto_arm``)."""
    auto_arm: bool = False
    """request arming as soon as the checks pass (simulation and tests; the robot uses the enable switch)."""
    dry_run: bool = False
    """read, decode and print; never send a frame."""
    max_frames: int = 64
    """frames drained per cycle at most (bounds the cycle time under a flood)."""
    log_block: int = 2000
    """rows per log block handed to the writer thread."""
    stop_on_fault_after_s: float | None = None
    """end :meth:`Runtime.run` this long after a fault latched (None: keep sending zeros until the end)."""
    switch_interval: float | None = 1e-4
    """s: ``sys.setswitchinterval`` while running in real time (short GIL hand-over for a loop sharing the
    process with other threads: the log writer, an in-process simulated robot); None keeps Python's 5 ms."""
    gc_off: bool = True
    """real time: ``gc.freeze()`` before and the cyclic collector off during :meth:`Runtime.run` (reference counting
    still frees everything the loop allocates; a collection would stall a cycle by milliseconds)."""
    console: bool = True
    """print every supervisor event as one line (gaps rate-limited to ``console_gap_lines`` per second)."""
    console_gap_lines: int = 5
    command_max: tuple[float, float, float, float] = field(default_factory=lambda: command_limits())
    """[m/s, m/s, rad/s, m/s]: the operator command [xdot_B, ydot_B, phidot_B, ddot] is clamped to +-this before any
    controller sees it (default: the env's command ranges, :class:`odd_gym.config.CommandRanges`: what the policies
    were trained and tuned on); a ``command_clamped`` INFO event (console line) each time clamping starts."""


def command_limits(ranges: CommandRanges | None = None) -> tuple[float, float, float, float]:
    """[m/s, m/s, rad/s, m/s]: the largest |operator command| per component: the env's command ranges."""
    c = ranges if ranges is not None else CommandRanges()
    return (float(c.xdot_max), float(c.ydot_max), float(c.phidot_max), float(c.ddot_max))


class RobotLike:
    """What ``policies.make`` needs: ``params`` and ``dt`` (the policy period)."""

    def __init__(self, params: RobotParams, dt: float) -> None:
        self.params = params
        self.dt = dt


def check_policy(policy: Any, cfg: RuntimeConfig, params: RobotParams, action_mode: str | None = None) -> None:
    """Refuse a policy that does not match this runtime: raises :class:`PolicyMismatchError` with what differs."""
    problems = []
    mode = cfg.action_mode if action_mode is None else action_mode
    for attr in ("act", "reset"):
        if not callable(getattr(policy, attr, None)):
            problems.append(f"no {attr}() method")
    ov = getattr(policy, "obs_version", None)
    if ov != layout.OBS_VERSION:
        problems.append(f"observation version {ov!r} != runtime's {layout.OBS_VERSION!r}")
    am = getattr(policy, "action_mode", None)
    if am != mode:
        problems.append(f"action mode {am!r} != runtime's {mode!r}")
    dt: Any = getattr(policy, "dt", None)
    try:
        dt_ok = abs(float(dt) - cfg.policy_dt) < 1e-9
    except (TypeError, ValueError):
        dt_ok = False
    if not dt_ok:
        problems.append(f"policy dt {dt!r} s != runtime's policy period {cfg.policy_dt} s")
    digest = getattr(policy, "params_digest", None)
    if digest and digest != params.digest():
        problems.append(f"robot configuration {str(digest)[:12]} != this robot's {params.digest()[:12]}")
    if problems:
        raise PolicyMismatchError("policy does not match the robot runtime: " + "; ".join(problems))
    ratio = cfg.policy_dt / cfg.period
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise PolicyMismatchError(f"policy period {cfg.policy_dt} s is not a whole multiple of the loop "
                                  f"period {cfg.period} s")


#: rad: the forward / backward lean of :func:`check_fallback`'s probe (a tenth of the env's fall limit).
PROBE_LEAN = 0.05
#: policy calls of the probe per lean (a balancer's filters settle in a few periods).
PROBE_STEPS = 3


def check_fallback(fallback: Any, params: RobotParams) -> None:
    """Refuse a fallback that is no balancer (:class:`PolicyMismatchError`), by what it *is* and what it does, never
    by its name:

    * it must declare ``balancer = True`` (:data:`policies.base.BALANCER_DOC`): an excitation run (a prescribed
      schedule, open loop on the stand) or a learned policy declares False, an object without the attribute is
      refused too. A harmless sensor loss hands the robot to the fallback: it must be the designed controller.
    * its answer to a standing robot leaning forward by :data:`PROBE_LEAN` must drive every wheel forward, leaning
      backward every wheel backward (catch the fall, ``odd_gym.conventions``): a balancer with a sign error is
      refused before arming.

    (A balance check in virtual time would need the robot's plant, i.e. MuJoCo, which the runtime never imports; a
    second, linear model of the robot here would be a second source of truth.)"""
    declared = getattr(fallback, "balancer", None)
    if declared is not True:
        why = ("declares balancer = False" if declared is False
               else "does not declare balancer = True" if declared is None else f"declares balancer = {declared!r}")
        raise PolicyMismatchError(f"fallback {type(fallback).__name__} is no balancer ({why}; the fallback must be a "
                                  "closed-loop balancer such as pid or lqr)")
    i_pitch = layout.OBS_SLICES["tilt"].start
    for lean in (PROBE_LEAN, -PROBE_LEAN):
        obs = upright_observation(params)
        obs[i_pitch] = lean
        try:
            fallback.reset()
            for _ in range(PROBE_STEPS):
                a = coerce_action(fallback.act(obs.copy()))
            fallback.reset()
        except Exception as exc:  # noqa: BLE001 - whatever it is, it must not reach the robot
            raise PolicyMismatchError(f"fallback balancer fails on a leaning robot's observation: "
                                      f"{type(exc).__name__}: {exc}") from None
        if not all(x * lean > 0 for x in a.tolist()):
            raise PolicyMismatchError(f"fallback {type(fallback).__name__} does not catch a lean of {lean:+.2f} rad "
                                      f"(wheel-speed targets {np.round(a, 4).tolist()}, every one must have the "
                                      "lean's sign): no balancer, or a sign error")


def check_decision_hold(policy: Any, limits: Limits) -> None:
    """Refuse a policy that holds each decision (``decimation`` x ``dt``) longer than the gap budget
    (``Limits.gap_budget_s``, :mod:`deploy.budgets`): a controller that looks at the robot less often than the
    supervisor tolerates a silent IMU cannot catch it."""
    k = getattr(policy, "decimation", 1)
    hold = float(k) * float(policy.dt)
    if not hold <= limits.gap_budget_s:
        raise PolicyMismatchError(f"policy holds each decision {hold * 1e3:.0f} ms (decimation {k} x dt "
                                  f"{float(policy.dt) * 1e3:g} ms), longer than the gap budget "
                                  f"{limits.gap_budget_s * 1e3:.0f} ms (deploy.budgets)")


def coerce_action(raw: Any) -> np.ndarray:
    """A policy's output as the normalised action (float64, shape (4,), clipped to [-1, 1]).

    Only a real-valued numpy array or a list/tuple of real numbers is an action: a str, bytes, dict, None, any other
    object, a complex or object array, NaN/inf and a wrong shape raise :class:`InvalidActionError` (a complex value
    is never silently truncated to its real part)."""
    if isinstance(raw, np.ndarray):
        a = raw
    elif isinstance(raw, (list, tuple)):
        try:
            a = np.asarray(raw)
        except (TypeError, ValueError) as exc:
            raise InvalidActionError(f"policy returned a {type(raw).__name__} that is no array: {exc}") from None
    else:
        raise InvalidActionError(f"policy returned a {type(raw).__name__}, not an array of {layout.ACTION_SIZE} "
                                 f"real numbers")
    if a.dtype.kind not in "fiu":
        raise InvalidActionError(f"policy returned an array of dtype {a.dtype} (need real numbers)")
    return layout.check_action(a)


def upright_observation(params: RobotParams) -> np.ndarray:
    """A plausible observation of the robot standing still (for the start-up check of the policies' outputs)."""
    return layout.build_observation([0.0] * 4, [0.0, 0.0], [0.0] * 3, [0.0, 0.0, 9.81], [0.0] * 4,
                                    float(params.d_init), 0.0, [0.0] * 4)


class HoldingSpeedLoop(SpeedLoop):
    """The env's :class:`SpeedLoop` whose integrators can be preloaded (bumpless hand-over between two loops)."""

    def preload(self, integral) -> None:
        """Set the integral terms (A, one per motor), clamped to +-max_current."""
        m = self.max_current
        self._integral = np.clip(np.asarray(integral, dtype=np.float64).reshape(-1), -m, m).tolist()


# =============================================================================================
# Logging
# =============================================================================================
def log_columns() -> list[str]:
    """CSV columns: time and state, the sent currents (A), timing, then the observation and the action."""
    return (["t", "cycle", "state", "fault", "degraded", "controller", "pitch", "roll", "i_cmd1", "i_cmd2",
             "i_cmd3", "i_cmd4", "late_us", "compute_us", "overruns", "frames", "wheel_angle1", "wheel_angle2",
             "wheel_angle3", "wheel_angle4"]
            + [f"obs_{n}" for n in layout.OBS_NAMES] + ["action1", "action2", "action3", "action4"])


EVENT_COLUMNS = ["t", "cycle", "state", "kind", "name", "detail"]


def events_path(log_path: str | Path) -> Path:
    """``run.csv`` -> ``run.events.csv``: the supervisor's events beside the per-cycle log."""
    p = Path(log_path)
    return p.with_name(p.stem + ".events" + (p.suffix or ".csv"))


class CsvLog:
    """Rows go into preallocated float blocks; a thread hands full blocks to a writer process
    (:mod:`deploy.log_writer`) through a pipe -- ``os.write`` releases the GIL, so formatting never delays the loop.
    The supervisor's events go to ``<log>.events.csv`` from the same thread."""

    def __init__(self, path: str, block: int = 2000) -> None:
        self.columns = log_columns()
        self.n = len(self.columns)
        self.block = int(block)
        with open(path, "w") as f:
            f.write(",".join(self.columns) + "\n")
        env = dict(os.environ)
        env["PYTHONPATH"] = _PKG_ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._proc = subprocess.Popen([sys.executable, "-m", "deploy.log_writer", str(path), str(self.n)],
                                      stdin=subprocess.PIPE, env=env)
        if self._proc.stdin is None:  # stdin=PIPE always gives one (the check narrows its type)
            raise RuntimeError("log writer: no pipe to its stdin")
        self._stdin = self._proc.stdin
        self._fd = self._stdin.fileno()
        self._ev = open(events_path(path), "w", newline="")  # noqa: SIM115 (closed in close())
        self._evw = csv.writer(self._ev)
        self._evw.writerow(EVENT_COLUMNS)
        self._buf = np.empty((self.block, self.n))
        self._spare = [np.empty((self.block, self.n)) for _ in range(2)]
        self._k = 0
        self._q: queue.Queue = queue.Queue()
        self._free: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._writer, name="csv-log", daemon=True)
        self._thread.start()
        self.rows = 0
        self.events = 0

    def _write(self, arr: np.ndarray) -> None:
        view = np.ascontiguousarray(arr, dtype="<f8").data.cast("B")
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _writer(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if isinstance(item, tuple):
                self._evw.writerow(item)
                continue
            try:
                self._write(item)
            except OSError:  # the writer process died: keep the loop running, lose the log
                pass
            if item.shape[0] == self.block:
                self._free.put(item)

    def row(self, values) -> None:
        self._buf[self._k, :] = values
        self._k += 1
        self.rows += 1
        if self._k == self.block:
            self._q.put(self._buf)
            try:
                self._buf = self._free.get_nowait()
            except queue.Empty:
                self._buf = self._spare.pop() if self._spare else np.empty((self.block, self.n))
            self._k = 0

    def event(self, cycle: int, state: int, t: float, ev: Event) -> None:
        """One supervisor event at ``t`` (s since the run started; written in order by the writer thread)."""
        self.events += 1
        self._q.put((f"{t:.6f}", cycle, STATE_NAMES[state], ev.kind, ev.name, ev.detail))

    def close(self) -> None:
        if self._k:
            self._q.put(self._buf[: self._k].copy())
            self._k = 0
        self._q.put(None)
        self._thread.join()
        self._stdin.close()
        self._proc.wait(timeout=60)
        self._ev.close()


# =============================================================================================
# The runtime
# =============================================================================================
@dataclass
class RunResult:
    cycles: int
    overruns: int
    missed: int
    fault: int
    fault_name: str
    fault_time: float
    fault_detail: str
    armed_at: float
    events: list
    counters: dict
    period_stats: dict
    degraded: int = 0
    degraded_name: str = "none"
    degraded_time: float = math.nan
    degraded_detail: str = ""
    state: str = "DISARMED"
    gaps: dict = field(default_factory=dict)
    late_max_ms: float = 0.0
    policy_cpu_us: dict = field(default_factory=dict)
    t_start: float = 0.0


class Runtime:
    """The loop. ``bus``: a python-can bus (or anything with ``recv(timeout)`` / ``send(msg)``). ``fallback``: the
    fallback balancer (default ``policies.make(config.fallback, ...)``)."""

    def __init__(self, bus: Any, policy: Policy, params: RobotParams, config: RuntimeConfig | None = None,
                 clock: Any = None, calibration: Calibration | None = None, log_path: str | None = None,
                 printer: Any = None, fallback: Policy | None = None) -> None:
        self.cfg = cfg = config if config is not None else RuntimeConfig()
        if cfg.action_mode not in layout.ACTION_MODES:
            raise ValueError(f"action_mode must be one of {layout.ACTION_MODES}")
        check_policy(policy, cfg, params)
        if fallback is None:
            try:
                fallback = policies.make(cfg.fallback, RobotLike(params, cfg.policy_dt))
            except (ValueError, TypeError) as exc:
                raise PolicyMismatchError(f"fallback balancer {cfg.fallback!r}: {exc}") from None
        check_policy(fallback, cfg, params, action_mode=getattr(fallback, "action_mode", None))
        if fallback.action_mode not in layout.ACTION_MODES:
            raise PolicyMismatchError(f"fallback action mode {fallback.action_mode!r} is not supported")
        check_fallback(fallback, params)
        cmax = tuple(float(x) for x in cfg.command_max)
        if len(cmax) != 4 or not all(math.isfinite(x) and x >= 0 for x in cmax):
            raise ValueError(f"command_max must be 4 finite values >= 0, got {cfg.command_max!r}")
        self._cmd_max = cmax
        self._clamping = False
        self.bus = bus
        self.policy = policy
        self.fallback = fallback
        self.params = params
        self.clock = clock if clock is not None else RealClock()
        if calibration is not None:  # CalibrationError: the plausibility bounds (deploy.calibration)
            calibration.check(params)
        self.state = RobotState(params, calibration)
        self._esc_signs = tuple(float(x) for x in self.state.cal.esc_signs)
        self.supervisor = Supervisor(params, cfg.limits, require_cmd_input=cfg.require_cmd_input, period=cfg.period)
        self.limits = self.supervisor.limits
        check_decision_hold(policy, self.limits)
        check_decision_hold(fallback, self.limits)
        self.speed_loop = SpeedLoop(params)
        self.fallback_loop = HoldingSpeedLoop(params, SpeedLoopGains.design(params, cfg.fallback_speed_hz))
        self.policy_every = int(round(cfg.policy_dt / cfg.period))
        self._scale = layout.action_scale(cfg.action_mode, params.max_current)
        self._fb_mode = fallback.action_mode
        self._fb_scale = layout.action_scale(self._fb_mode, params.max_current)
        self._check_outputs()  # before anything is armed: both controllers must answer with an action
        self._warm_up()
        self.log = CsvLog(log_path, cfg.log_block) if log_path else None
        self.printer = printer
        self.prev_action = [0.0, 0.0, 0.0, 0.0]
        self.target = [0.0, 0.0, 0.0, 0.0]
        self.fb_target = [0.0, 0.0, 0.0, 0.0]
        self.fb_action = [0.0, 0.0, 0.0, 0.0]
        self.i_cmd = [0.0, 0.0, 0.0, 0.0]
        self.obs = np.zeros(layout.OBS_SIZE, dtype=np.float32)
        self.using_fallback = False
        self._ramp_from = [0.0, 0.0, 0.0, 0.0]
        self._ramp_t0 = 0.0
        self.command_used = [0.0, 0.0, 0.0, 0.0]
        self.cycle = 0
        self.overruns = 0
        self.missed = 0
        self.counters = {"foreign": 0, "error_frames": 0, "malformed": 0, "recv_errors": 0, "send_errors": 0,
                         "frames": 0, "sent": 0, "policy_calls": 0, "fallback_calls": 0, "fallback_errors": 0,
                         "wheel_holds": 0, "safe_stop_bursts": 0, "console_suppressed": 0, "command_clamped": 0}
        self._starts = np.empty(0)  # cycle start times, preallocated by run() (no list growth on the hot path)
        self._n_starts = 0
        self.policy_cpu: list[float] = []
        self._was_active = False
        self._report = CycleReport()
        self._n_events = 0
        self._gap_lines: list[float] = []
        self._zero_msg = self._msg(P.ZERO_CURRENTS)
        self.running = False

    # ------------------------------------------------------------------------------------------
    def _check_outputs(self) -> None:
        """Refuse to start (PolicyMismatchError) when the policy or the fallback does not answer a standing
        robot's observation with an action: raises, returns a str/dict/complex/NaN/wrong shape. Both are reset
        after the check (and again on arming)."""
        obs = upright_observation(self.params)
        for who, pol in (("policy", self.policy), ("fallback balancer", self.fallback)):
            try:
                coerce_action(pol.act(obs.copy()))
            except Exception as exc:  # noqa: BLE001 - whatever it is, it must not reach the robot
                raise PolicyMismatchError(f"{who} fails on a standing robot's observation: "
                                          f"{type(exc).__name__}: {exc}") from None
            finally:
                try:
                    pol.reset()
                except Exception as exc:  # noqa: BLE001
                    raise PolicyMismatchError(f"{who}.reset() fails: {type(exc).__name__}: {exc}") from None

    def _warm_up(self) -> None:
        """Run every numeric kernel of the loop once before the loop (numba compiles -- or loads from its cache --
        at the first call: seconds that must not fall into a cycle), then reset what was touched."""
        z = [0.0, 0.0, 0.0, 0.0]
        for loop in (self.speed_loop, self.fallback_loop):
            loop.call_list(z, z, self.cfg.period)
            loop.reset()
        self.supervisor.warm_up()
        st = RobotState(self.params, self.state.cal)
        for k in range(3):
            for i in range(4):
                st.ingest(0x201 + i, P.encode_feedback(100 * k, 10, 0.5, 30), k * 1e-3)
            st.ingest(P.DRAW_WIRE_ID, P.encode_draw_wire(self.params.d_init, k), k * 1e-3)
            st.end_of_drain()
        st.observation(z, 0.0)

    @staticmethod
    def _msg(data: bytes):
        if can is None:  # pragma: no cover
            raise RuntimeError("python-can is needed to send frames")
        return can.Message(arbitration_id=P.C620_COMMAND_ID, data=data, is_extended_id=False)

    def _send(self, data: bytes, out: list) -> None:
        """Put one 0x200 frame on the bus; its outcome (True: sent) goes to ``out`` (nothing in dry-run)."""
        if self.cfg.dry_run:
            return
        msg = self._zero_msg if data == P.ZERO_CURRENTS else self._msg(data)
        try:
            self.bus.send(msg)
            self.counters["sent"] += 1
            out.append(True)
        except Exception:  # noqa: BLE001 - can.CanError, OSError: counted; repeated failures trip (the supervisor)
            self.counters["send_errors"] += 1
            out.append(False)

    def _safe_stop(self, out: list) -> None:
        """The burst of zero frames of a fault, once per latch (a failed send is retried by the next frame)."""
        self.counters["safe_stop_bursts"] += 1
        for _ in range(self.limits.safe_stop_frames):
            self._send(P.ZERO_CURRENTS, out)

    def _drain(self, t: float) -> tuple[int, int, int]:
        """Every frame waiting on the bus into the state: ``(frames, bus errors, malformed frames)``."""
        st, c = self.state, self.counters
        n = errors = malformed = 0
        recv = self.bus.recv
        for _ in range(self.cfg.max_frames):
            try:
                msg = recv(0.0)
            except Exception:  # noqa: BLE001 - a bus error: counted (a burst trips bus_errors); read on next cycle
                c["recv_errors"] += 1
                errors += 1
                break
            if msg is None:
                break
            n += 1
            if msg.is_error_frame:
                c["error_frames"] += 1
                errors += 1
                continue
            if msg.is_extended_id or msg.is_remote_frame:
                c["foreign"] += 1
                continue
            try:
                if st.ingest(msg.arbitration_id, bytes(msg.data), t) is None:
                    c["foreign"] += 1
            except ValueError:  # ProtocolError: wrong length / out-of-range field
                c["malformed"] += 1
                malformed += 1
        c["frames"] += n
        st.end_of_drain()
        return n, errors, malformed

    # ------------------------------------------------------------------------------------------
    def _enter_fallback(self, t: float) -> None:
        """The fallback takes over (bumpless: its filters ran all along, its speed loop starts from the nominal
        loop's integrators), the operator command ramps from its last value to zero."""
        self.using_fallback = True
        self._ramp_from = list(self.command_used)
        self._ramp_t0 = t
        self.fallback_loop.preload(self.speed_loop.integral if self.cfg.action_mode == "speed" else self.i_cmd)
        if self._fb_mode == "speed":
            self.target = list(self.fb_target)
        self.prev_action = list(self.fb_action)

    def _command(self, t: float) -> list[float]:
        if not self.using_fallback:
            return self._clamp_command(self.state.command_now(t), t)
        k = 1.0 - (t - self._ramp_t0) / self.limits.command_ramp_s
        k = k if k > 0.0 else 0.0
        r = self._ramp_from
        return [r[0] * k, r[1] * k, r[2] * k, r[3] * k]

    def _clamp_command(self, cmd: list[float], t: float) -> list[float]:
        """The operator command clamped to +-``RuntimeConfig.command_max`` (the env's ranges); an INFO event (one
        console line) when clamping starts, none while it goes on."""
        m = self._cmd_max
        if -m[0] <= cmd[0] <= m[0] and -m[1] <= cmd[1] <= m[1] and -m[2] <= cmd[2] <= m[2] and -m[3] <= cmd[3] <= m[3]:
            self._clamping = False
            return cmd
        out = [min(max(cmd[k], -m[k]), m[k]) for k in range(4)]
        self.counters["command_clamped"] += 1
        if not self._clamping:
            self._clamping = True
            self._note(Event(t, "INFO", "command_clamped",
                             f"operator command [{', '.join(f'{c:+.3f}' for c in cmd)}] clamped to the robot's "
                             f"ranges +-[{', '.join(f'{x:g}' for x in m)}] (m/s, m/s, rad/s, m/s)"))
        return out

    def _note(self, ev: Event) -> None:
        """An event of the runtime's own (no supervisor state: the supervisor changes only through its three
        calls): a row of the events CSV and a console line, like the supervisor's."""
        sup = self.supervisor
        if self.log is not None:
            self.log.event(self.cycle, sup.state, ev.t - self.t_start, ev)
        if self.cfg.console:
            print(f"[{ev.t - self.t_start:9.3f} s] {STATE_NAMES[sup.state]:8s} {ev.text()}", flush=True)

    def _run_fallback(self, obs: np.ndarray, in_control: bool) -> str | None:
        """The fallback's action (in control: it becomes the target); what went wrong, or None."""
        try:
            a = coerce_action(self.fallback.act(obs))
        except Exception as exc:  # noqa: BLE001
            self.counters["fallback_errors"] += 1
            return f"{type(exc).__name__}: {exc}"
        self.counters["fallback_calls"] += 1
        self.fb_action = a.tolist()
        self.fb_target = (a * self._fb_scale).tolist()
        if in_control:
            self.prev_action = self.fb_action
            self.target = self.fb_target
        return None

    def _run_policy(self, obs: np.ndarray, cpu_limit_s: float, report: CycleReport) -> bool:
        """The policy's action becomes the target; False (and why, in ``report``) when it gave none -- it raised,
        its output is no action, or the call used more than ``cpu_limit_s`` of CPU: the fallback takes over."""
        c0 = time.thread_time()
        try:
            raw = self.policy.act(obs)
        except Exception as exc:  # noqa: BLE001 - a policy that raises hands over, it does not kill the loop
            report.policy_error = f"{type(exc).__name__}: {exc}"
            return False
        cpu = time.thread_time() - c0
        self.policy_cpu.append(cpu)
        self.counters["policy_calls"] += 1
        try:
            a = coerce_action(raw)
        except InvalidActionError as exc:
            report.policy_output = str(exc)
            return False
        report.policy_cpu = cpu
        if cpu > cpu_limit_s:
            return False
        self.prev_action = a.tolist()
        self.target = (a * self._scale).tolist()
        return True

    def _currents(self, mode: str, loop: SpeedLoop, t: float, report: CycleReport) -> list[float]:
        """The controller's currents (A): its speed loop on the rpm feedback, or its action as currents. A wheel
        whose ESC frame is older than ``esc_hold_after_s`` keeps its last current; its integrator holds."""
        st = self.state
        if mode != "speed":
            return list(self.target)
        meas = st.wheel_speed
        lr = st.last_rx
        old = t - self.limits.esc_hold_after_s
        held = [lr["esc1"] < old, lr["esc2"] < old, lr["esc3"] < old, lr["esc4"] < old]
        tgt = self.target
        if True in held:
            self.counters["wheel_holds"] += 1
            meas = [tgt[k] if held[k] else meas[k] for k in range(4)]
        try:
            cur = loop.call_list(tgt, meas, self.cfg.period)
        except ValueError as exc:  # NaN in the speed loop
            report.loop_error = str(exc)
            return [0.0, 0.0, 0.0, 0.0]
        if True in held:
            last = self.i_cmd
            cur = [last[k] if held[k] else cur[k] for k in range(4)]
        return cur

    def step(self, t: float, late: float | None = None) -> None:
        """One cycle at time ``t`` (after the wait; ``late``: s it started after its deadline, None: not rated).

        The supervisor judges the cycle's inputs once (:meth:`Supervisor.judge`); the runtime runs the controller
        it names, hands the result to :meth:`Supervisor.judge_output` and sends what that decided, once."""
        cfg, st, sup = self.cfg, self.state, self.supervisor
        n_frames, bus_errors, malformed = self._drain(t)
        d = sup.judge(st, t, late, bus_errors, malformed)
        active = d.controller is not None
        if active and not self._was_active:  # fresh start of the controllers on arming
            self.policy.reset()
            self.fallback.reset()
            self.speed_loop.reset()
            self.fallback_loop.reset()
            self.prev_action = [0.0, 0.0, 0.0, 0.0]
            self.target = [0.0, 0.0, 0.0, 0.0]
            self.using_fallback = False
        self._was_active = active
        if d.controller == "fallback" and not self.using_fallback:
            self._enter_fallback(t)
        elif d.controller == "policy" and self.using_fallback:  # rearm() from DEGRADED: the policy starts afresh
            self.using_fallback = False
            self.policy.reset()
            self.speed_loop.reset()
        report = self._report
        report.clear()
        in_control = active  # a controller computes this cycle's currents
        if self.cycle % self.policy_every == 0:
            cmd = self._command(t)
            self.command_used = cmd
            obs = st.observation(self.prev_action, t, cmd)
            self.obs = obs
            if active:
                if not np.isfinite(obs).all():
                    report.bad_observation = True
                    in_control = False
                elif self.using_fallback:
                    report.fallback_error = self._run_fallback(obs, True)
                    in_control = report.fallback_error is None
                else:
                    self._run_fallback(obs.copy(), False)  # shadow: warm filters for a bumpless hand-over
                    if not self._run_policy(obs, d.policy_cpu_limit_s, report):
                        self._enter_fallback(t)
                        self.target = list(self.fb_target)
        currents = [0.0, 0.0, 0.0, 0.0]
        if in_control:
            if self.using_fallback:
                currents = self._currents(self._fb_mode, self.fallback_loop, t, report)
            else:
                currents = self._currents(cfg.action_mode, self.speed_loop, t, report)
        d = sup.judge_output(currents, report, st, t)
        out = d.currents
        sent: list[bool] = []
        if d.safe_stop:
            self._safe_stop(sent)
        elif d.state == FAULT:
            self._send(P.ZERO_CURRENTS, sent)
        else:
            # i_cmd is in the robot's convention (+ rolls forward); a mirror-mounted motor (ESC sign -1) needs
            # the opposite current on the bus, exactly as its feedback is flipped in RobotState.
            sg = self._esc_signs
            self._send(P.encode_currents([out[0] * sg[0], out[1] * sg[1], out[2] * sg[2], out[3] * sg[3]]), sent)
            if d.stop_if_send_fails and sent and not sent[-1]:  # one failure too many (bus off): burst at once
                self._safe_stop(sent)
                out = [0.0, 0.0, 0.0, 0.0]
        if sent:
            sup.record_sends(sent, t)
        self.i_cmd = out
        if len(sup.log) != self._n_events:
            self._report_events()
        if self.log is not None:
            self._log(self.log, t, n_frames)
        self.cycle += 1

    # ------------------------------------------------------------------------------------------
    def _report_events(self) -> None:
        """New supervisor events -> the events CSV and the console (gap lines rate-limited)."""
        sup = self.supervisor
        new = sup.log[self._n_events:]
        self._n_events = len(sup.log)
        for ev in new:
            if self.log is not None:
                self.log.event(self.cycle, sup.state, ev.t - self.t_start, ev)
            if not self.cfg.console:
                continue
            if ev.kind in ("GAP", "GAP_END"):
                lines = self._gap_lines
                while lines and lines[0] < ev.t - 1.0:
                    lines.pop(0)
                if len(lines) >= self.cfg.console_gap_lines:
                    self.counters["console_suppressed"] += 1
                    continue
                lines.append(ev.t)
            print(f"[{ev.t - self.t_start:9.3f} s] {STATE_NAMES[sup.state]:8s} {ev.text()}", flush=True)

    def _log(self, log: CsvLog, t: float, n_frames: int) -> None:
        st, sup = self.state, self.supervisor
        late = (t - self._deadline) * 1e6 if self._deadline is not None else 0.0
        comp = (time.perf_counter() - self._wall0) * 1e6 if self._wall0 is not None else 0.0
        log.row([t - self.t_start, self.cycle, sup.state, sup.fault, sup.degraded, float(self.using_fallback),
                      st.tilt[0], st.tilt[1], *self.i_cmd, late, comp, self.overruns, n_frames, *st.wheel_angle,
                      *self.obs.tolist(), *self.prev_action])

    # ------------------------------------------------------------------------------------------
    _deadline: float | None = None
    _wall0: float | None = None
    t_start: float = 0.0
    """the clock's time when :meth:`run` started (console lines count from it)"""
    #: cycle start times kept by an open-ended run (the newest ones; 10 min at 1 kHz)
    STARTS_RING = 600_000

    @property
    def cycle_starts(self) -> np.ndarray:
        """s: the start times of the cycles run (the newest ``STARTS_RING`` of an open-ended run), in order."""
        n, a = self._n_starts, self._starts
        if n <= a.size:
            return a[:n]
        k = n % a.size
        return np.concatenate([a[k:], a[:k]])

    def run(self, seconds: float | None = None, stop: threading.Event | None = None) -> RunResult:
        """Run cycles until ``seconds`` of clock time passed, ``stop`` is set, or (with
        ``stop_on_fault_after_s``) that long after a fault. Always ends by sending zero currents."""
        cfg, clock, sup = self.cfg, self.clock, self.supervisor
        if seconds is not None and not (isinstance(seconds, (int, float)) and math.isfinite(seconds)
                                        and seconds >= 0):
            raise ValueError(f"seconds must be a finite number >= 0 or None, got {seconds!r}")
        real = isinstance(clock, RealClock)
        old_si = sys.getswitchinterval()
        gc_was = gc.isenabled()
        if real and cfg.switch_interval:
            sys.setswitchinterval(cfg.switch_interval)
        if real and cfg.gc_off:
            gc.collect()
            gc.freeze()
            gc.disable()
        if cfg.auto_arm:
            sup.request_arm()
        period = cfg.period
        t_start = self.t_start = clock.now()
        k = 1
        self.running = True
        perf = time.perf_counter
        # the ring: a run longer than STARTS_RING cycles keeps the newest ones (no allocation of seconds' size)
        n_max = min(int(seconds / period) + 16, self.STARTS_RING) if seconds is not None else self.STARTS_RING
        if self._starts.size < n_max:
            self._starts = np.zeros(n_max)
        starts = self._starts
        ring = starts.size
        try:
            while self.running:
                deadline = t_start + k * period
                if seconds is not None and deadline > t_start + seconds + 1e-12:
                    break
                if stop is not None and stop.is_set():
                    break
                clock.sleep_until(deadline)
                self._wall0 = perf()
                t = clock.now()
                late = t - deadline
                if late >= period:  # missed deadlines: skip them, never burst to catch up
                    skip = int(late / period)
                    self.missed += skip
                    self.overruns += 1
                    k += skip
                self._deadline = deadline
                starts[self._n_starts % ring] = t
                self._n_starts += 1
                self.step(t, late)
                if cfg.auto_arm and sup.state not in (*ACTIVE, FAULT) and not sup._arm_request:
                    sup.request_arm()
                if self.printer is not None:
                    self.printer(self, t)
                if (cfg.stop_on_fault_after_s is not None and sup.state == FAULT
                        and t - sup.fault_time >= cfg.stop_on_fault_after_s):
                    break
                k += 1
        finally:
            self.running = False
            self.shutdown()
            if real:
                sys.setswitchinterval(old_si)
                if cfg.gc_off:
                    gc.unfreeze()
                    if gc_was:
                        gc.enable()
        return self.result()

    def shutdown(self) -> None:
        """Zero currents, several times, before letting go of the bus; close the log."""
        t = self.clock.now()
        sent: list[bool] = []
        for _ in range(self.limits.safe_stop_frames):
            self._send(P.ZERO_CURRENTS, sent)
        if sent:
            self.supervisor.record_sends(sent, t)
        if self.log is not None:
            self.log.close()
            self.log = None

    def result(self) -> RunResult:
        sup = self.supervisor
        starts = np.asarray(self.cycle_starts)
        stats = {}
        if starts.size > 2:
            per = np.diff(starts)
            dev = np.abs(per - self.cfg.period)
            stats = {"period_mean_ms": float(per.mean() * 1e3),
                     "period_p99_dev_ms": float(np.percentile(dev, 99) * 1e3),
                     "period_max_dev_ms": float(dev.max() * 1e3)}
        pc = np.asarray(self.policy_cpu) * 1e6
        pcs = ({"p50": float(np.percentile(pc, 50)), "p99": float(np.percentile(pc, 99)), "max": float(pc.max())}
               if pc.size else {})
        return RunResult(self.cycle, self.overruns, self.missed, sup.fault, FAULT_NAMES.get(sup.fault, "?"),
                         sup.fault_time, sup.fault_detail, sup.armed_at, list(sup.events), dict(self.counters),
                         stats, degraded=sup.degraded, degraded_name=DEGRADE_NAMES.get(sup.degraded, "?"),
                         degraded_time=sup.degraded_time, degraded_detail=sup.degraded_detail,
                         state=STATE_NAMES[sup.state], gaps={k: v for k, v in sup.gaps.items() if v},
                         late_max_ms=sup.late_max * 1e3, policy_cpu_us=pcs, t_start=self.t_start)


def print_status(every_s: float = 0.5):
    """A printer for :meth:`Runtime.run` (dry-run and CLI): one line every ``every_s``."""
    last = [-math.inf]

    def _print(rt: Runtime, t: float) -> None:
        if t - last[0] < every_s:
            return
        last[0] = t
        st, sup = rt.state, rt.supervisor
        stale = st.stale(t)
        print(f"t={t:8.3f} {STATE_NAMES[sup.state]:8s} fault={sup.fault:2d} pitch={st.tilt[0]:+.4f} "
              f"roll={st.tilt[1]:+.4f} d={st.spacing:.4f} w=[{', '.join(f'{w:+6.2f}' for w in st.wheel_speed)}] "
              f"cmd=[{', '.join(f'{c:+.2f}' for c in st.cmd_raw)}] en={int(st.enable)} "
              f"i=[{', '.join(f'{i:+5.2f}' for i in rt.i_cmd)}] T={max(st.esc_temp)}C frames={rt.counters['frames']} "
              f"stale={','.join(stale) if stale else '-'}", flush=True)

    return _print


__all__ = ["RealClock", "VirtualClock", "RuntimeConfig", "Runtime", "RobotLike", "check_policy", "coerce_action",
           "CsvLog", "RunResult", "print_status", "FAULTS", "FAULT", "DEGRADED", "events_path", "HoldingSpeedLoop"]
