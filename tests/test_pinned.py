"""Behaviour pinned from the spec, not from the code under test (issue 13, item 9).

Each test here would fail for a plausible one-line mutant that the rest of the suite lets through: the sign of the
tilt reward, ``abs()`` dropped from the fall check, the sign of the PID's pitch-rate term, a changed staleness
bound, an RMSE that is really a mean absolute error. Every expected number is written here, from the docs
(README's env table, docs/can_bus.md's frame table, docs/benchmark.md's metric definitions, odd_gym/conventions.py's
signs); none is imported from the module it checks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.runtime import RuntimeConfig
from deploy.state import STALE_AFTER, RobotState
from odd_gym import layout  # noqa: E402
from odd_gym.config import EnvConfig
from odd_gym.params import RobotParams  # noqa: E402
from odd_gym.sensors import WheelEncoders
from odd_gym.tasks import metrics  # noqa: E402
from odd_gym.tasks.scenarios import SCENARIOS
from policies.pid import CascadePid, LoopGains, PidGains  # noqa: E402

PARAMS = RobotParams.default()
DT = 0.005  # s, the policy period of ODD-v0
WHEEL_SPEED_SCALE = 50.0  # rad/s per unit of normalised speed action (README: "x 50 rad/s")


def _obs(pitch: float = 0.0, pitch_rate: float = 0.0, d: float = 0.32) -> np.ndarray:
    """An observation of a robot at rest except for the given pitch (rad) and pitch rate (rad/s)."""
    o = np.zeros(layout.OBS_SIZE)
    o[layout.OBS_SLICES["tilt"]] = [pitch, 0.0]
    o[layout.OBS_SLICES["gyro"]] = [0.0, pitch_rate, 0.0]
    o[layout.OBS_SLICES["accel"]] = [0.0, 0.0, 9.81]
    o[layout.OBS_SLICES["spacing"]] = d
    return o


def _gains(balance: LoopGains) -> PidGains:
    """The given balance loop; steering and distance loops off."""
    off = LoopGains(kp=0.0, kd=0.0, kp_v=0.0, ki_v=0.0, pos_limit=1.0, out_limit=1.0, i_limit=1.0)
    return PidGains(balance=balance, steering=off, distance=off)


# ---------------------------------------------------------------------------------------------
# PID: open-loop signs (pitch > 0: the top leans forward, +B_x; a wheel rate > 0 rolls the robot forward)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_pid_a_forward_lean_drives_the_wheels_forward(sign):
    pid = CascadePid(PARAMS, DT)  # the tuned gains
    for _ in range(20):  # 0.1 s of a held lean, robot otherwise at rest
        a = pid.act(_obs(pitch=sign * 0.05))
    assert a.shape == (4,)
    assert np.all(sign * a > 0), a  # all four wheels forward under a forward lean, backward under a backward one
    assert np.ptp(a) < 1e-9  # a pure forward correction: the same on every wheel (mirror-symmetric rollers)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_pid_pitch_rate_term_drives_the_wheels_with_the_fall(sign):
    """Only the pitch-rate gain on: the wheels roll over the floor in the direction the robot falls, and after
    n periods the floor rate is n dt kd q / r (the pitch PD's rate term integrated into the speed offset)."""
    kd, q, n = 9.0, sign * 0.4, 10
    pid = CascadePid(PARAMS, DT, gains=_gains(LoopGains(kp=0.0, kd=kd, kp_v=0.0, ki_v=0.0, pos_limit=0.25,
                                                         out_limit=2.0, i_limit=0.12)))
    for _ in range(n):
        a = pid.act(_obs(pitch_rate=q))
    floor_rate = a * WHEEL_SPEED_SCALE + q  # the encoders see the wheel relative to the pitching body
    assert np.all(sign * floor_rate > 0), floor_rate
    np.testing.assert_allclose(floor_rate, n * DT * kd * q / PARAMS.wheel_radius, rtol=1e-9)


def test_pid_wheel_targets_are_relative_to_the_pitching_body():
    """All gains off: a pure pitch rate q is answered by -q on every encoder (the wheels hold still over the
    floor while the body rotates)."""
    off = LoopGains(kp=0.0, kd=0.0, kp_v=0.0, ki_v=0.0, pos_limit=1.0, out_limit=1.0, i_limit=1.0)
    pid = CascadePid(PARAMS, DT, gains=_gains(off))
    a = pid.act(_obs(pitch_rate=0.5))
    np.testing.assert_allclose(a * WHEEL_SPEED_SCALE, -0.5, rtol=1e-12)


def test_pid_speed_loop_leans_forward_to_speed_up():
    """A forward speed command with the robot at rest: the speed PI asks for a forward lean (pitch reference
    > 0), which the pitch PD reaches by first driving the wheels *backward* (the non-minimum-phase start)."""
    pid = CascadePid(PARAMS, DT)
    o = _obs()
    o[layout.OBS_SLICES["command"]] = [0.3, 0.0, 0.0, 0.0]
    a = pid.act(o)
    assert np.all(a < 0), a


# ---------------------------------------------------------------------------------------------
# Env: reward terms and termination (README's env table, EnvConfig defaults written here)
# ---------------------------------------------------------------------------------------------
W_TILT, W_ALIVE, W_EFFORT, W_RATE = 2.0, 0.5, 0.05, 0.1  # odd_gym/config.py RewardWeights, as documented
MAX_PITCH = 0.6  # rad, README: "|pitch| > 0.6 rad"
MAX_CURRENT = 20.0  # A


@pytest.fixture(scope="module")
def env():
    """ODD-v0's reward (the exp kernels); ODD-v1's is pinned in tests/test_reward.py."""
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo: the other pinned checks run without it)

    e = OddEnv(config=EnvConfig.v0())
    yield e
    e.close()


@pytest.mark.parametrize("pitch0", [0.1, -0.1])
def test_reward_terms_at_a_known_state(env, pitch0):
    obs, _ = env.reset(seed=0, options={"command": np.zeros(4), "d": 0.32, "pitch": pitch0, "yaw": 0.0})
    action = np.array([0.1, -0.2, 0.3, 0.0])
    obs, reward, terminated, _, info = env.step(action)
    t = info["reward_terms"]
    p = info["pitch"]
    assert abs(p) > 0.09 and np.sign(p) == np.sign(pitch0)  # still leaning the way it started, 5 ms later
    assert t["tilt"] < 0
    assert t["tilt"] == pytest.approx(-W_TILT * p * p, rel=1e-9)
    assert t["alive"] == pytest.approx(W_ALIVE)
    i = np.asarray(info["wheel_currents"]) / MAX_CURRENT
    assert t["effort"] == pytest.approx(-W_EFFORT * np.mean(i * i), rel=1e-9, abs=1e-15)
    assert t["effort"] <= 0
    assert t["action_rate"] == pytest.approx(-W_RATE * np.mean(action * action), rel=1e-9)  # previous action 0
    for k in ("track_lin", "track_yaw", "track_d"):
        assert 0 < t[k] <= 1.0, k
    assert reward == pytest.approx(sum(t.values()))


def test_reward_prefers_upright():
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo: the other pinned checks run without it)

    e = OddEnv(action_mode="current", config=EnvConfig.v0())
    rewards = {}
    for p0 in (0.0, 0.2):
        e.reset(seed=0, options={"command": np.zeros(4), "d": 0.32, "pitch": p0, "yaw": 0.0})
        rewards[p0] = e.step(np.zeros(4))[1]  # the reward
    e.close()
    assert rewards[0.0] > rewards[0.2]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_fall_either_way_ends_at_the_pitch_limit(sign):
    """Zero current from a small lean: the robot falls forward (+) or backward (-); the episode ends on the step
    the pitch passes 0.6 rad, long before the body reaches the floor, for both directions alike."""
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo: the other pinned checks run without it)

    e = OddEnv(action_mode="current")
    e.reset(seed=0, options={"command": np.zeros(4), "d": 0.32, "pitch": sign * 0.2, "yaw": 0.0})
    prev = None
    for _ in range(400):  # 2 s
        _, _, terminated, _, info = e.step(np.zeros(4))
        if terminated:
            break
        prev = info["pitch"]
    e.close()
    assert terminated and info["fell"] and not info["slide_end_stop"]
    assert sign * info["pitch"] > MAX_PITCH
    assert sign * prev <= MAX_PITCH  # the step before was inside the limit: it ended on the first step past it
    assert sign * info["pitch"] < MAX_PITCH + 0.1


# ---------------------------------------------------------------------------------------------
# Robot runtime: staleness bounds (docs/can_bus.md's frame table, "stale after")
# ---------------------------------------------------------------------------------------------
STALE_BOUNDS_S = {
    "esc1": 0.005, "esc2": 0.005, "esc3": 0.005, "esc4": 0.005,
    "imu_rates": 0.020, "imu_attitude": 0.020, "imu_accel": 0.020,
    "draw_wire": 0.050, "cmd_input": 0.100, "heartbeat": 0.200,
}


def test_staleness_bounds_are_the_documented_ones():
    assert STALE_AFTER == pytest.approx(STALE_BOUNDS_S)


@pytest.mark.parametrize("source", list(STALE_BOUNDS_S))
def test_a_source_goes_stale_exactly_at_its_bound(source):
    st = RobotState(PARAMS)
    t0, bound = 10.0, STALE_BOUNDS_S[source]
    for s in st.last_rx:
        st.last_rx[s] = t0 + bound  # every other source fresh when checked
    st.last_rx[source] = t0
    assert st.stale(t0 + bound - 1e-4) == []
    assert st.stale(t0 + bound + 1e-4) == [source]


def test_silent_esc_stops_the_robot_at_its_bound():
    """An ESC falls silent at 1.5 s: a tolerated gap starts at its stale bound, 5 ms later; the zero-current fault
    comes at the gap budget, 49.7 ms later (tau ln 1.25 = 0.2227 s x 0.2231, docs/deploy.md "Budgets"; + at most two
    1 ms cycles: the last frame's age and the detecting cycle), not earlier and not later."""
    pytest.importorskip("mujoco")
    from simrobot.harness import run_virtual  # noqa: PLC0415 (MuJoCo: after the importorskip)

    res, rt, _robot, _fb = run_virtual(2.0, inject="silence=esc2@1.5", seed=1, config=RuntimeConfig(console=False))
    gap = next(e for e in rt.supervisor.log if e.kind == "GAP" and "esc2" in e.name)
    assert 1.5 + 0.005 - 1e-3 <= gap.t <= 1.5 + 0.005 + 2e-3 + 1e-9, gap.t
    assert res.fault_name == "stale_esc2"
    assert 1.5 + 0.0497 - 1e-3 <= res.fault_time <= 1.5 + 0.0497 + 2e-3 + 1e-9, res.fault_time


# ---------------------------------------------------------------------------------------------
# Metrics: RMSE with errors of varying size (docs/benchmark.md: root mean square of true - commanded)
# ---------------------------------------------------------------------------------------------
def test_rmse_of_varying_errors_is_not_their_mean():
    e = np.array([0.0, 3.0, 4.0, 0.0, -1.0])  # RMS sqrt(26/5) = 2.2804, mean |e| 1.6, mean 1.2
    assert metrics.rmse(e, 0.0, axis=None) == pytest.approx(math.sqrt(26 / 5), rel=1e-12)
    assert metrics.rmse(e + 2.0, 2.0, axis=None) == pytest.approx(math.sqrt(26 / 5), rel=1e-12)
    cols = np.stack([e, 2 * e, np.zeros(5), np.array([1.0, 1.0, 1.0, 1.0, 5.0])], axis=1)
    np.testing.assert_allclose(metrics.velocity_rmse(cols, np.zeros((5, 4))),
                               [math.sqrt(26 / 5), 2 * math.sqrt(26 / 5), 0.0, math.sqrt(29 / 5)], rtol=1e-12)
    mask = np.array([True, True, False, False, True])
    np.testing.assert_allclose(metrics.velocity_rmse(cols, np.zeros((5, 4)), mask)[0], math.sqrt(10 / 3), rtol=1e-12)


def test_scenario_rmse_of_a_ramp_error():
    """A run whose xdot error grows linearly from 0 to 0.3 m/s over the scenario: RMSE = 0.3 sqrt(mean(s^2))."""
    s = SCENARIOS["a_square"]
    ref = s.reference(DT)
    n = len(ref.t)
    ramp = np.linspace(0.0, 0.3, n)
    vel = ref.command.copy()
    vel[:, 0] += ramp
    vel[:, 3] -= 0.5 * ramp
    log = {"t": ref.t, "command": ref.command, "velocity": vel, "d": ref.d, "pitch": np.linspace(-0.1, 0.1, n),
           "B": np.c_[ref.B, np.zeros(n)], "L": np.c_[ref.L, np.zeros(n)], "R": np.c_[ref.R, np.zeros(n)],
           "current": np.zeros((n, 4)), "wheel_speed": np.zeros((n, 4)), "fell": np.array(False),
           "end_stop": np.array(False)}
    m = metrics.evaluate(log, s, DT, 0.194, 0.39)
    want = float(np.sqrt(np.mean(ramp[1:] ** 2)))  # steps 1..n
    assert m["rmse_xdot"] == pytest.approx(want, rel=1e-9)
    assert m["rmse_ddot"] == pytest.approx(0.5 * want, rel=1e-9)
    assert m["rmse_xdot"] > float(np.mean(ramp[1:])) * 1.1  # not the mean error (0.15): RMS of a ramp is 0.173
    assert m["pitch_rms"] == pytest.approx(float(np.sqrt(np.mean(np.linspace(-0.1, 0.1, n) ** 2))), rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Survivors of the first mutation run that were real gaps (docs/testing.md)
# ---------------------------------------------------------------------------------------------
def test_paired_difference_interval_is_mean_plus_minus_z_sem():
    d = metrics.paired_difference(np.zeros(4), np.array([1.0, 2.0, 3.0, 4.0]))
    # mean 2.5, sample std sqrt(5/3) = 1.290994, half width 1.959964 * 1.290994 / 2 = 1.265151
    assert d["n"] == 4 and d["mean"] == pytest.approx(2.5)
    assert d["lo"] == pytest.approx(1.234849, abs=1e-6) and d["hi"] == pytest.approx(3.765151, abs=1e-6)
    d = metrics.paired_difference(np.array([1.0, np.nan, 2.0]), np.array([0.0, 5.0, 4.0]))  # the NaN pair dropped
    assert d["n"] == 2 and d["mean"] == pytest.approx(0.5)


def test_encoder_rpm_saturates_at_the_int16_range_both_ways():
    enc = WheelEncoders(PARAMS)
    fast = 32767 * 2 * math.pi / 60 / PARAMS.gear_ratio * 1.5  # rad/s at the wheel, 1.5x the rpm field's range
    _, rpm = enc.measure(np.zeros(4), np.array([fast, -fast, 1.0, -1.0]))
    assert rpm[0] == 32767 and rpm[1] == -32768  # the C620 feedback field is an int16
    assert rpm[2] == round(1.0 * PARAMS.gear_ratio * 60 / (2 * math.pi)) == -rpm[3]
