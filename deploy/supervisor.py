"""Safety supervisor of the robot runtime: arming, limits, watchdogs and the three reactions by consequence.

States (``Supervisor.state``)::

    DISARMED --(enable off->on, all checks pass)--> ARMING --(arm_hold_s of passing checks)--> ARMED
       ^                                               |                                      |   |
       |                                               `---- a check fails: back to DISARMED  |   | fallback-class
       |                                                                                      |   v
       `--- rearm(): explicit, fault cleared ---- FAULT (latched, zero current) <--- zero-class --- DEGRADED (latched)

A balancing robot at zero current falls (in ~1.5 s from 1 mrad, :mod:`deploy.budgets`), so every problem gets the
mildest reaction that is still safe (``docs/deploy.md`` tabulates them with their budgets):

* **tolerate** -- a gap shorter than its budget (late cycles, a source late or missing for a while): the runtime
  holds the last values (an ESC's wheel keeps its last current), the supervisor counts it and logs a ``GAP`` event
  when it starts and ends. No state change.
* **fallback** (:meth:`degrade`) -- a policy fault (exception, NaN/inf, wrong type/shape, complex, over its CPU
  budget), lasting degraded timing, a loop stall longer than the gap budget, an auxiliary source lost (draw-wire,
  operator command, heartbeat), sustained current oscillation or saturation, a hot ESC: state ``DEGRADED``,
  latched. The runtime switches to the always-loaded fallback balancer and its delay-tolerant speed loop, ramps
  the operator command to zero and keeps balancing.
* **zero current** (:meth:`trip`) -- only where balancing is impossible or unsafe: the IMU or an ESC lost for longer
  than the gap budget or frozen, tilt or wheel speed past the limit, estop / ``imu_ok`` = 0 / enable released,
  current feedback contradicting the commands, a stalled motor, over-temperature, bus off (error bursts, failed
  sends), an oscillation or saturation that the fallback did not end, the fallback itself failing. State
  ``FAULT``, latched: the runtime sends ``safe_stop_frames`` zero frames in the cycle of detection and a zero frame
  every cycle after, until :meth:`rearm`.

One decision per cycle: the runtime calls :meth:`Supervisor.judge` once with the cycle's inputs (the frames in
:class:`RobotState`, the cycle's lateness, the bus errors of the drain) and gets a :class:`Decision` -- state,
reason, which controller computes the currents, their limit, the policy's CPU limit. It runs that controller (a
policy that fails hands over to the fallback in the same cycle, as the decision's CPU limit and the fallback class
say) and hands what happened (:class:`CycleReport`) and the currents to :meth:`Supervisor.judge_output`, which
records the controllers' faults, clamps, runs the actuation checks and completes the decision with the currents to
send (or the safe-stop burst). The runtime sends once and reports the sends' outcome (:meth:`record_sends`: a
failed send counts toward bus off). The supervisor never calls the runtime; the runtime never changes the
supervisor's state but through these three calls.

:meth:`clamp` is the last stage before the codec: zero unless ARMED or DEGRADED, any non-finite value trips, the
rest is clamped to +-``current_limit`` and rounded *toward zero* to whole C620 counts, so no payload ever decodes to
more than the limit (3 A stays 2.99927 A, never 3.00049 A; property-tested in ``tests/test_supervisor.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from deploy import protocol as P
from deploy.budgets import gap_budget
from deploy.state import STALE_AFTER, RobotState
from odd_gym.drive import MotorModel
from odd_gym.params import C620_MAX_CURRENT_A, RobotParams

DISARMED, ARMING, ARMED, FAULT, DEGRADED = 0, 1, 2, 3, 4
STATE_NAMES = ("DISARMED", "ARMING", "ARMED", "FAULT", "DEGRADED")
#: states in which currents may be non-zero
ACTIVE = (ARMED, DEGRADED)

#: Zero-current fault codes (the CSV's ``fault`` column). 0 = no fault. Codes of older logs keep their meaning.
FAULTS = {
    "none": 0,
    "stale_esc1": 1, "stale_esc2": 2, "stale_esc3": 3, "stale_esc4": 4,
    "stale_imu_rates": 5, "stale_imu_attitude": 6, "stale_imu_accel": 7,
    "frozen_esc": 11,
    "tilt": 20, "wheel_speed": 21,
    "non_finite": 30,
    "estop": 40, "imu_not_ok": 41, "disabled": 43,
    "bus_errors": 50, "send_failed": 51, "malformed_frames": 52,
    "fallback_failed": 71,
    "over_temperature": 80, "stall": 81, "current_mismatch": 82, "oscillation": 83, "saturation": 84,
}
FAULT_NAMES = {v: k for k, v in FAULTS.items()}

#: Fallback (DEGRADED) reason codes (the CSV's ``degraded`` column). 0 = not degraded.
DEGRADES = {
    "none": 0,
    "stale_draw_wire": 8, "stale_cmd_input": 9, "stale_heartbeat": 10,
    "spacing": 22, "draw_wire_not_ok": 42,
    "loop_stall": 60, "timing": 61,
    "policy_error": 70, "policy_output": 72, "policy_overtime": 73,
    "esc_hot": 85, "oscillation": 86, "saturation": 87,
}
DEGRADE_NAMES = {v: k for k, v in DEGRADES.items()}

#: Sources the balance needs (ESC feedback for the speed loop, IMU for the tilt): lost beyond the gap budget -> FAULT.
CRITICAL_SOURCES = ("esc1", "esc2", "esc3", "esc4", "imu_rates", "imu_attitude", "imu_accel")
#: Sources it does not need: lost beyond their protocol stale bound -> DEGRADED (hold, zero command).
AUX_SOURCES = ("draw_wire", "cmd_input", "heartbeat")
_ESC = ("esc1", "esc2", "esc3", "esc4")


class Event(NamedTuple):
    """One transition or tolerated gap: ``kind`` is STATE, FAULT, DEGRADED, GAP, GAP_END or INFO."""

    t: float
    kind: str
    name: str
    detail: str

    def text(self) -> str:
        return f"{self.kind} {self.name}" + (f": {self.detail}" if self.detail else "")


@dataclass(frozen=True)
class Limits:
    """Every limit, timeout and budget of the supervisor (SI units; ``docs/deploy.md`` derives them)."""

    current_limit: float = 20.0
    """A: |current| sent to any ESC is clamped to this (<= 20 A, the C620's range) and rounded toward zero."""
    max_wheel_speed: float = 55.0
    """rad/s at the wheel: any |wheel_speed| above this while active trips (no-load speed ~61.5 rad/s)."""
    max_pitch: float = 0.5
    """rad: |pitch| above this while active trips (the env ends an episode at 0.6 rad)."""
    max_roll: float = 0.35
    """rad: |roll| above this while active trips."""
    spacing_margin: float = 0.002
    """m: d outside [d_min + margin, d_max - margin] while active: fallback (the slides are passive; d is not
    needed to balance)."""
    esc_freeze_frames: int = 25
    """frames: an ESC repeating an identical 8-byte payload this many times in a row while active trips
    (a real wheel under current never holds angle, speed and current exactly for 25 ms)."""
    arm_max_pitch: float = 0.1
    """rad: arming needs |pitch| below this (robot held upright)."""
    arm_max_wheel_speed: float = 2.0
    """rad/s: arming needs every wheel slower than this."""
    arm_hold_s: float = 0.1
    """s: the arming checks must pass continuously this long before currents are enabled."""
    arm_grace_s: float = 0.5
    """s: an enable toggle refused by a check (a source late for a moment) keeps asking this long while the enable
    stays on; after that the operator toggles again."""
    max_bus_errors: int = 20
    """error frames / recv errors within ``bus_error_window_s`` that trip (bus off)."""
    bus_error_window_s: float = 0.1
    max_malformed: int = 20
    """malformed known frames (wrong length, out-of-range field) within ``bus_error_window_s`` that trip."""
    max_send_failures: int = 3
    """consecutive failed 0x200 sends that trip (bus off / transmit queue full)."""
    safe_stop_frames: int = 5
    """zero-current frames sent back-to-back in the cycle a fault latches (then one per cycle while latched)."""
    # --- budgets (deploy.budgets) ------------------------------------------------------------------------
    gap_budget_s: float = 0.05
    """s: longest hold of a balance-critical source (ESC, IMU) or loop stall tolerated: ``tau ln 1.25``."""
    esc_hold_after_s: float = 0.0025
    """s: an ESC frame older than this (2 frames missed) freezes that wheel's current and speed-loop integrator
    until the ESC reports again (the speed loop must not integrate a frozen speed)."""
    max_mean_late_s: float = 0.001
    """s: mean cycle lateness (EMA over ``late_window_s``) above this is lasting degraded timing -> fallback: the
    nominal speed loop tolerates 1 ms of added feedback delay and oscillates with 2 ms (``simrobot.fault_suite``)."""
    late_window_s: float = 0.5
    policy_cpu_budget_s: float = 1e-3
    """s: CPU time of one ``policy.act`` call (thread time: preemption is not the policy's fault) above which it
    counts as over budget (a call longer than the 1 ms cycle makes the loop miss a deadline);
    ``policy_overtime_max`` such calls within 1 s -> fallback."""
    policy_overtime_max: int = 3
    policy_cpu_hard_s: float = 0.025
    """s: one call using this much CPU -> fallback at once (half the gap budget: a call that blocks the loop this
    long is a danger by itself; a single call of a few ms is a tolerated late cycle, and a VM's host can stretch
    any call's measured CPU time by milliseconds)."""
    command_ramp_s: float = 1.0
    """s: in DEGRADED the operator command ramps linearly from its last value to zero over this long."""
    oscillation_amplitude: float = 0.25
    """share of ``current_limit`` (at least 2 A): a sign reversal of a wheel's current between +-this counts."""
    oscillation_reversals: float = 8.0
    """reversals (leaky count, time constant ``oscillation_window_s``) above which the currents oscillate:
    -> fallback (its 6 Hz speed loop tolerates 10 ms of delay); still above this ``oscillation_fault_s`` later, and
    still reversing -> FAULT."""
    oscillation_window_s: float = 0.2
    oscillation_fault_s: float = 1.0
    oscillation_active_s: float = 0.03
    """s: ... an oscillation counts as still there while its last reversal is this recent (a decaying one stops
    reversing once its amplitude falls below the threshold)."""
    saturation_degrade_s: float = 1.0
    """s: a wheel's command at the current limit continuously this long -> fallback (command to zero)."""
    saturation_fault_s: float = 3.0
    """s: ... this long -> FAULT (the wheel cannot follow; the motor heats)."""
    esc_warn_temp_C: int = 80
    """deg C: an ESC's reported motor temperature at or above this -> fallback (command to zero, less current).
    A chosen margin below ``esc_max_temp_C``, not a datasheet figure: set it for the robot."""
    esc_max_temp_C: int = 100
    """deg C: at or above this -> FAULT."""
    stall_current_share: float = 0.5
    """share of ``current_limit``: a wheel commanded at least this much ..."""
    stall_speed: float = 0.5
    """rad/s: ... turning slower than this ..."""
    stall_s: float = 0.5
    """s: ... continuously this long is stalled -> FAULT."""
    mismatch_margin_A: float = 4.0
    """A: the ESC's reported torque current may differ from the expected one (the C620/M3508 model
    :class:`odd_gym.drive.MotorModel` run on the sent commands: current-loop lag, voltage limit) by
    max(this, ``mismatch_share`` x expected) ..."""
    mismatch_share: float = 0.35
    mismatch_s: float = 0.025
    """s: ... a larger difference lasting this long contradicts the commands -> FAULT."""

    def __post_init__(self) -> None:
        if not 0.0 < self.current_limit <= C620_MAX_CURRENT_A:
            raise ValueError(f"current_limit must lie in (0, {C620_MAX_CURRENT_A}] A, got {self.current_limit}")

    @classmethod
    def for_params(cls, params: RobotParams, **changes) -> Limits:
        """The limits of ``params``'s robot: current limit, wheel-speed limit and the gap budget from it."""
        lim = min(float(params.max_current), C620_MAX_CURRENT_A)
        kw: dict[str, Any] = {"current_limit": lim, "max_wheel_speed": 0.9 * float(params.no_load_wheel_speed),
                              "gap_budget_s": gap_budget(params)}
        kw.update(changes)
        return cls(**kw)


class Decision:
    """What the supervisor decided for one cycle (:meth:`Supervisor.judge`, completed by
    :meth:`Supervisor.judge_output`); the runtime acts on it once. One instance per supervisor, updated in place."""

    __slots__ = ("state", "reason", "controller", "current_limit", "policy_cpu_limit_s", "currents", "safe_stop",
                 "stop_if_send_fails")

    def __init__(self) -> None:
        self.state = DISARMED
        self.reason = ""
        """the latched fault's or fallback's name ("" when neither)"""
        self.controller: str | None = None
        """who computes the currents: "policy", "fallback", or None (no controller: zero current)"""
        self.current_limit = 0.0
        """A: the currents are clamped to +-this (0 unless ARMED or DEGRADED)"""
        self.policy_cpu_limit_s = math.inf
        """s: a policy call using more CPU than this hands over to the fallback in the same cycle (what
        :meth:`Supervisor.note_policy_time` would degrade on now)"""
        self.currents = [0.0, 0.0, 0.0, 0.0]
        """A, robot convention (:meth:`Supervisor.judge_output`): what goes on the bus -- clamped and rounded toward
        zero, zeros in FAULT"""
        self.safe_stop = False
        """send the safe-stop burst (``safe_stop_frames`` zero frames) now: a fault latched and had none yet"""
        self.stop_if_send_fails = False
        """this cycle's frame failing to send is one failure too many (bus off): send the burst at once"""


class CycleReport:
    """What the runtime's controllers did in one cycle, for :meth:`Supervisor.judge_output`. Reused (``clear``)."""

    __slots__ = ("bad_observation", "fallback_error", "policy_error", "policy_output", "policy_cpu", "loop_error")

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.bad_observation = False
        """the observation was not finite (no controller ran)"""
        self.fallback_error: str | None = None
        """the fallback, in control, raised or gave no action (no controller left)"""
        self.policy_error: str | None = None
        """the policy raised"""
        self.policy_output: str | None = None
        """the policy's output is no action (NaN/inf, wrong type or shape, complex)"""
        self.policy_cpu: float | None = None
        """s: CPU time of the policy's call that gave a valid action"""
        self.loop_error: str | None = None
        """the speed loop refused its inputs (NaN)"""


def round_toward_zero(amps: float) -> float:
    """``amps`` rounded toward zero to a whole C620 count (20/16384 A): the codec then encodes it exactly."""
    return math.trunc(amps / P.AMPS_PER_COUNT) * P.AMPS_PER_COUNT


class Supervisor:
    """Arming state machine and checks. Per cycle the runtime calls :meth:`judge` (the inputs: a
    :class:`Decision`), :meth:`judge_output` (the controllers' report and currents: the decision completed) and
    :meth:`record_sends`, once each; :meth:`update`, :meth:`check_actuation`, :meth:`clamp`, :meth:`note_late` and
    :meth:`note_policy_time` are their parts (public for the tests)."""

    def __init__(self, params: RobotParams, limits: Limits | None = None, require_cmd_input: bool = True,
                 period: float = 0.001) -> None:
        self.params = params
        self.limits = lim = limits if limits is not None else Limits.for_params(params)
        self.require_cmd_input = require_cmd_input
        self.period = float(period)
        self._d_lo = params.d_min + lim.spacing_margin
        self._d_hi = params.d_max - lim.spacing_margin
        self.state = DISARMED
        self.fault = 0
        self.fault_time = math.nan
        self.fault_detail = ""
        self.degraded = 0
        self.degraded_time = math.nan
        self.degraded_detail = ""
        self.armed_at = math.nan
        self._arming_since = math.nan
        self._enable_prev = True  # an enable switch already on at start-up does not arm: it must be toggled
        self._arm_request = False
        self._arm_until = -math.inf
        self._err_times: list[float] = []
        self._malformed_times: list[float] = []
        self.send_failures = 0
        self.just_tripped = False
        self.just_degraded = False
        self.log: list[Event] = []
        self._decision = Decision()
        self._was_active = False
        self._fallback_in_control = False
        self._burst_done = False
        self._crit = [s for s in CRITICAL_SOURCES]
        self._aux = [s for s in AUX_SOURCES if require_cmd_input or s != "cmd_input"]
        self._sources = self._crit + self._aux
        # per source: a GAP starts after gap_from (s) without a fresh frame; it is lost after lost_after (s)
        self.gap_from = {s: STALE_AFTER[s] for s in self._crit}
        self.gap_from.update({s: 0.5 * STALE_AFTER[s] for s in self._aux})
        self.lost_after = {s: lim.gap_budget_s for s in self._crit}
        self.lost_after.update({s: STALE_AFTER[s] for s in self._aux})
        self._in_gap = dict.fromkeys(self._sources, False)
        self._gap_t0 = dict.fromkeys(self._sources, 0.0)
        self._degrade_seen: set[str] = set()
        self.gaps = dict.fromkeys(self._sources, 0)
        self.gap_max = dict.fromkeys(self._sources, 0.0)
        self._late_ema = 0.0
        self._late_alpha = min(1.0, self.period / lim.late_window_s)
        self.late_max = 0.0
        self._policy_over: list[float] = []
        # actuation checks (check_actuation)
        self._osc_decay = math.exp(-self.period / lim.oscillation_window_s)
        self._osc_h = max(lim.oscillation_amplitude * lim.current_limit, 2.0)
        self._expect = MotorModel(params)
        self.reset_actuation()

    # ------------------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.state == ARMED

    @property
    def active(self) -> bool:
        """Currents may be non-zero (ARMED or DEGRADED)."""
        return self.state == ARMED or self.state == DEGRADED

    @property
    def events(self) -> list[tuple[float, str]]:
        """``(t, text)`` of every event (the CLI's summary)."""
        return [(e.t, e.text()) for e in self.log]

    def _event(self, t: float, kind: str, name: str, detail: str = "") -> None:
        self.log.append(Event(t, kind, name, detail))

    def trip(self, t: float, name: str, detail: str = "") -> None:
        """Zero current: latch a fault (the first one is kept). The runtime sends the safe-stop burst."""
        if self.state == FAULT:
            return
        self.state = FAULT
        self.fault = FAULTS[name]
        self.fault_time = t
        self.fault_detail = detail
        self.just_tripped = True
        self._event(t, "FAULT", name, detail)

    def degrade(self, t: float, name: str, detail: str = "") -> None:
        """Fallback: from ARMED to DEGRADED (latched; the first reason is kept, later ones are logged)."""
        if self.state == DEGRADED:
            if DEGRADES[name] != self.degraded and name not in self._degrade_seen:
                self._degrade_seen.add(name)
                self._event(t, "INFO", name, f"also: {detail}")
            return
        if self.state != ARMED:
            return
        self.state = DEGRADED
        self.degraded = DEGRADES[name]
        self.degraded_time = t
        self.degraded_detail = detail
        self._degrade_seen = {name}
        self.just_degraded = True
        self._event(t, "DEGRADED", name, detail)

    def request_arm(self) -> None:
        """Arm without the enable switch (the simulator's and tests' ``--arm`` path; same checks)."""
        self._arm_request = True

    def rearm(self, t: float) -> bool:
        """Explicit recovery. From FAULT: back to DISARMED (arming then needs the enable toggle or
        :meth:`request_arm` again). From DEGRADED: back to ARMED (the runtime resets and restarts the policy).
        Returns False in any other state."""
        if self.state == FAULT:
            self.state = DISARMED
            self.fault = 0
            self.fault_detail = ""
            self._enable_prev = True
            self._arming_since = math.nan
            self._arm_until = -math.inf
            self._event(t, "STATE", "REARM", "fault cleared, DISARMED")
            return True
        if self.state == DEGRADED:
            self.state = ARMED
            self.degraded = 0
            self.degraded_detail = ""
            self.reset_actuation()
            self._late_ema = 0.0
            self._policy_over.clear()
            self._event(t, "STATE", "REARM", "degraded cleared, ARMED")
            return True
        return False

    def warm_up(self) -> None:
        """Run the expected-current model once (its kernel compiles at the first call), then reset it."""
        self._expect.step_list([0.0] * 4, [0.0] * 4, self.period)
        self.reset_actuation()

    def reset_actuation(self) -> None:
        """Clear the actuation checks' memory (on arming and on a change of controller)."""
        self._osc_sign = [0, 0, 0, 0]
        self.osc_count = [0.0, 0.0, 0.0, 0.0]
        self._osc_last = -math.inf
        self._sat_since = [math.nan] * 4
        self._stall_since = [math.nan] * 4
        self._mismatch_since = [math.nan] * 4
        self._expect.reset()
        self._prev_sent = [0.0, 0.0, 0.0, 0.0]

    # ------------------------------------------------------------------------------------------
    def note_bus_error(self, t: float) -> None:
        self._err_times.append(t)

    def note_malformed(self, t: float) -> None:
        self._malformed_times.append(t)

    def note_send(self, ok: bool, t: float) -> None:
        self.send_failures = 0 if ok else self.send_failures + 1
        if self.send_failures >= self.limits.max_send_failures:
            self.trip(t, "send_failed", f"{self.send_failures} consecutive 0x200 sends failed (bus off?)")

    def note_late(self, late_s: float, t: float) -> None:
        """A cycle started ``late_s`` after its deadline: a stall beyond the gap budget, or a mean lateness above
        ``max_mean_late_s``, is degraded timing (fallback); anything less is tolerated."""
        lim = self.limits
        if late_s > self.late_max:
            self.late_max = late_s
        self._late_ema += (late_s - self._late_ema) * self._late_alpha
        if self.state != ARMED:
            return
        if late_s > lim.gap_budget_s:
            self.degrade(t, "loop_stall", f"cycle started {late_s * 1e3:.1f} ms late "
                                          f"(gap budget {lim.gap_budget_s * 1e3:.0f} ms)")
        elif self._late_ema > lim.max_mean_late_s:
            self.degrade(t, "timing", f"mean lateness {self._late_ema * 1e3:.2f} ms over "
                                      f"{lim.late_window_s:.1f} s (limit {lim.max_mean_late_s * 1e3:.1f} ms)")

    def note_policy_time(self, cpu_s: float, t: float) -> None:
        """CPU time of one policy call: over budget too often, or once far over -> fallback."""
        lim = self.limits
        if cpu_s <= lim.policy_cpu_budget_s:
            return
        if cpu_s > lim.policy_cpu_hard_s:
            self.degrade(t, "policy_overtime", f"one call used {cpu_s * 1e3:.2f} ms of CPU "
                                               f"(limit {lim.policy_cpu_hard_s * 1e3:.1f} ms)")
            return
        ts = self._policy_over
        ts.append(t)
        while ts and ts[0] < t - 1.0:
            ts.pop(0)
        if len(ts) >= lim.policy_overtime_max:
            self.degrade(t, "policy_overtime", f"{len(ts)} calls over {lim.policy_cpu_budget_s * 1e3:.2f} ms "
                                               f"of CPU within 1 s (last {cpu_s * 1e3:.2f} ms)")

    # ------------------------------------------------------------------------------------------
    def _arm_problem(self, st: RobotState, t: float) -> str | None:
        """Why arming is refused now (every source fresh, heartbeat healthy, upright, still, d in range), or None."""
        lim = self.limits
        for s in self._sources:
            age = t - st.last_rx[s]
            if age > STALE_AFTER[s]:
                return f"no fresh {s} frame for {age * 1e3:.1f} ms (limit {STALE_AFTER[s] * 1e3:.0f})"
        status = st.status
        if status & P.STATUS_ESTOP:
            return "heartbeat estop bit"
        if not status & P.STATUS_IMU_OK:
            return "heartbeat imu_ok = 0"
        if not status & P.STATUS_DRAW_WIRE_OK:
            return "heartbeat draw_wire_ok = 0"
        for v in (*st.tilt, *st.gyro, *st.accel, *st.wheel_speed, st.spacing, st.spacing_rate, *st.command):
            if not -math.inf < v < math.inf:
                return "non-finite measurement"
        if abs(st.tilt[0]) > lim.arm_max_pitch:
            return f"pitch {st.tilt[0]:.3f} rad > arming limit {lim.arm_max_pitch}"
        if max(abs(w) for w in st.wheel_speed) > lim.arm_max_wheel_speed:
            return "a wheel turns faster than the arming limit"
        if not self._d_lo <= st.spacing <= self._d_hi:
            return f"d = {st.spacing:.4f} m outside [{self._d_lo:.3f}, {self._d_hi:.3f}]"
        if max(st.esc_temp) >= lim.esc_warn_temp_C:
            return f"ESC temperature {max(st.esc_temp)} degC >= {lim.esc_warn_temp_C}"
        return None

    def _check_sources(self, st: RobotState, t: float) -> None:
        """Gaps (tolerated, logged: one GAP / GAP_END event per cycle for every source starting / ending one) and
        lost sources (critical: trip; auxiliary: degrade)."""
        lr = st.last_rx
        started: list[str] = []
        ended: list[str] = []
        longest = 0.0
        for s in self._sources:
            last = lr[s]
            age = t - last
            if age > self.gap_from[s]:
                if not self._in_gap[s]:
                    self._in_gap[s] = True
                    self._gap_t0[s] = last
                    self.gaps[s] += 1
                    started.append(s)
                lost = self.lost_after[s]
                if age > lost:
                    if s in CRITICAL_SOURCES:
                        self.trip(t, f"stale_{s}", f"no fresh {s} frame for {age * 1e3:.1f} ms "
                                                   f"(gap budget {lost * 1e3:.0f} ms)")
                        return
                    what = {"cmd_input": "operator command", "draw_wire": "draw-wire",
                            "heartbeat": "heartbeat"}[s]
                    self.degrade(t, f"stale_{s}", f"{what} lost for {age * 1e3:.0f} ms (limit {lost * 1e3:.0f})")
            elif self._in_gap[s]:
                self._in_gap[s] = False
                dur = last - self._gap_t0[s]
                self.gap_max[s] = max(self.gap_max[s], dur)
                longest = max(longest, dur)
                ended.append(s)
        if started:
            ages = [t - lr[s] for s in started]
            self._event(t, "GAP", "+".join(started), f"no fresh frame for {max(ages) * 1e3:.1f} ms: holding the "
                                                      "last values")
        if ended:
            self._event(t, "GAP_END", "+".join(ended), f"fresh again, {longest * 1e3:.1f} ms between frames")

    def _check_active(self, st: RobotState, t: float) -> None:
        """The checks while currents flow (ARMED / DEGRADED)."""
        lim = self.limits
        self._check_sources(st, t)
        if self.state == FAULT:
            return
        status = st.status
        if status & P.STATUS_ESTOP:
            return self.trip(t, "estop", "heartbeat estop bit")
        if not status & P.STATUS_IMU_OK:
            return self.trip(t, "imu_not_ok", "heartbeat imu_ok = 0")
        for v in (*st.tilt, *st.gyro, *st.accel, *st.wheel_speed, st.spacing, st.spacing_rate, *st.command):
            if not -math.inf < v < math.inf:
                return self.trip(t, "non_finite", "non-finite measurement")
        pitch, roll = st.tilt
        if abs(pitch) > lim.max_pitch or abs(roll) > lim.max_roll:
            return self.trip(t, "tilt", f"pitch {pitch:.3f} rad, roll {roll:.3f} rad")
        ws = max(abs(w) for w in st.wheel_speed)
        if ws > lim.max_wheel_speed:
            return self.trip(t, "wheel_speed", f"|wheel speed| {ws:.1f} rad/s")
        for i, n in enumerate(st.esc_same):
            if n >= lim.esc_freeze_frames:
                return self.trip(t, "frozen_esc", f"ESC {i + 1} repeated one payload {n} times")
        temp = max(st.esc_temp)
        if temp >= lim.esc_max_temp_C:
            return self.trip(t, "over_temperature", f"ESC {st.esc_temp.index(temp) + 1} at {temp} degC "
                                                    f"(limit {lim.esc_max_temp_C})")
        if temp >= lim.esc_warn_temp_C:
            self.degrade(t, "esc_hot", f"ESC {st.esc_temp.index(temp) + 1} at {temp} degC "
                                       f"(warning {lim.esc_warn_temp_C})")
        if not status & P.STATUS_DRAW_WIRE_OK:
            self.degrade(t, "draw_wire_not_ok", "heartbeat draw_wire_ok = 0")
        if not self._d_lo <= st.spacing <= self._d_hi:
            self.degrade(t, "spacing", f"d = {st.spacing:.4f} m outside [{self._d_lo:.3f}, {self._d_hi:.3f}]")

    def _window(self, times: list[float], t: float, n_max: int, name: str) -> None:
        w = self.limits.bus_error_window_s
        while times and times[0] < t - w:
            times.pop(0)
        if len(times) >= n_max:
            self.trip(t, name, f"{len(times)} in {w * 1e3:.0f} ms")

    def update(self, st: RobotState, t: float) -> int:
        """Run the checks for the cycle at ``t``; return the state. Call after ingesting the cycle's frames."""
        self.just_tripped = False
        self.just_degraded = False
        self._window(self._err_times, t, self.limits.max_bus_errors, "bus_errors")
        self._window(self._malformed_times, t, self.limits.max_malformed, "malformed_frames")
        enable = st.enable if self.require_cmd_input else True
        rising = enable and not self._enable_prev
        falling = self._enable_prev and not enable
        self._enable_prev = enable
        if self.state == FAULT:
            return FAULT
        if self.state in ACTIVE:
            if self.require_cmd_input and falling:
                self.trip(t, "disabled", "enable switch released")
                return FAULT
            self._check_active(st, t)
            return self.state
        # DISARMED / ARMING
        p = self._arm_problem(st, t)
        if rising:  # the operator's request stands for arm_grace_s while the enable stays on
            self._arm_until = t + self.limits.arm_grace_s
        if not enable:
            self._arm_until = -math.inf
        pending = t <= self._arm_until
        if self.state == DISARMED:
            if (rising or pending or self._arm_request) and p is None:
                self.state = ARMING
                self._arming_since = t
                self._event(t, "STATE", "ARMING")
            elif (rising or self._arm_request) and p is not None:
                self._event(t, "INFO", "arming refused", p + (f" (retrying for {self.limits.arm_grace_s:.1f} s)"
                                                               if rising else ""))
            elif self._arm_until != -math.inf and not pending:
                self._arm_until = -math.inf
                self._event(t, "INFO", "arming given up", f"{p}: toggle enable to try again")
            self._arm_request = False
        elif self.state == ARMING:
            if p is not None or (self.require_cmd_input and not enable):
                self.state = DISARMED
                self._event(t, "INFO", "arming aborted", (p or "enable released")
                            + (" (retrying)" if pending and p is not None else ""))
            elif t - self._arming_since >= self.limits.arm_hold_s:
                self.state = ARMED
                self.armed_at = t
                st.esc_same = [0, 0, 0, 0]  # a wheel at rest repeats its payload: count only while armed
                self.reset_actuation()
                self._in_gap = dict.fromkeys(self._sources, False)
                self._late_ema = 0.0
                self._event(t, "STATE", "ARMED")
        return self.state

    # ------------------------------------------------------------------------------------------
    def judge(self, st: RobotState, t: float, late_s: float | None = None, bus_errors: int = 0,
              malformed: int = 0) -> Decision:
        """The cycle's inputs, judged once: the lateness of its start (``late_s``; None: not rated), the bus errors
        and malformed frames of its drain, the frames (``st``). Returns the decision for the controllers (state,
        reason, controller, current limit, policy CPU limit); :meth:`judge_output` completes it."""
        if late_s is not None:
            self.note_late(late_s, t)
        for _ in range(bus_errors):
            self._err_times.append(t)
        for _ in range(malformed):
            self._malformed_times.append(t)
        state = self.update(st, t)
        active = state == ARMED or state == DEGRADED
        if active and not self._was_active:  # armed: the policy starts afresh
            self._fallback_in_control = False
        self._was_active = active
        if state != FAULT:
            self._burst_done = False
        if state == DEGRADED and not self._fallback_in_control:
            self._hand_over()
        elif state == ARMED and self._fallback_in_control:  # rearm() from DEGRADED: the policy again
            self._fallback_in_control = False
        d = self._decision
        d.state = state
        d.reason = (FAULT_NAMES[self.fault] if state == FAULT else
                    DEGRADE_NAMES[self.degraded] if state == DEGRADED else "")
        d.controller = None if not active else ("fallback" if self._fallback_in_control else "policy")
        d.current_limit = self.limits.current_limit if active else 0.0
        d.policy_cpu_limit_s = self._policy_cpu_limit(t)
        d.currents = [0.0, 0.0, 0.0, 0.0]
        d.safe_stop = d.stop_if_send_fails = False
        return d

    def _hand_over(self) -> None:
        """DEGRADED: the fallback takes control (the runtime's bumpless hand-over); the actuation checks start
        afresh on its currents."""
        self._fallback_in_control = True
        self.reset_actuation()

    def _policy_cpu_limit(self, t: float) -> float:
        """s: the CPU time of a policy call at ``t`` above which :meth:`note_policy_time` degrades."""
        lim = self.limits
        ts = self._policy_over
        n = len(ts)
        for x in ts:  # the calls still in the 1 s window at t
            if x >= t - 1.0:
                break
            n -= 1
        if n + 1 >= lim.policy_overtime_max:
            return lim.policy_cpu_budget_s
        return max(lim.policy_cpu_hard_s, lim.policy_cpu_budget_s)

    def judge_output(self, currents, report: CycleReport, st: RobotState, t: float) -> Decision:
        """What the cycle's controllers did (``report``) and the currents they ask for (A, robot convention),
        judged once: a non-finite observation, a failed fallback or a speed loop refusing its inputs trips, a
        policy fault degrades (the runtime already handed over); the currents are clamped (:meth:`clamp`) and the
        actuation checks run (:meth:`check_actuation`). Completes and returns the cycle's decision: the currents to
        send, or zeros and the safe-stop burst once a fault latched."""
        r = report
        if r.bad_observation:
            self.trip(t, "non_finite", "non-finite observation")
        elif r.fallback_error is not None:
            self.trip(t, "fallback_failed", r.fallback_error)
        elif r.policy_error is not None:
            self.degrade(t, "policy_error", r.policy_error)
        elif r.policy_output is not None:
            self.degrade(t, "policy_output", r.policy_output)
        elif r.policy_cpu is not None:
            self.note_policy_time(r.policy_cpu, t)
        if self.state == DEGRADED and not self._fallback_in_control:  # the policy's fault handed over
            self._hand_over()
        if r.loop_error is not None:
            self.trip(t, "non_finite", f"speed loop: {r.loop_error}")
        out = self.clamp(currents, t)
        if self.state != FAULT:
            self.check_actuation(out, st, t)
        d = self._decision
        d.state = self.state
        if self.state == FAULT:
            d.reason = FAULT_NAMES[self.fault]
            d.controller = None
            d.current_limit = 0.0
            d.currents = [0.0, 0.0, 0.0, 0.0]
            d.safe_stop = not self._burst_done
            self._burst_done = True
            d.stop_if_send_fails = False
        else:
            d.reason = DEGRADE_NAMES[self.degraded] if self.state == DEGRADED else ""
            if d.controller is not None:  # a policy fault of this cycle handed over
                d.controller = "fallback" if self._fallback_in_control else "policy"
            d.currents = out
            d.safe_stop = False
            d.stop_if_send_fails = self.send_failures + 1 >= self.limits.max_send_failures
        return d

    def record_sends(self, results, t: float) -> None:
        """The outcome of the cycle's sends, in order (True: sent): consecutive failures trip ``send_failed`` at
        ``max_send_failures``; the runtime sent the burst at once then (:attr:`Decision.stop_if_send_fails`)."""
        was_fault = self.state == FAULT
        for ok in results:
            self.note_send(ok, t)
        if not was_fault and self.state == FAULT:
            self._burst_done = True

    # ------------------------------------------------------------------------------------------
    def check_actuation(self, sent, st: RobotState, t: float) -> None:
        """Actuation checks on the currents about to be sent (A, robot convention, after :meth:`clamp`) and the ESC
        feedback: oscillation and saturation (fallback, then FAULT if they last), a stalled motor and current
        feedback contradicting the commands (FAULT). Call every cycle before the send: a trip here makes the
        cycle's frame the safe-stop burst."""
        if not self.active:
            self._prev_sent = [0.0, 0.0, 0.0, 0.0]
            return
        lim = self.limits
        h = self._osc_h
        decay = self._osc_decay
        sat = 0.98 * lim.current_limit
        stall_i = lim.stall_current_share * lim.current_limit
        # the current the ESCs should report now: the model of the C620 loop fed the previous cycle's command
        self._expect.step_list(self._prev_sent, st.wheel_speed, self.period)
        expect = self._expect.current
        fb = st.esc_current
        lr = st.last_rx
        fresh_after = t - lim.esc_hold_after_s
        for k in range(4):
            i = sent[k]
            fresh = lr[_ESC[k]] >= fresh_after  # a held (stale) ESC reading proves nothing about the motor
            # oscillation: leaky count of large sign reversals
            c = self.osc_count[k] * decay
            sg = 1 if i > h else (-1 if i < -h else 0)
            if sg and sg != self._osc_sign[k]:
                if self._osc_sign[k]:
                    c += 1.0
                    self._osc_last = t
                self._osc_sign[k] = sg
            self.osc_count[k] = c
            # saturation
            if abs(i) >= sat:
                if self._sat_since[k] != self._sat_since[k]:
                    self._sat_since[k] = t
            else:
                self._sat_since[k] = math.nan
            # stall: a large command, a wheel that does not turn
            if fresh and abs(i) >= stall_i and abs(st.wheel_speed[k]) < lim.stall_speed:
                if self._stall_since[k] != self._stall_since[k]:
                    self._stall_since[k] = t
            else:
                self._stall_since[k] = math.nan
            # feedback contradicting the commands
            e = abs(fb[k] - expect[k])
            if fresh and e > max(lim.mismatch_margin_A, lim.mismatch_share * abs(expect[k])):
                if self._mismatch_since[k] != self._mismatch_since[k]:
                    self._mismatch_since[k] = t
            else:
                self._mismatch_since[k] = math.nan
        self._prev_sent = list(sent)
        for k in range(4):
            if t - self._mismatch_since[k] >= lim.mismatch_s:
                return self.trip(t, "current_mismatch",
                                 f"ESC {k + 1} reports {fb[k]:+.1f} A where {expect[k]:+.1f} A is expected "
                                 f"for {(t - self._mismatch_since[k]) * 1e3:.0f} ms")
            if t - self._stall_since[k] >= lim.stall_s:
                return self.trip(t, "stall", f"wheel {k + 1} commanded {sent[k]:+.1f} A but turning "
                                             f"{st.wheel_speed[k]:+.2f} rad/s for {lim.stall_s:.1f} s")
            dur = t - self._sat_since[k]
            if dur >= lim.saturation_fault_s:
                return self.trip(t, "saturation", f"wheel {k + 1} at the current limit for {dur:.1f} s")
        osc = max(self.osc_count)
        if osc > lim.oscillation_reversals:
            k = self.osc_count.index(osc)
            if self.state == ARMED:
                self.degrade(t, "oscillation", f"wheel {k + 1} current reverses between +-{h:.1f} A at "
                                               f"~{osc / lim.oscillation_window_s:.0f}/s")
            elif (self.degraded == DEGRADES["oscillation"] and t - self.degraded_time >= lim.oscillation_fault_s
                  and t - self._osc_last < lim.oscillation_active_s):
                return self.trip(t, "oscillation", f"wheel {k + 1} current still oscillating "
                                                   f"{lim.oscillation_fault_s:.1f} s after the fallback")
        for k in range(4):
            if t - self._sat_since[k] >= lim.saturation_degrade_s:
                self.degrade(t, "saturation", f"wheel {k + 1} at the current limit for "
                                              f"{t - self._sat_since[k]:.1f} s")

    def clamp(self, currents, t: float) -> list[float]:
        """The currents to put on the bus: zero unless ARMED / DEGRADED; non-finite or not four -> trip + zero;
        clamped to the limit and rounded toward zero to whole counts (never above the limit once encoded)."""
        if not self.active:
            return [0.0, 0.0, 0.0, 0.0]
        lim = self.limits.current_limit
        out = []
        try:
            vals = [float(x) for x in currents]
        except (TypeError, ValueError):
            vals = [math.nan]
        if len(vals) != 4:
            self.trip(t, "non_finite", f"{len(vals)} currents instead of 4")
            return [0.0, 0.0, 0.0, 0.0]
        k = P.AMPS_PER_COUNT
        trunc = math.trunc
        for v in vals:
            if not -math.inf < v < math.inf:
                self.trip(t, "non_finite", f"non-finite current command {vals}")
                return [0.0, 0.0, 0.0, 0.0]
            v = lim if v > lim else (-lim if v < -lim else v)
            out.append(trunc(v / k) * k)
        return out
