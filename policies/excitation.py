"""Prescribed excitation runs for system identification: what to do with the robot so that its own logs pin down
its parameters (``python -m sysid``, docs/deploy.md "System identification").

Each run is a :class:`Policy` (``policies.make("excite:<run>", env)``), so the robot runtime executes it like any
controller and logs it in its CSV format: ``python -m deploy ... --policy excite:d_ramps --log d_ramps.csv``.
Time starts at the first :meth:`ExcitationPolicy.act` after :meth:`~ExcitationPolicy.reset` (the runtime resets the
policy when it arms), so a log and a replay line up by policy step.

* ``wheels_off`` -- the robot **on a stand, wheels off the ground**: open-loop wheel-speed targets through the
  runtime's speed loop, a different pattern per wheel (steps and holds at several speeds both ways, ramps): the
  motor's torque constant and friction. No wheel dwells at rest, it only crosses zero (a wheel at rest repeats its ESC
  frame and trips the supervisor's frozen-ESC check).
* ground runs -- the robot balancing with the tuned cascade PID (:mod:`policies.pid`) while this policy replaces the
  operator's command by the run's schedule: ``stand`` (IMU biases), ``d_ramps`` (slow spacing ramps at 10, 20 and
  40 mm/s out and in, with holds: slide friction, breakaway, asymmetry, centering play), ``d_moves`` (faster spacing
  moves), ``x_moves``, ``y_moves``, ``yaw_moves`` (pure body motions both ways: wheel radii, roller angles, CoM
  height).

A schedule is a tuple of ``(duration s, value)`` segments; ``value`` is a command ``[xdot, ydot, phidot, ddot]``
(m/s, m/s, rad/s, m/s; ground runs) or four wheel-speed targets (rad/s; ``wheels_off``), linearly interpolated
from the previous segment's end when the segment's ``ramp`` flag is set, else held. After the end the command is
zero (ground: the PID keeps balancing) or the wheels spin down along a slow ramp. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from odd_gym import layout
from odd_gym.params import RobotParams
from policies.pid import CascadePid

Segment = tuple[float, tuple[float, float, float, float], bool]
"""(duration s, value, ramp): hold ``value`` (ramp False) or ramp to it from the previous end (ramp True)."""


@dataclass(frozen=True)
class ExcitationRun:
    """One prescribed run: its kind (``wheels_off`` or ``ground``), schedule and what it identifies."""

    name: str
    kind: str
    segments: tuple[Segment, ...]
    purpose: str

    @property
    def duration(self) -> float:
        """s: length of the schedule."""
        return float(sum(s[0] for s in self.segments))

    def value(self, t: float) -> np.ndarray:
        """The schedule's value at time ``t`` (s) since the start."""
        prev = np.zeros(4)
        t0 = 0.0
        for dur, val, ramp in self.segments:
            v = np.asarray(val, dtype=float)
            if t < t0 + dur:
                if ramp and dur > 0:
                    return prev + (v - prev) * (t - t0) / dur
                return v
            prev, t0 = v, t0 + dur
        if self.kind == "wheels_off":  # spin down slowly (never a standstill under load: see the module docstring)
            return prev * max(0.0, 1.0 - (t - t0) / 2.0)
        return np.zeros(4)


def _hold(d: float, *v: float) -> Segment:
    return (d, (float(v[0]), float(v[1]), float(v[2]), float(v[3])), False)


def _ramp(d: float, *v: float) -> Segment:
    return (d, (float(v[0]), float(v[1]), float(v[2]), float(v[3])), True)


def _wheels_off() -> tuple[Segment, ...]:
    # per-wheel patterns (rad/s): wheel 1 and 3 step through several speeds both ways, 2 and 4 ramp; then all swap
    s: list[Segment] = [_ramp(1.0, 4, -4, 6, -6)]
    for a, b in ((8, 20), (20, 8), (35, 3), (3, 35), (-8, -20), (-20, -8), (-35, -3), (-3, -35)):
        s.append(_hold(1.2, a, b, -a, -b))
    s += [_ramp(3.0, 30, -30, 15, -15), _ramp(3.0, -30, 30, -15, 15), _ramp(1.5, 5, 5, -5, -5)]
    for v in (12.0, -12.0, 25.0, -25.0):  # speed steps: acceleration against inertia
        s.append(_hold(0.6, v, -v, 0.7 * v, -0.7 * v))
    return tuple(s)


def _d_ramps() -> tuple[Segment, ...]:
    s: list[Segment] = [_hold(2.0, 0, 0, 0, 0)]
    for v, t in ((0.010, 5.0), (0.020, 3.0), (0.040, 2.0)):
        s += [_hold(t, 0, 0, 0, v), _hold(1.0, 0, 0, 0, 0), _hold(t, 0, 0, 0, -v), _hold(1.0, 0, 0, 0, 0)]
    return tuple(s)


def _moves(axis: int, amp: float, hold: float = 3.0) -> tuple[Segment, ...]:
    v = np.zeros(4)
    v[axis] = amp
    return (_hold(1.5, 0, 0, 0, 0), _hold(hold, *v), _hold(1.5, 0, 0, 0, 0), _hold(hold, *(-v)),
            _hold(1.5, 0, 0, 0, 0))


RUNS: dict[str, ExcitationRun] = {r.name: r for r in (
    ExcitationRun("wheels_off", "wheels_off", _wheels_off(),
                  "robot on a stand: motor torque constant, Coulomb and viscous friction"),
    ExcitationRun("stand", "ground", (_hold(6.0, 0, 0, 0, 0),), "standing still: IMU biases"),
    ExcitationRun("d_ramps", "ground", _d_ramps(),
                  "slow spacing ramps at 10, 20, 40 mm/s: slide Coulomb, viscous, breakaway, asymmetry; play"),
    ExcitationRun("d_moves", "ground", _moves(3, 0.08, 2.0), "spacing moves at 80 mm/s: slide friction, geometry"),
    ExcitationRun("x_moves", "ground", _moves(0, 0.3), "forward / backward: CoM height, wheel radii"),
    ExcitationRun("y_moves", "ground", _moves(1, 0.25), "sideways both ways: roller angles"),
    ExcitationRun("yaw_moves", "ground", _moves(2, 1.0), "turning both ways: wheel radii"),
)}
#: Prefix of the policy names :func:`policies.make` maps to :class:`ExcitationPolicy`.
PREFIX = "excite:"


class ExcitationPolicy:
    """A prescribed run as a policy (action mode "speed"): see the module docstring. ``steps`` counts the
    :meth:`act` calls since :meth:`reset` (the run's time is ``steps * dt``)."""

    action_mode = "speed"
    obs_version = layout.OBS_VERSION
    #: not a balancer (:data:`policies.base.BALANCER_DOC`): it runs a prescribed schedule in place of the operator's
    #: command (``wheels_off``: open loop), so it can never be the runtime's fallback.
    balancer = False

    def __init__(self, params: RobotParams, dt: float, run: str | ExcitationRun) -> None:
        if isinstance(run, str):
            if run not in RUNS:
                raise ValueError(f"unknown excitation run {run!r}; expected one of {', '.join(RUNS)}")
            run = RUNS[run]
        self.run = run
        self.params = params
        self.dt = float(dt)
        self.pid = CascadePid(params, dt) if run.kind == "ground" else None
        self.steps = 0

    def reset(self) -> None:
        self.steps = 0
        if self.pid is not None:
            self.pid.reset()

    @property
    def t(self) -> float:
        """s: the run's time of the next :meth:`act`."""
        return self.steps * self.dt

    def act(self, observation: np.ndarray) -> np.ndarray:
        v = self.run.value(self.t)
        self.steps += 1
        if self.pid is None:
            return np.clip(v / layout.WHEEL_SPEED_SCALE, -1.0, 1.0)
        obs = np.array(observation, dtype=float)
        obs[layout.OBS_SLICES["command"]] = v
        return self.pid.act(obs)
