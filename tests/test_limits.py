"""eval.limits: the non-minimum-phase floor on xdot tracking, checked by independent routes."""

from __future__ import annotations

import numpy as np
import pytest

from eval import limits
from eval.runner import make_env, make_policy, run_episode
from odd_gym.params import RobotParams
from odd_gym.tasks import metrics
from odd_gym.tasks import scenarios as sc


@pytest.fixture(scope="module")
def plant():
    return limits.pitch_plant()


def test_momentum_identity_matches_mujoco(plant):
    """xdot = (m_b g l Theta - C thetadot) / A, derived by hand, against the MuJoCo model with real contacts."""
    for seed in (0, 1):
        assert limits.check_identity(plant, seed=seed) < 0.02


def test_plant_constants_are_physical(plant):
    p = RobotParams.default()
    assert 0.0 < plant.l < p.payload_com_height and plant.I_b > 0 and plant.C > plant.m_b * plant.l**2
    # tau lies between a point mass on a massless rod (sqrt(l (r + l) / (g l))) and twice that
    lo = np.sqrt((p.wheel_radius + plant.l) / limits.G)
    assert lo < plant.tau < 2 * lo


def _ise(z: np.ndarray, tau: float, h: float) -> float:
    zdd = np.gradient(np.gradient(z, h), h)
    return float(np.sum((z - tau**2 * zdd) ** 2) * h)


def test_step_floor_is_the_variational_optimum():
    """The optimum z = V (1 + t/tau) exp(-t/tau) reaches 2 tau V^2; perturbed admissible paths do worse."""
    tau, v, h = 0.2, 0.4, 1e-4
    t = np.arange(0.0, 4.0, h)
    s = t / tau
    best = v * (1 + s) * np.exp(-s)
    assert _ise(best, tau, h) == pytest.approx(2 * tau * v * v, rel=1e-3)
    rng = np.random.default_rng(0)
    for _ in range(20):  # z(0) = V, z'(0) = 0, z -> 0 kept: the bump t^2 exp(-t / w) vanishes with its slope
        w = rng.uniform(0.05, 0.5)
        z = best + rng.normal(0, 0.2) * (t / w) ** 2 * np.exp(-t / w)
        assert _ise(z, tau, h) > 2 * tau * v * v


def test_scenario_floor_sums_its_steps(plant):
    stand = sc.get("stand")[0]
    assert limits.xdot_rmse_bound(stand, plant.tau) == 0.0
    sq = sc.get("a_square")[0]
    steps = [0.4, -0.4, -0.4, 0.4]  # 0 -> 0.4 -> 0 (y leg) -> -0.4 -> 0 (y leg)
    want = np.sqrt(sum(2 * plant.tau * dv * dv for dv in steps) / sq.duration)
    assert limits.xdot_rmse_bound(sq, plant.tau) == pytest.approx(want, rel=1e-9)


def test_the_tuned_pid_does_not_beat_the_floor(plant):
    """If a controller got below the floor, the bound (or the simulation) would be wrong."""
    env = make_env()
    s = sc.get("a_square")[0]
    log = run_episode(env, make_policy("pid", env.dt), s, 0)
    m = metrics.evaluate(log, s, env.dt, env.params.phase_resistance, env.params.back_emf_constant)
    env.close()
    assert m["rmse_xdot"] > limits.xdot_rmse_bound(s, plant.tau)
