"""The robot runtime's CSV log (``deploy.runtime.log_columns``, one row per 1 ms cycle) as arrays for the fit.

A log of an excitation run (``policies.excitation``) starts with the robot disarmed; the run's time starts at the
first policy step after arming (the runtime resets the policy then). :func:`read_log` keeps the armed part:

* per cycle (1 kHz): the sent currents ``i_cmd`` (A, robot convention: + rolls forward), the wheel angles;
* per policy step (every ``policy_every``-th cycle, 200 Hz): the observation the policy saw (command, IMU tilt, gyro,
  accelerometer, wheel speeds from the ESC rpm, draw-wire spacing and rate; :mod:`odd_gym.layout`) and the action.

Columns are found by name, so logs with more columns (a newer runtime) read the same. A log that never armed, or
lacks a needed column, is refused with a one-line :class:`LogError`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from odd_gym import layout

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
                      self.obs[:m], self.action[:m], self.fault)


def read_log(path: str | Path, run: str, policy_every: int = 5) -> RunLog:
    """Read ``path`` (a runtime CSV log of excitation run ``run``); see the module docstring."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            rows = np.array([[float(x) for x in line] for line in reader if line], dtype=float)
    except (OSError, StopIteration, ValueError) as exc:
        raise LogError(f"{path}: not a readable runtime CSV log ({exc})") from None
    col = {n: i for i, n in enumerate(header)}
    missing = [n for n in NEEDED if n not in col]
    if missing:
        raise LogError(f"{path}: not a runtime log: missing columns {missing[:4]}{' ...' if len(missing) > 4 else ''}")
    if rows.ndim != 2 or len(rows) < 2:
        raise LogError(f"{path}: no rows")
    state = rows[:, col["state"]]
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
    t = rows[k0:k1, col["t"]]
    period = float(np.median(np.diff(t)))
    steps = np.arange(k0, k1, policy_every)
    obs = rows[steps][:, [col[f"obs_{n}"] for n in layout.OBS_NAMES]]
    act_cols = [col.get(f"action{i}") for i in range(1, 5)]
    action = rows[steps][:, act_cols] if None not in act_cols else np.zeros((m, 4))
    fault = float(rows[-1, col["fault"]]) if "fault" in col else 0.0
    return RunLog(str(path), run, period, policy_every, t - t[0], rows[k0:k1, [col[f"i_cmd{i}"] for i in range(1, 5)]],
                  obs, action, fault)
