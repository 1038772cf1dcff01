"""The cascade PID: loop signs, output limits, anti-windup, start-up, and closed-loop balance."""

from __future__ import annotations

import numpy as np
import pytest

from odd_gym import RobotParams, layout
from odd_gym.kinematics import body_velocity, wheel_rates
from policies.pid import (
    PITCH_REF_MAX,
    S_D_REF,
    S_V,
    CascadePid,
    LoopGains,
    PidGains,
    cascade_update,
    load_gains,
    loop_row,
)

P = RobotParams.default()
DT = 0.005


def obs(command=(0, 0, 0, 0), pitch=0.0, pitch_rate=0.0, yaw_rate=0.0, d=0.32, d_rate=0.0, wheel=(0, 0, 0, 0)):
    return layout.build_observation(np.array(command, float), [pitch, 0.0], [0.0, pitch_rate, yaw_rate],
                                    [0.0, 0.0, 9.81], np.array(wheel, float), d, d_rate, np.zeros(4))


def test_shipped_gains_load_and_are_used_by_default():
    g = load_gains()
    assert isinstance(g, PidGains) and g != PidGains()
    assert CascadePid(P, DT).gains == g


def test_forward_lean_drives_the_wheels_forward():
    pid = CascadePid(P, DT)
    for _ in range(20):
        a = pid.act(obs(pitch=0.05))
    assert np.all(a > 0) and np.allclose(a, a[0])
    pid.reset()
    for _ in range(20):
        a = pid.act(obs(pitch=-0.05))
    assert np.all(a < 0)


def test_forward_command_first_backs_up_to_lean_forward():
    """Non-minimum phase: to accelerate forward, the wheels first roll back so the body tips forward."""
    pid = CascadePid(P, DT)
    a = [pid.act(obs(command=(0.5, 0, 0, 0)))[0] for _ in range(5)]
    assert a[-1] < 0


def test_lateral_command_is_mixed_through_the_kinematics():
    pid = CascadePid(P, DT)
    a = pid.act(obs(command=(0, 0.3, 0, 0), d=0.3))
    expected = wheel_rates([0, 0.3, 0, 0], 0.3, P.wheel_radius, P.wheel_spacing, P.roller_angles)
    # The balance loop sees no lean and no speed error on its first call, the yaw/d loops no error: pure mix.
    np.testing.assert_allclose(a * layout.WHEEL_SPEED_SCALE, expected, atol=0.02)


def test_yaw_loop_adds_rate_when_turning_too_slowly():
    pid = CascadePid(P, DT)
    a = pid.act(obs(command=(0, 0, 0.5, 0), yaw_rate=0.0))
    # Wheels 1,2 are on the left (+y): a CCW turn needs them slower than the right ones.
    assert a[0] < a[3] and a[1] < a[2]
    turn = (a[3] - a[0]) * layout.WHEEL_SPEED_SCALE * P.wheel_radius / (P.d_init + P.wheel_spacing)
    assert turn > 0.5  # feedforward plus a positive correction


def test_distance_loop_pushes_d_towards_its_reference():
    pid = CascadePid(P, DT)
    pid.act(obs(d=0.32))  # reference latched at the first measurement
    a = pid.act(obs(d=0.30))  # groups 2 cm too close: spread them
    v = a * layout.WHEEL_SPEED_SCALE
    # ddot > 0 appears through tan(alpha) * s_i / 2: wheels 1 and 4 (+45 deg, left / -45 deg, right) both speed up.
    assert v[0] > 0 and v[3] > 0 and v[1] < 0 and v[2] < 0


def test_spacing_reference_stays_inside_the_end_stops():
    pid = CascadePid(P, DT)
    for _ in range(2000):
        pid.act(obs(command=(0, 0, 0, 0.2), d=P.d_max - 0.05))
    assert pid.state[0, S_D_REF] <= P.d_max - 0.015 + 1e-12


def test_outputs_are_normalised_and_finite_under_extremes():
    pid = CascadePid(P, DT)
    for _ in range(500):
        a = pid.act(obs(command=(5, 5, 10, 1), pitch=0.5, pitch_rate=5, yaw_rate=-9, d=0.1, wheel=(60, -60, 60, -60)))
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    assert abs(pid.state[0, S_V]) <= pid.gains.balance.out_limit


def test_zero_correction_is_the_plain_pid():
    a, b = CascadePid(P, DT), CascadePid(P, DT)
    rng = np.random.default_rng(0)
    for _ in range(50):
        o = obs(command=rng.uniform(-0.5, 0.5, 4) * [1, 1, 1, 0.1], pitch=rng.normal(0, 0.05),
                pitch_rate=rng.normal(0, 0.3), d=0.3 + rng.uniform(-0.05, 0.05))
        np.testing.assert_array_equal(a.act(o), b.act(o, correction=np.zeros(3)))


def test_lateral_correction_equals_a_lateral_command():
    """correction[1] enters the mix exactly where the commanded ydot_B does (washout off)."""
    a, b = CascadePid(P, DT), CascadePid(P, DT, correction_washout_s=np.inf)
    for k in range(20):
        np.testing.assert_allclose(a.act(obs(command=(0.1, 0.25, 0, 0), pitch=0.01 * k)),
                                   b.act(obs(command=(0.1, 0.0, 0, 0), pitch=0.01 * k), correction=[0, 0.25, 0]),
                                   atol=1e-12)


def test_washout_passes_a_step_then_forgets_a_steady_correction():
    """The correction is high-passed: a step passes in full on the first call, a held one decays with the time
    constant, so a constant correction leaves the plain PID's output after ~5 time constants."""
    tau = 0.2
    pid, ref = CascadePid(P, DT, correction_washout_s=tau), CascadePid(P, DT, correction_washout_s=np.inf)
    o = obs(command=(0.0, 0.0, 0, 0))
    # the filter starts settled on the first correction (no start-up kick), then passes a step in full
    np.testing.assert_allclose(pid.act(o, correction=[0, 0.1, 0]), ref.act(o))
    np.testing.assert_allclose(pid.act(o, correction=[0, 0.3, 0]), ref.act(o, correction=[0, 0.2, 0]))
    plain = CascadePid(P, DT)
    for _ in range(int(6 * tau / DT)):
        a = pid.act(o, correction=[0, 0.2, 0])
        b = plain.act(o)
    np.testing.assert_allclose(a, b, atol=0.2 * np.exp(-5) * 5)
    with pytest.raises(ValueError, match="washout"):
        CascadePid(P, DT, correction_washout_s=0.0)
    for bad in ([0.0, np.nan, 0.0], [0.0, 0.1]):
        with pytest.raises(ValueError, match="correction"):
            pid.act(o, correction=bad)
    np.testing.assert_allclose(pid.act(o, correction=[0, 0.2, 0]), a, atol=0.01)  # the filter was not poisoned


def test_spacing_correction_is_pure_ddot_through_the_inverse_map():
    """The change a ddot correction makes to the wheel targets maps back (body_velocity) to [0, 0, 0, c]."""
    a, b = CascadePid(P, DT), CascadePid(P, DT, correction_washout_s=np.inf)
    o = obs(command=(0.2, 0.1, 0.3, 0.0), d=0.3)
    delta = (b.act(o, correction=[0, 0, 0.05]) - a.act(o)) * layout.WHEEL_SPEED_SCALE
    np.testing.assert_allclose(body_velocity(delta, 0.3, P.wheel_radius, P.wheel_spacing, P.roller_angles),
                               [0, 0, 0, 0.05], atol=1e-9)


def test_pitch_reference_correction_leans_the_robot_forward_and_is_limited():
    """A forward pitch reference first rolls the wheels back (to tip the body forward), like a forward command;
    the corrected reference is limited to PITCH_REF_MAX however large the correction."""
    pid = CascadePid(P, DT, correction_washout_s=np.inf)
    a = [pid.act(obs(), correction=[0.1, 0, 0])[0] for _ in range(5)]
    assert a[-1] < 0
    big, capped = CascadePid(P, DT, correction_washout_s=np.inf), CascadePid(P, DT, correction_washout_s=np.inf)
    np.testing.assert_array_equal(big.act(obs(), correction=[5.0, 0, 0]),
                                  capped.act(obs(), correction=[PITCH_REF_MAX, 0, 0]))


def test_n_robots_are_n_one_robot_pids():
    """CascadePid(n=3).act_batch: each row is a CascadePid of its own (states apart, a row reset alone), bit for
    bit; a wrong shape or a NaN correction is refused."""
    rng = np.random.default_rng(4)
    many = CascadePid(P, DT, correction_washout_s=0.3, n=3)
    one = [CascadePid(P, DT, correction_washout_s=0.3) for _ in range(3)]
    for k in range(60):
        o = np.stack([obs(command=rng.uniform(-0.5, 0.5, 4) * [1, 1, 1, 0.1], pitch=rng.normal(0, 0.05),
                          pitch_rate=rng.normal(0, 0.3), yaw_rate=rng.normal(0, 0.2), d=0.3 + rng.uniform(-0.05, 0.05),
                          d_rate=rng.normal(0, 0.02), wheel=rng.normal(0, 3, 4)) for _ in range(3)])
        c = rng.normal(0, 0.1, (3, 3))
        if k == 30:
            many.reset(np.array([1]))
            one[1].reset()
        np.testing.assert_array_equal(many.act_batch(o, c), np.stack([p.act(o[i], c[i]) for i, p in enumerate(one)]))
    with pytest.raises(ValueError, match="observations"):
        many.act_batch(o[:2])
    with pytest.raises(ValueError, match="correction"):
        many.act_batch(o, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="one robot"):
        many.act(o[0])


def test_cascade_anti_windup():
    g = LoopGains(kp=1.0, kd=0.0, kp_v=1.0, ki_v=10.0, pos_limit=1.0, out_limit=1.0, i_limit=0.8)
    row, integral = loop_row(g), 0.0
    for _ in range(1000):  # speed stuck at 0 while the reference asks for much more: saturated
        out, integral = cascade_update(row, integral, pos_err=5.0, pos_rate_err=0.0, feedforward=0.0, speed=0.0,
                                       dt=0.01)
    assert out == pytest.approx(1.0)
    assert abs(integral) <= g.i_limit
    held = integral
    assert held < g.i_limit  # conditional integration stopped before the clamp: it did not wind up
    # The error reverses: the output leaves saturation at once (no stored excess to unwind).
    out, integral = cascade_update(row, integral, pos_err=-0.5, pos_rate_err=0.0, feedforward=0.0, speed=0.0,
                                   dt=0.01)
    assert out < 0.0


def test_balances_and_tracks_in_the_env():
    from odd_gym.env import OddEnv  # noqa: PLC0415 (MuJoCo: the PID's other tests run without it)

    env = OddEnv()
    pid = CascadePid(env.params, env.dt)
    obs_, _ = env.reset(seed=3, options={"pitch": 0.08, "command": np.array([0.3, 0.0, 0.0, 0.0])})
    v = []
    for _ in range(800):
        obs_, _, terminated, _, info = env.step(pid.act(obs_))
        assert not terminated
        v.append(info["body_velocity"][0])
    env.close()
    assert np.mean(v[-200:]) == pytest.approx(0.3, abs=0.05)
