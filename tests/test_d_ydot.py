"""eval.studies.d_ydot: a d change moves ydot_B by (g_L - g_R) / (g_L + g_R) * ddot / 2, the groups' rolling
difference (docs/benchmark.md, issue 20 item 4); the simulated robot agrees with the formula."""

from __future__ import annotations

import math

import pytest

from eval.studies import d_ydot


def test_variants_change_the_left_group_only():
    base = d_ydot.Variant("default").params()
    v = d_ydot.Variant("x", dalpha_deg=3.0, dradius=0.02).params()
    for i in (0, 1):
        assert abs(v.roller_angles[i]) == pytest.approx(abs(base.roller_angles[i]) + math.radians(3.0))
        assert math.copysign(1, v.roller_angles[i]) == math.copysign(1, base.roller_angles[i])
        assert v.wheel_radius_offsets[i] == pytest.approx(base.wheel_radius_offsets[i] + 0.02 * base.wheel_radius)
    assert v.roller_angles[2:] == base.roller_angles[2:] and v.wheel_radius_offsets[2:] == base.wheel_radius_offsets[2:]


@pytest.mark.parametrize("dalpha, sign", [(3.0, -1.0), (-3.0, 1.0)])
def test_the_shift_follows_the_groups_gain_difference(dalpha, sign):
    r = d_ydot.measure(d_ydot.Variant("v", dalpha_deg=dalpha))
    assert sign * (r.g_left - r.g_right) > 0.08  # a steeper left roller rolls the left group slower sideways
    assert sign * r.measured > 1.5e-3  # mm/s-scale shift, of the predicted sign ...
    assert r.measured == pytest.approx(r.predicted, abs=0.5e-3)  # ... and size


def test_the_symmetric_robot_shows_no_shift():
    r = d_ydot.measure(d_ydot.Variant("default"))
    assert abs(r.measured) < 0.2e-3 and abs(r.g_left - r.g_right) < 0.02
