"""The robot runtime's CSV log (``deploy.runtime.log_columns``, one row per 1 ms cycle) as arrays for the fit.

A log of an excitation run (``policies.excitation``) starts with the robot disarmed; the run's time starts at the
first policy step after arming (the runtime resets the policy then). :func:`read_log` keeps the armed part:

* per cycle (1 kHz): the sent currents ``i_cmd`` (A, robot convention: + rolls forward), the wheel angles;
* per policy step (every ``policy_every``-th cycle, 200 Hz): the observation the policy saw (command, IMU tilt, gyro,
  accelerometer, wheel speeds from the ESC rpm, draw-wire spacing and rate; :mod:`odd_gym.layout`) and the action.

Columns are found by name, so logs with more columns (a newer runtime) read the same. Refused with a one-line
:class:`LogError`: a log that never armed, lacks a needed column, or has a bad row before its last one; a log in
which the supervisor latched a fault or switched to the fallback (the robot fell or was stopped: not a run of the
prescribed schedule); a log whose motion does not follow the schedule of the run it is given for
(:func:`check_role`: a log in the wrong role). A cut last line (the runtime killed while writing) is dropped with a
note in :attr:`RunLog.notes`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deploy.supervisor import FAULT_NAMES
from odd_gym import kinematics, layout
from odd_gym.params import RobotParams
from policies.excitation import RUNS

#: The supervisor's ARMED state code (``deploy.supervisor.ARMED``; the log's ``state`` column).
ARMED = 2
NEEDED = ("t", "cycle", "state", "i_cmd1", "i_cmd2", "i_cmd3", "i_cmd4",
          *(f"obs_{n}" for n in layout.OBS_NAMES))


class LogError(ValueError):
    """A log that cannot be used for identification (one line: which file, what is wrong)."""


@dataclass
class RunLog:
    """The armed part of one runtime log. Arrays per cycle (``*_c``) start at the first policy step's cycle."""

    path: str
    run: str
    """the excitation run's name (``policies.excitation.RUNS``)."""
    period: float
    """s: cycle period (1 ms)."""
    policy_every: int
    """cycles per policy step."""
    t_c: np.ndarray
    """(n,) s: cycle times, from the first policy step (0)."""
    i_cmd_c: np.ndarray
    """(n, 4) A: currents sent each cycle."""
    obs: np.ndarray
    """(m, OBS_SIZE): the observation of each policy step (m = n // policy_every)."""
    action: np.ndarray
    """(m, 4): the action of each policy step (normalised)."""
    fault: float
    """the log's last fault code (0: none)."""
    notes: list[str] = field(default_factory=list)
    """what was tolerated while reading (one line each: a cut last line dropped)."""

    @property
    def dt(self) -> float:
        """s: policy period."""
        return self.period * self.policy_every

    def field(self, name: str) -> np.ndarray:
        """(m, size) block of the observation called ``name`` (:data:`odd_gym.layout.OBS_SLICES`)."""
        return self.obs[:, layout.OBS_SLICES[name]]

    def truncated(self, seconds: float) -> RunLog:
        """The first ``seconds`` of the run (whole policy steps)."""
        m = min(len(self.obs), int(round(seconds / self.dt)))
        n = m * self.policy_every
        return RunLog(self.path, self.run, self.period, self.policy_every, self.t_c[:n], self.i_cmd_c[:n],
                      self.obs[:m], self.action[:m], self.fault, list(self.notes))


#: The supervisor's FAULT and DEGRADED state codes (``deploy.supervisor``).
FAULT, DEGRADED = 3, 4


def _fault_name(code: float) -> str:
    return f"{FAULT_NAMES.get(int(code), 'unknown')}, code {code:g}"


def _rows(path: Path) -> tuple[list[str], np.ndarray, list[str]]:
    """The header, the rows as floats and the notes; a bad last line is dropped (noted), a bad earlier one refused."""
    notes: list[str] = []
    try:
        with open(path, newline="", encoding="utf-8", errors="strict") as f:
            reader = csv.reader(f)
            header = next(reader)
            lines = [(reader.line_num, line) for line in reader if line]
    except StopIteration:
        raise LogError(f"{path}: empty file, not a runtime CSV log") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"{path}: not a readable runtime CSV log ({exc})") from None
    rows: list[list[float]] = []
    for k, (num, line) in enumerate(lines):
        try:
            if len(line) != len(header):
                raise ValueError(f"{len(line)} fields, the header has {len(header)}")
            rows.append([float(x) for x in line])
        except ValueError as exc:
            if k == len(lines) - 1 and k > 0:
                notes.append(f"{path}: its last line ({num}) is cut ({exc}): dropped (the runtime stopped while "
                             "writing it)")
                break
            raise LogError(f"{path}: line {num} is not a log row ({exc})") from None
    return header, np.array(rows, dtype=float), notes


def read_log(path: str | Path, run: str, policy_every: int = 5, check: bool = True) -> RunLog:
    """Read ``path`` (a runtime CSV log of excitation run ``run``); see the module docstring. ``check``: refuse a log
    whose motion does not follow the run's schedule (:func:`check_role`)."""
    path = Path(path)
    header, rows, notes = _rows(path)
    col = {n: i for i, n in enumerate(header)}
    missing = [n for n in NEEDED if n not in col]
    if missing:
        raise LogError(f"{path}: not a runtime log: missing columns {missing[:4]}{' ...' if len(missing) > 4 else ''}")
    if rows.ndim != 2 or len(rows) < 2:
        raise LogError(f"{path}: no rows")
    state = rows[:, col["state"]]
    fault_col = rows[:, col["fault"]] if "fault" in col else np.zeros(len(rows))
    bad_rows = np.flatnonzero((state == FAULT) | (state == DEGRADED) | (fault_col != 0))
    if bad_rows.size:
        k = int(bad_rows[0])
        t_bad = float(rows[k, col["t"]])
        armed_rows = np.flatnonzero(state == ARMED)
        since = f"{t_bad - float(rows[armed_rows[0], col['t']]):.2f} s after arming" if armed_rows.size else \
            f"at t = {t_bad:.2f} s"
        if state[k] == DEGRADED and fault_col[k] == 0:
            what = "switched to the fallback balancer (DEGRADED)"
        else:
            what = f"faulted ({_fault_name(fault_col[k])})"
        raise LogError(f"{path}: the run {what} {since}: the robot fell or was stopped, so the log is not the "
                       f"prescribed {run} run; repeat the run")
    cycle = rows[:, col["cycle"]].astype(np.int64)
    armed = np.flatnonzero((state == ARMED) & (cycle % policy_every == 0))
    if armed.size == 0:
        raise LogError(f"{path}: the robot never armed (no ARMED rows): nothing to identify")
    k0 = int(armed[0])
    # the armed stretch: up to the first row that is not ARMED after it (a fault ends the usable part)
    after = np.flatnonzero(state[k0:] != ARMED)
    k1 = k0 + int(after[0]) if after.size else len(rows)
    m = (k1 - k0) // policy_every
    k1 = k0 + m * policy_every
    if m < 10:
        raise LogError(f"{path}: only {m} policy steps armed")
    armed_part = rows[k0:k1][:, [col[n] for n in NEEDED]]
    if not np.all(np.isfinite(armed_part)):
        bad = k0 + int(np.flatnonzero(~np.all(np.isfinite(armed_part), axis=1))[0])
        raise LogError(f"{path}: row {bad + 1} (armed) holds NaN or inf in a needed column")
    t = rows[k0:k1, col["t"]]
    period = float(np.median(np.diff(t)))
    steps = np.arange(k0, k1, policy_every)
    obs = rows[steps][:, [col[f"obs_{n}"] for n in layout.OBS_NAMES]]
    act_cols = [col.get(f"action{i}") for i in range(1, 5)]
    action = rows[steps][:, act_cols] if None not in act_cols else np.zeros((m, 4))
    fault = float(rows[-1, col["fault"]]) if "fault" in col else 0.0
    log = RunLog(str(path), run, period, policy_every, t - t[0], rows[k0:k1, [col[f"i_cmd{i}"] for i in range(1, 5)]],
                 obs, action, fault, notes)
    if check:
        check_role(log)
    return log


#: Typical size of each command component of the ground runs (m/s, m/s, rad/s, m/s): the role check's units.
_GROUND_SCALE = np.array([0.3, 0.25, 1.0, 0.08])
#: rad/s: the same for the wheel-speed targets of ``wheels_off``.
_WHEEL_SCALE = 10.0
#: A log follows its run when the schedule explains at least this share of its motion's variance ...
MIN_EXPLAINED = 0.25
#: ... or, for a run that holds still (``stand``), when it moves less than this (rms, in the units above; the simulated
#: robot standing: 0.03, the slowest other run, d_ramps: 0.12).
MAX_STILL = 0.08


def role_fit(log: RunLog, run: str) -> float:
    """How well ``log``'s motion follows the schedule of excitation run ``run``: the share of the schedule's variance
    the log's motion reproduces, ``1 - rms(motion - schedule)^2 / rms(schedule)^2`` (1: exactly; <= 0: not at all),
    over the schedule's span. The motion is the measured wheel speeds (``wheels_off``: against the wheel-speed
    targets) or the body velocity the forward kinematics give from them and the spacing (ground runs: against the
    commanded ``[xdot, ydot, phidot, ddot]``), each component over its typical size. For a schedule that is zero
    (``stand``): minus the rms of the motion."""
    r = RUNS[run]
    t = np.arange(len(log.obs)) * log.dt
    span = t <= r.duration
    sched = np.array([r.value(x) for x in t[span]])
    wheels = log.field("wheel_speed")[span]
    if r.kind == "wheels_off":
        motion, ref = wheels / _WHEEL_SCALE, sched / _WHEEL_SCALE
    else:
        p = RobotParams.default()  # the geometry only scales the check; a measured robot's differs by a few %
        d = np.clip(log.field("spacing")[span][:, 0], p.d_min, p.d_max)
        motion = kinematics.body_velocity(wheels, d, p.wheel_radius, p.wheel_spacing, p.roller_angles) / _GROUND_SCALE
        ref = sched / _GROUND_SCALE

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(x * x, axis=1)))) if len(x) else 0.0

    if rms(ref) < 1e-9:
        return -rms(motion)
    return 1.0 - (rms(motion - ref) / rms(ref)) ** 2


def check_role(log: RunLog) -> None:
    """Refuse (:class:`LogError`) a log whose motion does not follow its run's schedule (:func:`role_fit`), naming
    the prescribed run it follows best."""
    fit = role_fit(log, log.run)
    still = RUNS[log.run].kind == "ground" and not any(np.any(v) for _, v, _ in RUNS[log.run].segments)
    if (still and fit >= -MAX_STILL) or (not still and fit >= MIN_EXPLAINED):
        return
    what = (f"moves (rms {-fit:.2f} of the runs' typical speeds) where {log.run} holds still" if still else
            f"reproduces {max(fit, 0.0):.0%} of the {log.run} schedule (need {MIN_EXPLAINED:.0%})")
    good = []
    for name, r in RUNS.items():
        if name == log.run:
            continue
        f = role_fit(log, name)
        if f >= (-MAX_STILL if r.kind == "ground" and not any(np.any(v) for _, v, _ in r.segments) else MIN_EXPLAINED):
            good.append((f if f > 0 else 1.0 + f, name))
    hint = f"it looks like a {max(good)[1]} run: give it as --log {max(good)[1]}={log.path}" if good else \
        "it follows none of the prescribed runs"
    raise LogError(f"{log.path}: not a {log.run} log: it {what}; {hint}")
