"""Benchmark scenarios: scripted command schedules with a reference path (the paper's section VI and more).

A :class:`Scenario` is a list of ``(duration s, [xdot_B, ydot_B, phidot_B, ddot])`` segments, held one after
the other, plus the initial spacing ``d0`` and yaw ``yaw0``. Its reference is what a perfect robot would do:
B's heading ``phi(t) = yaw0 + int phidot_cmd``, B's path the integral of the commanded body velocity rotated
into the world frame, ``d(t) = d0 + int ddot_cmd``, and the wheel-group centres ``L/R = B +- d/2 B_y``.
The integration is exact per policy step (a constant body twist over a step is a circular arc), so a
reference that should close does so to rounding. Pure numpy; no simulator needed.

Every scenario starts with a short stand-still (the robot settles from its reset pose) and ends with one
(the robot stops before the closure error is measured). :data:`SCENARIOS` lists them by name;
``docs/benchmark.md`` tabulates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

Command = tuple[float, float, float, float]

#: Stand-still at the start of every scenario (s): the robot settles from its reset pose.
SETTLE_S = 1.0
#: Stand-still at the end (s): the robot stops before its end position is taken.
STOP_S = 1.5
_ZERO: Command = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Gate:
    """A scripted stand-in for an obstacle: during ``[t0, t1]`` (s) the world ``axis`` coordinate ("x" or "y")
    of each of B, L and R may move at most ``half_width`` (m) away from its reference, counted relative to
    where the robot was at ``t0`` (an operator lines the robot up with the gap; the gate measures the sway
    during the pass, not the open-loop drift before it)."""

    t0: float
    t1: float
    axis: str
    half_width: float
    note: str = ""

    def __post_init__(self) -> None:
        if self.axis not in ("x", "y"):
            raise ValueError(f"Gate.axis must be 'x' or 'y', got {self.axis!r}")
        if not (0 <= self.t0 < self.t1 and self.half_width > 0):
            raise ValueError("Gate needs 0 <= t0 < t1 and half_width > 0")


@dataclass(frozen=True)
class Reference:
    """The reference of a scenario on the policy-step grid ``t_k = k dt``, k = 0..n.

    ``command[k]`` (k >= 1) is the command held during step k, i.e. over ``(t_{k-1}, t_k]``; ``command[0]``
    repeats ``command[1]``. Positions are world xy (m) of B, L and R; ``yaw`` (rad); ``d`` (m)."""

    t: np.ndarray
    command: np.ndarray
    yaw: np.ndarray
    B: np.ndarray
    L: np.ndarray
    R: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class Scenario:
    """A scripted command schedule. ``segments`` are ``(duration s, command)``; see the module docstring."""

    name: str
    title: str
    paper: str
    """where in the paper this comes from (or "" for the benchmark's own additions)."""
    segments: tuple[tuple[float, Command], ...]
    d0: float = 0.32
    yaw0: float = 0.0
    closes: bool = False
    """True when the reference path ends where it starts (a closure error is reported)."""
    gates: tuple[Gate, ...] = ()
    notes: str = ""
    tags: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for dur, cmd in self.segments:
            if not dur > 0 or len(cmd) != 4 or not all(math.isfinite(c) for c in cmd):
                raise ValueError(f"scenario {self.name}: bad segment ({dur}, {cmd})")

    @property
    def duration(self) -> float:
        """s: total length of the schedule."""
        return float(sum(d for d, _ in self.segments))

    def step_counts(self, dt: float) -> list[int]:
        """Policy steps per segment (each segment's duration rounded to whole steps)."""
        return [max(1, int(round(d / dt))) for d, _ in self.segments]

    def step_commands(self, dt: float) -> np.ndarray:
        """(n, 4): the command held during each policy step 1..n."""
        counts = self.step_counts(dt)
        rows = [np.tile(np.asarray(c, dtype=float), (k, 1)) for k, (_, c) in zip(counts, self.segments, strict=True)]
        return np.concatenate(rows, axis=0)

    def segment_bounds(self, dt: float) -> list[tuple[float, float]]:
        """(start, end) time (s) of each segment on the step grid."""
        edges = np.concatenate([[0], np.cumsum(self.step_counts(dt))]) * dt
        return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]

    def reference(self, dt: float, origin: tuple[float, float] = (0.0, 0.0), yaw0: float | None = None,
                  d0: float | None = None) -> Reference:
        """Integrate the commands on the step grid, starting at ``origin`` (world xy of B), heading ``yaw0`` and
        spacing ``d0`` (default: the scenario's)."""
        cmds = self.step_commands(dt)
        n = len(cmds)
        yaw_start = self.yaw0 if yaw0 is None else float(yaw0)
        d_start = self.d0 if d0 is None else float(d0)
        w = cmds[:, 2]
        yaw = np.concatenate([[yaw_start], yaw_start + np.cumsum(w * dt)])
        # Exact integral over a step of R(yaw_k + w s) v ds for s in [0, dt]: v e^{i yaw_k} (e^{i w dt} - 1) / (i w).
        v = cmds[:, 0] + 1j * cmds[:, 1]
        wdt = w * dt
        small = np.abs(wdt) < 1e-9
        safe = np.where(small, 1.0, wdt)
        factor = np.where(small, dt * (1 + 0.5j * wdt), dt * (np.exp(1j * wdt) - 1) / (1j * safe))
        dz = v * np.exp(1j * yaw[:-1]) * factor
        z = origin[0] + 1j * origin[1] + np.concatenate([[0.0], np.cumsum(dz)])
        B = np.stack([z.real, z.imag], axis=1)
        d = np.concatenate([[d_start], d_start + np.cumsum(cmds[:, 3] * dt)])
        by = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
        command = np.concatenate([cmds[:1], cmds], axis=0)
        return Reference(t=np.arange(n + 1) * dt, command=command, yaw=yaw, B=B,
                         L=B + 0.5 * d[:, None] * by, R=B - 0.5 * d[:, None] * by, d=d)

    def closure_of_reference(self, dt: float = 0.005) -> float:
        """m: distance between the reference's end and start (0 for a closing scenario)."""
        ref = self.reference(dt)
        return float(np.linalg.norm(ref.B[-1] - ref.B[0]))

    def d_range(self, dt: float = 0.005) -> tuple[float, float]:
        """(min, max) of the reference spacing (m)."""
        d = self.reference(dt).d
        return float(d.min()), float(d.max())


def _schedule(*legs: tuple[float, Command]) -> tuple[tuple[float, Command], ...]:
    return ((SETTLE_S, _ZERO), *legs, (STOP_S, _ZERO))


_TAU = 2.0 * math.pi
#: rad/s: one full turn in 10 s for the circle scenarios.
_CIRCLE_W = _TAU / 10.0

STAND = Scenario(
    name="stand", title="standing still", paper="",
    segments=((10.0, _ZERO),), closes=True, tags=("extra",),
    notes="Zero command for 10 s: drift of B (path error) and pitch RMS at rest.",
)

SQUARE = Scenario(
    name="a_square", title="(a) square: xdot_B, then ydot_B legs", paper="Fig. 7(a)",
    segments=_schedule(
        (3.0, (0.4, 0.0, 0.0, 0.0)),
        (4.0, (0.0, 0.3, 0.0, 0.0)),
        (3.0, (-0.4, 0.0, 0.0, 0.0)),
        (4.0, (0.0, -0.3, 0.0, 0.0)),
    ),
    closes=True, tags=("paper",),
    notes="1.2 m square; the paper attributes the curvature to pitching (B_x balancing) during B_y legs.",
)

RHOMBUS = Scenario(
    name="b_rhombus", title="(b) rhombus: xdot_B and ydot_B together", paper="Fig. 7(b)",
    segments=_schedule(
        (3.0, (0.3, 0.3, 0.0, 0.0)),
        (3.0, (-0.3, 0.3, 0.0, 0.0)),
        (3.0, (-0.3, -0.3, 0.0, 0.0)),
        (3.0, (0.3, -0.3, 0.0, 0.0)),
    ),
    closes=True, tags=("paper",),
    notes="Diagonal legs (0.42 m/s, 1.27 m each); the paper sees displaced corners from B_x balancing inertia.",
)

CIRCLE_X = Scenario(
    name="c_circle_x", title="(c) circle: xdot_B + phidot_B", paper="Fig. 7(c)",
    segments=_schedule((10.0, (0.3, 0.0, _CIRCLE_W, 0.0))),
    closes=True, tags=("paper",),
    notes="One turn of radius 0.48 m; the paper's closure error comes from the balancing loop adjusting xdot_B.",
)

CIRCLE_Y = Scenario(
    name="d_circle_y", title="(d) circle: ydot_B + phidot_B", paper="Fig. 7(d)",
    segments=_schedule((10.0, (0.0, 0.3, _CIRCLE_W, 0.0))),
    closes=True, tags=("paper",),
    notes="Same radius and rate as (c), moving sideways; the paper reports a larger closure error than (c).",
)

D_CHANGE_X = Scenario(
    name="e_d_change_x", title="(e) changing d while moving along B_x", paper="Fig. 8(a),(b)",
    segments=_schedule(
        (1.5, (0.4, 0.0, 0.0, 0.0)),
        (2.0, (0.4, 0.0, 0.0, 0.08)),
        (1.5, (0.4, 0.0, 0.0, 0.0)),
        (2.0, (0.4, 0.0, 0.0, -0.08)),
        (1.5, (0.4, 0.0, 0.0, 0.0)),
    ),
    d0=0.30, tags=("paper",),
    notes="d 0.30 -> 0.46 -> 0.30 m at 0.08 m/s; the paper finds xdot_B barely affected.",
)

D_CHANGE_Y = Scenario(
    name="f_d_change_y", title="(f) changing d while moving along B_y", paper="Fig. 8(c),(d)",
    segments=_schedule(
        (1.5, (0.0, 0.3, 0.0, 0.0)),
        (2.0, (0.0, 0.3, 0.0, 0.08)),
        (1.5, (0.0, 0.3, 0.0, 0.0)),
        (2.0, (0.0, 0.3, 0.0, -0.08)),
        (1.5, (0.0, 0.3, 0.0, 0.0)),
    ),
    d0=0.30, tags=("paper",),
    notes="As (e) sideways; the paper finds ydot_B strongly affected by the d changes.",
)

D_CHANGE_TURN = Scenario(
    name="g_d_change_turn", title="(g) changing d while moving along B_x and turning", paper="Fig. 8(e),(f)",
    segments=_schedule(
        (2.0, (0.3, 0.0, 0.0, 0.0)),
        (1.5, (0.3, 0.0, 0.6, 0.0)),
        (2.0, (0.3, 0.0, 0.6, 0.08)),
        (2.0, (0.3, 0.0, 0.6, 0.0)),
        (2.0, (0.3, 0.0, 0.0, -0.08)),
        (1.5, (0.3, 0.0, 0.0, 0.0)),
    ),
    d0=0.30, tags=("paper",),
    notes="xdot_B only, then phidot_B on (d grows during the turn), then phidot_B off (d shrinks).",
)

# Lateral pass (Fig. 9(c)): the robot's length along B_y is d + w + wheel width (0.40 m at d = 0.26 m) and its
# depth along B_x is ~0.21 m (the payload box), so it fits a 0.34 m gap only sideways: half-width of the
# allowed sway (0.34 - 0.21) / 2 = 0.065 m for the wheel-axis points B, L, R in world x.
NARROW_PASSAGE = Scenario(
    name="h_narrow_passage", title="(h) lateral pass through a gap narrower than the robot's length",
    paper="Fig. 9(c)",
    segments=_schedule(
        (2.0, (0.4, 0.0, 0.0, 0.0)),
        (1.0, (0.0, 0.0, 0.0, -0.06)),
        (3.0, (0.0, 0.3, 0.0, 0.0)),
        (1.0, (0.0, 0.0, 0.0, 0.06)),
        (2.0, (0.4, 0.0, 0.0, 0.0)),
    ),
    gates=(Gate(t0=SETTLE_S + 3.5, t1=SETTLE_S + 5.5, axis="x", half_width=0.065,
                note="0.34 m gap, robot depth 0.21 m, passed sideways"),),
    tags=("paper",),
    notes="Forward, stop and narrow d to 0.26 m, 0.9 m sideways through a 0.34 m gap, widen d, forward.",
)

# Changing d on the way (Fig. 9(b),(d)): narrow d to 0.26 m while driving, hold it through a channel 0.50 m
# wide (robot width there d + w + wheel width = 0.40 m: 0.05 m each side for L and R), then widen d again
# while side-stepping.
LATERAL_D_CHANGE = Scenario(
    name="h_d_on_the_way", title="(h) d change on the way: narrow channel, then side-step widening d",
    paper="Fig. 9(b),(d)",
    segments=_schedule(
        (1.5, (0.3, 0.0, 0.0, 0.0)),
        (2.0, (0.3, 0.0, 0.0, -0.07)),
        (2.5, (0.3, 0.0, 0.0, 0.0)),
        (2.0, (0.0, 0.3, 0.0, 0.07)),
        (1.5, (0.3, 0.0, 0.0, 0.0)),
    ),
    d0=0.40,
    gates=(Gate(t0=SETTLE_S + 4.0, t1=SETTLE_S + 6.0, axis="y", half_width=0.05,
                note="0.50 m channel, robot width 0.40 m at d = 0.26 m"),),
    tags=("paper",),
    notes="d 0.40 -> 0.26 m while driving, through a 0.50 m channel, then sideways while d returns to 0.40 m.",
)

#: All scenarios, in report order.
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (STAND, SQUARE, RHOMBUS, CIRCLE_X, CIRCLE_Y, D_CHANGE_X, D_CHANGE_Y, D_CHANGE_TURN,
              NARROW_PASSAGE, LATERAL_D_CHANGE)
}


def get(names: str | list[str] | tuple[str, ...] | None) -> list[Scenario]:
    """Scenarios by name: ``"all"``/None for all, a comma-separated string or a list of names."""
    if names is None or names == "all" or names == ["all"]:
        return list(SCENARIOS.values())
    if isinstance(names, str):
        names = [n for n in names.split(",") if n]
    unknown = [n for n in names if n != "all" and n not in SCENARIOS]  # every name checked ("all,nosuch" too)
    if unknown:
        raise ValueError(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    if "all" in names:
        return list(SCENARIOS.values())
    return [SCENARIOS[n] for n in names]
