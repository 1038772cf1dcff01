"""The runtime's budgets come from the fall dynamics: the params-only fall time constant against two independent
routes (the compiled MuJoCo model's pitch plant, and the simulated robot falling at zero current)."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from deploy.budgets import GAP_GROWTH, fall_model, fall_time_constant, gap_budget
from deploy.supervisor import Limits
from eval.limits import G, pitch_plant
from odd_gym.params import RobotParams

PARAMS = RobotParams.default()


def test_default_robot_figures():
    assert fall_time_constant(PARAMS) == pytest.approx(0.223, abs=0.001)
    assert gap_budget(PARAMS) == pytest.approx(0.223 * math.log(1.25), abs=0.001)  # 50 ms
    assert Limits.for_params(PARAMS).gap_budget_s == pytest.approx(gap_budget(PARAMS))
    assert GAP_GROWTH == 1.25
    with pytest.raises(ValueError):
        gap_budget(PARAMS, growth=1.0)


def test_tau_against_the_mujoco_model():
    """Rigid rolling about the contact line: I_c = A r + C of eval.limits' momentum coefficients."""
    pytest.importorskip("mujoco")
    pl = pitch_plant(PARAMS)
    r = PARAMS.wheel_radius
    tau_model = math.sqrt((pl.A * r + pl.C) / (pl.m_b * G * pl.l))
    assert fall_time_constant(PARAMS) == pytest.approx(tau_model, rel=0.03)
    fm = fall_model(PARAMS)
    assert fm.gravity_moment == pytest.approx(pl.m_b * pl.l, rel=0.03)


def test_tau_against_the_simulated_fall_at_zero_current():
    pytest.importorskip("mujoco")
    from simrobot import SimRobot  # noqa: PLC0415 (MuJoCo: after the importorskip)

    bus = can.Bus(interface="virtual", channel="budget-fall", receive_own_messages=False)
    try:
        robot = SimRobot(bus, init_pitch=0.01, hold=False)
        ts, ps = [], []
        for k in range(1, 3000):
            robot.advance_to(k * 1e-3)
            ts.append(k * 1e-3)
            ps.append(abs(robot.pitch))
            if ps[-1] > 0.5:
                break
    finally:
        bus.shutdown()
    ts, ps = np.asarray(ts), np.asarray(ps)
    fm = fall_model(PARAMS)
    assert ts[-1] == pytest.approx(fm.time_to(0.5, 0.01), rel=0.1)
    lin = (ps > 0.03) & (ps < 0.1)
    rate = np.polyfit(ts[lin], np.log(ps[lin]), 1)[0]
    assert 1.0 / rate == pytest.approx(fm.tau, rel=0.05)


def test_tau_follows_the_mass_distribution():
    high = PARAMS.replace(payload_com_height=0.45)
    light = PARAMS.replace(payload_mass=1.0)
    assert fall_time_constant(high) > fall_time_constant(PARAMS)
    assert gap_budget(light) != gap_budget(PARAMS)
