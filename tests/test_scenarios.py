"""odd_gym.tasks.scenarios: schedules, reference paths (closure, geometry), spacing limits, lookup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odd_gym.params import RobotParams
from odd_gym.tasks import scenarios
from odd_gym.tasks.scenarios import SCENARIOS, Gate, Scenario

DT = 0.005


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_closing_flag_matches_reference(name):
    s = SCENARIOS[name]
    gap = s.closure_of_reference(DT)
    if s.closes:
        assert gap < 1e-9
    else:
        assert gap > 0.1


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_spacing_stays_clear_of_end_stops(name):
    p = RobotParams.default()
    lo, hi = SCENARIOS[name].d_range(DT)
    assert p.d_min + 0.02 - 1e-9 <= lo <= hi <= p.d_max - 0.02 + 1e-9


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_shapes_and_grid(name):
    s = SCENARIOS[name]
    n = sum(s.step_counts(DT))
    assert n == round(s.duration / DT)
    ref = s.reference(DT)
    assert ref.t.shape == (n + 1,) and ref.B.shape == (n + 1, 2) and ref.command.shape == (n + 1, 4)
    assert np.allclose(ref.command[0], ref.command[1])
    assert np.allclose(np.linalg.norm(ref.L - ref.R, axis=1), ref.d)
    assert np.allclose(0.5 * (ref.L + ref.R), ref.B)
    # each scenario starts and ends standing still
    assert not np.any(s.step_commands(DT)[0]) and not np.any(s.step_commands(DT)[-1])


def test_square_corners():
    s = SCENARIOS["a_square"]
    ref = s.reference(DT)
    ends = np.cumsum(s.step_counts(DT))
    corners = ref.B[ends]
    assert np.allclose(corners[:5], [[0, 0], [1.2, 0], [1.2, 1.2], [0, 1.2], [0, 0]], atol=1e-9)


def test_rhombus_vertices():
    s = SCENARIOS["b_rhombus"]
    ref = s.reference(DT)
    ends = np.cumsum(s.step_counts(DT))
    assert np.allclose(ref.B[ends[:5]], [[0, 0], [0.9, 0.9], [0, 1.8], [-0.9, 0.9], [0, 0]], atol=1e-9)


@pytest.mark.parametrize("name,centre_dir", [("c_circle_x", (0.0, 1.0)), ("d_circle_y", (-1.0, 0.0))])
def test_circles_have_the_commanded_radius(name, centre_dir):
    s = SCENARIOS[name]
    v, w = 0.3, 2 * math.pi / 10
    r = v / w
    ref = s.reference(DT)
    centre = r * np.asarray(centre_dir)
    assert np.allclose(np.linalg.norm(ref.B - centre, axis=1), r, atol=1e-9)
    assert ref.yaw[-1] == pytest.approx(2 * math.pi)


def test_reference_follows_origin_and_heading():
    s = SCENARIOS["e_d_change_x"]
    a = s.reference(DT)
    b = s.reference(DT, origin=(1.0, 2.0), yaw0=math.pi / 2, d0=0.35)
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    assert np.allclose(b.B, a.B @ rot.T + [1.0, 2.0], atol=1e-12)
    assert np.allclose(b.d - a.d, 0.05)


def test_d_change_reference():
    s = SCENARIOS["e_d_change_x"]
    d = s.reference(DT).d
    assert d[0] == pytest.approx(0.30) and d.max() == pytest.approx(0.46) and d[-1] == pytest.approx(0.30)


def test_lookup():
    assert len(scenarios.get("all")) == len(SCENARIOS)
    assert [s.name for s in scenarios.get("a_square,stand")] == ["a_square", "stand"]
    assert [s.name for s in scenarios.get(["c_circle_x"])] == ["c_circle_x"]
    with pytest.raises(ValueError, match="unknown scenario"):
        scenarios.get("nope")


def test_validation():
    with pytest.raises(ValueError):
        Scenario(name="x", title="x", paper="", segments=((0.0, (0, 0, 0, 0)),))
    with pytest.raises(ValueError):
        Gate(t0=1.0, t1=0.5, axis="x", half_width=0.1)
    with pytest.raises(ValueError):
        Gate(t0=0.0, t1=0.5, axis="z", half_width=0.1)


def test_paper_scenarios_present():
    paper = [s for s in SCENARIOS.values() if "paper" in s.tags]
    assert {s.name[0] for s in paper} == set("abcdefgh")
    assert all(s.paper for s in paper)
    assert all(g.t1 <= s.duration for s in SCENARIOS.values() for g in s.gates)
