"""Tests of the sensor models and measurement processing (odd_gym.sensors)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odd_gym.actuators import ENCODER_COUNTS_PER_TURN, M3508_GEAR_RATIO
from odd_gym.params import RobotParams
from odd_gym.sensors import (
    DrawWire,
    Imu,
    MultiTurnTracker,
    RateEstimator,
    SensorNoise,
    WheelEncoders,
    encoder_counts_to_rotor_angle,
)

G = M3508_GEAR_RATIO
COUNT = 2 * math.pi / (ENCODER_COUNTS_PER_TURN * G)  # one encoder count, in wheel rad
ROTOR_TURN = 2 * math.pi / G  # one rotor turn, in wheel rad
DT = 1.0 / 400.0


def rng(seed=0):
    return np.random.default_rng(seed)


# --------------------------------------------------------------------------------- SensorNoise
def test_sensor_noise_none_and_validation():
    n = SensorNoise.none()
    assert n.gyro_std == n.accel_std == n.tilt_std == n.imu_delay == n.draw_wire_accuracy == 0.0
    assert n.draw_wire_rate_tau > 0
    d = SensorNoise()
    assert d.draw_wire_accuracy == 1e-3
    assert 0 < d.gyro_std < 0.02 and 0 < d.accel_std < 0.2 and 0 < d.imu_delay < 0.02
    with pytest.raises(ValueError):
        SensorNoise(gyro_std=-1.0)
    with pytest.raises(ValueError):
        SensorNoise(draw_wire_bias_share=1.5)
    with pytest.raises(ValueError):
        SensorNoise(imu_delay=float("nan"))


# --------------------------------------------------------------------------------- IMU
def test_imu_noiseless_is_identity():
    imu = Imu(SensorNoise.none())
    imu.reset(rng())
    tilt, gyro, acc = imu.measure(0.1, -0.2, [1.0, 2.0, 3.0], [0.0, 0.5, 9.81], 0.0)
    np.testing.assert_array_equal(tilt, [0.1, -0.2])
    np.testing.assert_array_equal(gyro, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(acc, [0.0, 0.5, 9.81])
    assert tilt.shape == (2,) and gyro.shape == (3,) and acc.shape == (3,)


@settings(max_examples=40, deadline=None)
@given(n_delay=st.integers(0, 8), period=st.sampled_from([1e-3, 2.5e-3, 5e-3, 0.01]),
       frac=st.sampled_from([0.0, 0.3, 1.0]))
def test_imu_delay_is_whole_samples(n_delay, period, frac):
    """Delay = ceil(imu_delay / T) samples of the call period T, exactly."""
    delay = (n_delay - 1 + frac) * period if n_delay > 0 else 0.0
    delay = max(delay, 0.0)
    expected_lag = math.ceil(delay / period - 1e-9)
    imu = Imu(dataclasses.replace(SensorNoise.none(), imu_delay=delay))
    imu.reset(rng())
    for k in range(30):
        tilt, gyro, _ = imu.measure(float(k), 0.0, [k, 0, 0], [0, 0, 9.81], k * period)
        src = max(k - expected_lag, 0)  # before enough history: the first sample is held
        assert tilt[0] == src and gyro[0] == src


def test_imu_default_delay_at_400hz_is_two_samples():
    imu = Imu(dataclasses.replace(SensorNoise.none(), imu_delay=0.005))
    imu.reset(rng())
    out = [imu.measure(float(k), 0, [0, 0, 0], [0, 0, 0], k * DT)[0][0] for k in range(10)]
    assert out == [0, 0, 0, 1, 2, 3, 4, 5, 6, 7]


def test_imu_time_must_not_go_back():
    imu = Imu()
    imu.reset(rng())
    imu.measure(0, 0, [0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(ValueError):
        imu.measure(0, 0, [0, 0, 0], [0, 0, 0], 0.5)
    imu.reset(rng())
    imu.measure(0, 0, [0, 0, 0], [0, 0, 0], 0.0)  # fine after reset


def test_imu_noise_statistics():
    noise = SensorNoise()
    imu = Imu(noise)
    imu.reset(rng(1))
    n = 20000
    data = np.array([np.concatenate(imu.measure(0.0, 0.0, np.zeros(3), np.zeros(3), k * DT)) for k in range(n)])
    bias = imu.bias
    resid = data - bias
    std = resid.std(axis=0)
    expected = np.array([noise.tilt_std] * 2 + [noise.gyro_std] * 3 + [noise.accel_std] * 3)
    np.testing.assert_allclose(std, expected, rtol=0.05)
    assert np.all(np.abs(resid.mean(axis=0)) < 4 * expected / math.sqrt(n))
    # The bias is constant within an episode: the mean of the data is the bias.
    assert np.all(np.abs(data.mean(axis=0) - bias) < 4 * expected / math.sqrt(n))
    assert np.all(np.abs(bias) > 0)


def test_imu_bias_statistics_across_episodes():
    noise = SensorNoise()
    imu = Imu(noise)
    g = rng(2)
    biases = []
    for _ in range(3000):
        imu.reset(g)
        biases.append(imu.bias)
    biases = np.array(biases)
    expected = np.array([noise.tilt_bias_std] * 2 + [noise.gyro_bias_std] * 3 + [noise.accel_bias_std] * 3)
    np.testing.assert_allclose(biases.std(axis=0), expected, rtol=0.08)


def test_imu_deterministic_given_seed():
    def run(seed):
        imu = Imu()
        imu.reset(rng(seed))
        return np.array([np.concatenate(imu.measure(0.01 * k, 0.0, [0, 0.1, 0], [0, 0, 9.81], k * DT))
                         for k in range(50)])
    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


# --------------------------------------------------------------------------------- encoders
def test_encoder_counts_and_wrap():
    enc = WheelEncoders()
    c, _ = enc.measure(np.array([0.0, 0.5 * COUNT, 1.5 * COUNT, ROTOR_TURN - 0.5 * COUNT]), np.zeros(4))
    assert c.tolist() == [0, 0, 1, 8191]
    c, _ = enc.measure(np.array([ROTOR_TURN + 0.5 * COUNT, -0.5 * COUNT, -ROTOR_TURN + 0.5 * COUNT, 10.0]),
                       np.zeros(4))
    assert c[0] == 0 and c[1] == 8191 and c[2] == 0
    assert np.all((c >= 0) & (c < 8192))
    np.testing.assert_allclose(encoder_counts_to_rotor_angle(np.array([0, 4096])), [0.0, math.pi])


def test_rpm_quantisation():
    enc = WheelEncoders()
    rpm_step = 2 * math.pi / 60 / G  # wheel rad/s per rotor rpm
    _, rpm = enc.measure(np.zeros(4), np.array([1.0, -1.0, 0.4 * rpm_step, 0.6 * rpm_step]))
    assert rpm.tolist() == [183, -183, 0, 1]
    assert rpm.dtype.kind == "i"
    w = np.linspace(-60, 60, 1001)
    for chunk in w.reshape(-1, 7)[:, :4]:
        _, r = enc.measure(np.zeros(4), chunk)
        assert np.all(np.abs(enc.rpm_to_wheel_speed(r) - chunk) <= 0.5 * rpm_step + 1e-12)
    assert enc.measure(np.zeros(4), np.full(4, 1e4))[1][0] == 32767  # int16 saturation


@settings(max_examples=200, deadline=None)
@given(start=st.floats(-50.0, 50.0, allow_nan=False),
       steps=st.lists(st.floats(-0.49, 0.49, allow_nan=False), min_size=1, max_size=200))
def test_multiturn_unwrap_property(start, steps):
    """Any path whose per-sample motion is < half a rotor turn is unwrapped to within one count."""
    enc = WheelEncoders()
    tr = MultiTurnTracker()
    tr.reset(reference_angle=start)
    theta = np.full(4, start) + np.array([0.0, 0.3, -0.7, 1.1]) * COUNT
    tr.reset(reference_angle=theta)
    signs = np.array([1.0, -1.0, 1.0, -1.0])  # both directions at once
    for k in range(len(steps) + 1):
        if k:
            theta = theta + signs * steps[k - 1] * ROTOR_TURN
        counts, _ = enc.measure(theta, np.zeros(4))
        est = tr.update(counts)
        err = theta - est
        assert np.all(err > -1e-9) and np.all(err < COUNT * (1 + 1e-6)), (k, err / COUNT)


def test_multiturn_without_reference_and_aliasing():
    enc = WheelEncoders()
    tr = MultiTurnTracker()
    theta0 = 3.0  # many rotor turns
    c0, _ = enc.measure(np.full(4, theta0), np.zeros(4))
    a0 = tr.update(c0)
    np.testing.assert_allclose(a0, c0 * COUNT)
    assert np.all((a0 >= 0) & (a0 < ROTOR_TURN))
    # Relative motion is tracked exactly, many turns backwards.
    for k in range(1, 500):
        c, _ = enc.measure(np.full(4, theta0 - 0.3 * k * ROTOR_TURN), np.zeros(4))
        a = tr.update(c)
    assert a[0] - a0[0] == pytest.approx(-0.3 * 499 * ROTOR_TURN, abs=2 * COUNT)
    # More than half a turn between readings is aliased (the documented limit).
    tr.reset()
    tr.update(np.zeros(4, dtype=int))
    a = tr.update(np.full(4, int(0.6 * 8192)))
    assert a[0] < 0


def test_multiturn_max_speed_and_validation():
    # Half a rotor turn per 1 ms reading = 163 rad/s at the wheel.
    assert 0.5 * ROTOR_TURN / 1e-3 == pytest.approx(163.6, abs=0.1)
    tr = MultiTurnTracker()
    with pytest.raises(ValueError):
        tr.update(np.array([0, 0, 8192, 0]))
    with pytest.raises(ValueError):
        tr.update(np.array([0, 0, 0]))


# --------------------------------------------------------------------------------- draw wire
def test_draw_wire_accuracy_within_0p1_percent():
    dw = DrawWire()
    g = rng(3)
    worst = 0.0
    gains = []
    for _ in range(200):
        dw.reset(g)
        gains.append(dw.gain_error)
        d = g.uniform(0.2, 0.5, size=200)
        for x in d:
            m, _ = dw.measure(float(x), DT)
            worst = max(worst, abs(m - x) / x)
    assert worst <= 1e-3 + 1e-12
    assert worst > 0.5e-3  # the budget is actually used
    assert np.std(gains) > 1e-4  # per-episode gain error varies


def test_draw_wire_noise_statistics_and_bias():
    noise = SensorNoise()
    dw = DrawWire(noise)
    dw.reset(rng(4))
    d = 0.3
    m = np.array([dw.measure(d, DT)[0] for _ in range(20000)])
    rel = m / d - 1.0
    assert rel.mean() == pytest.approx(dw.gain_error, abs=3e-6)
    sigma = (1 - noise.draw_wire_bias_share) * noise.draw_wire_accuracy / 3
    assert rel.std() == pytest.approx(sigma, rel=0.05)


def test_draw_wire_noiseless_and_rate():
    dw = DrawWire(SensorNoise.none(draw_wire_rate_tau=0.02))
    dw.reset(rng())
    v = 0.1  # m/s
    rates = []
    for k in range(400):
        m, r = dw.measure(0.3 + v * k * DT, DT)
        assert m == pytest.approx(0.3 + v * k * DT, abs=1e-15)
        rates.append(r)
    assert rates[0] == 0.0
    assert rates[-1] == pytest.approx(v, rel=1e-6)
    # First-order response of the rate filter to the velocity step: 1 - exp(-k dt / tau).
    k = 9
    assert rates[k] == pytest.approx(v * (1 - math.exp(-k * DT / 0.02)), rel=1e-9)


def test_draw_wire_deterministic_given_seed():
    def run(seed):
        dw = DrawWire()
        dw.reset(rng(seed))
        return [dw.measure(0.3, DT) for _ in range(100)]
    assert run(5) == run(5)
    assert run(5) != run(6)


# --------------------------------------------------------------------------------- rate estimator
def test_rate_estimator_unfiltered_is_finite_difference():
    r = RateEstimator(tau=0.0)
    assert r.update(1.0, 0.01) == 0.0
    assert r.update(1.5, 0.01) == pytest.approx(50.0)
    assert r.update(1.4, 0.02) == pytest.approx(-5.0)
    r.reset()
    assert r.update(7.0, 0.01) == 0.0


def test_rate_estimator_arrays_and_validation():
    r = RateEstimator(tau=0.05)
    r.reset(initial_rate=np.zeros(2))
    r.update(np.array([0.0, 0.0]), DT)
    out = None
    for k in range(1, 2000):
        out = r.update(np.array([k * DT * 2.0, -k * DT]), DT)
    np.testing.assert_allclose(out, [2.0, -1.0], rtol=1e-9)
    with pytest.raises(ValueError):
        RateEstimator(tau=-1.0)
    with pytest.raises(ValueError):
        r.update(np.zeros(2), 0.0)


def test_constructor_variants_and_speed_feedback():
    p = RobotParams.default()
    assert WheelEncoders(p).gear_ratio == p.gear_ratio
    assert WheelEncoders(gear_ratio=36.0).gear_ratio == 36.0
    enc = WheelEncoders(p)
    w = np.array([0.0, 1.2345, -33.3, 61.0])
    np.testing.assert_array_equal(enc.speed_feedback(w), enc.rpm_to_wheel_speed(enc.measure(np.zeros(4), w)[1]))
    imu = Imu(dataclasses.replace(SensorNoise.none(), imu_delay=0.5), sample_period=DT, capacity=8)
    assert imu.capacity >= 0.5 / DT + 2
    imu.reset(rng())
    out = [imu.measure(float(k), 0, [0, 0, 0], [0, 0, 0], k * DT)[0][0] for k in range(400)]
    assert out[-1] == 399 - 200
