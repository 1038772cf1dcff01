"""System identification: the excitation runs, the log reader, the stand, the replays, and round trips (logs of a
perturbed simulated robot through the real runtime, identified back): a small one in the default suite, the full one
marked slow."""

from __future__ import annotations

import numpy as np
import pytest

import policies
import sysid.replay as rp
from deploy.runtime import RobotLike, log_columns
from odd_gym import kinematics, layout
from odd_gym.params import RobotParams
from policies.excitation import RUNS, ExcitationPolicy
from simrobot.harness import run_stand, run_virtual
from simrobot.robot import Latency
from sysid.__main__ import main as sysid_main
from sysid.fit import get_value, set_values
from sysid.logs import LogError, read_log
from sysid.replay import ImuBias
from sysid.report import spacing_mode
from sysid.roundtrip import TOLERANCE, perturbed, roundtrip

D = RobotParams.default()


def test_excitation_runs_are_policies():
    for name, run in RUNS.items():
        pol = policies.make(f"excite:{name}", RobotLike(D, 0.005))
        assert isinstance(pol, ExcitationPolicy) and pol.action_mode == "speed"
        obs = np.zeros(layout.OBS_SIZE, dtype=np.float32)
        obs[layout.OBS_SLICES["spacing"]] = D.d_init
        pol.reset()
        a = pol.act(obs)
        assert a.shape == (4,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        assert run.duration > 5.0
    w = RUNS["wheels_off"]
    t = np.arange(0.0, w.duration, 0.005)
    v = np.array([w.value(x) for x in t])
    assert np.abs(v).max() < 45.0  # below the supervisor's 55 rad/s
    slow = np.abs(v[t > 1.0]) < 0.5  # no wheel dwells near rest (a wheel at rest repeats its ESC frame)
    for k in range(4):
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], slow[:, k].astype(int), [0]]))))[::2]
        assert runs.size == 0 or runs.max() * 0.005 < 0.2, k  # crossings of zero only, no holds at rest
    d = RUNS["d_ramps"]
    assert {round(abs(d.value(x)[3]), 3) for x in np.arange(0, d.duration, 0.1)} == {0.0, 0.01, 0.02, 0.04}
    with pytest.raises(ValueError, match="unknown excitation run"):
        policies.make("excite:nope", RobotLike(D, 0.005))


def test_log_reader_refuses_what_it_cannot_use(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,cycle,state\n0.001,0,0\n")
    with pytest.raises(LogError, match="missing columns"):
        read_log(bad, "stand")
    cols = log_columns()
    never = tmp_path / "never.csv"
    never.write_text(",".join(cols) + "\n" + "\n".join(",".join(["0"] * len(cols)) for _ in range(20)) + "\n")
    with pytest.raises(LogError, match="never armed"):
        read_log(never, "stand")
    with pytest.raises(LogError, match="not a readable"):
        read_log(tmp_path / "missing.csv", "stand")
    assert sysid_main(["fit", "--log", f"nope={never}"]) == 2
    assert sysid_main(["fit", "--log", f"stand={never}"]) == 2


def test_values_and_biases_round_trip_through_set_values():
    names = ["torque_constant", "wheel_radius_offsets[2]", "roller_angles[1]", "imu.pitch", "imu.gyro_z"]
    p, b = set_values(D, ImuBias(), names, [0.31, 2e-4, -0.8, 0.003, -0.002])
    assert p.wheel_radius_offsets == (0.0, 0.0, 2e-4, 0.0) and p.roller_angles[1] == -0.8
    assert [get_value(p, b, n) for n in names] == [0.31, 2e-4, -0.8, 0.003, -0.002]
    assert b.gyro == (0.0, 0.0, -0.002)


def test_stand_robot_keeps_the_wheels_in_the_air():
    res, rt, robot = run_stand(1.5, params=D)
    assert res.fault == 0 and res.armed_at == res.armed_at
    assert robot.held
    d, idx = robot.data, robot.index
    assert d.qpos[idx.root_qpos + 2] > D.wheel_radius + 0.04
    assert np.abs(d.qvel[idx.wheel_qvel]).max() > 2.0  # the wheels spin, the robot does not move
    assert robot.truth["B"] == [] or np.ptp(np.asarray(robot.truth["B"])[:, :2]) < 1e-9


@pytest.mark.integration
def test_quick_round_trip(tmp_path):
    """Logs of a perturbed simulated robot (runtime, CAN, simulated ESCs): the motor and the slide friction back."""
    rt = roundtrip(tmp_path, quick=True, plots=False)
    est = {n: v for s in rt.result.stages.values() for n, v in zip(s.names, s.value, strict=True)}
    truth = perturbed()
    for name in ("torque_constant", "motor_coulomb_friction", "motor_viscous_friction"):
        assert est[name] == pytest.approx(getattr(truth, name), rel=0.01), name
    # 3.91 N for a truth of 3.6 with the replay's tilt lag, 3.48 without (2026-12-21): on 6.5 s of d_moves the fit
    # moves by ~10 % when the replay changes slightly (docs/deploy.md); the yaw-rate bias comes back ~45x closer
    assert est["slide_friction"] == pytest.approx(truth.slide_friction, rel=0.1)
    assert abs(est["imu.gyro_z"] - rt.bias.gyro[2]) < 5e-4
    assert (tmp_path / "params.yaml").is_file() and (tmp_path / "fit_report.md").is_file()
    ident = RobotParams.from_yaml(tmp_path / "params.yaml")
    assert ident.torque_constant == pytest.approx(est["torque_constant"])


@pytest.mark.slow
def test_full_round_trip(tmp_path):
    """Every run, every fitted field (~12-15 min): what docs/deploy.md reports (the shipped robot with the tilt lag,
    2026-12-21) holds: the motor and the CoM height within 5 % of the value, the slide Coulomb friction within 10 %,
    the asymmetry within 10 % of its perturbation, the partly identified fields moved towards the truth."""
    rt = roundtrip(tmp_path, quick=False, plots=True, max_nfev=25)
    est = {n: v for s in rt.result.stages.values() for n, v in zip(s.names, s.value, strict=True)}
    truth = perturbed()
    for name in ("torque_constant", "motor_coulomb_friction", "motor_viscous_friction", "payload_com_height"):
        assert est[name] == pytest.approx(getattr(truth, name), rel=TOLERANCE), name
    assert est["slide_friction"] == pytest.approx(truth.slide_friction, rel=0.1)
    assert rt.errors["slide_asymmetry"] <= 0.1
    assert rt.errors["payload_com_height"] < 0.4  # 0.26 measured; 0.68 without the tilt lag
    assert abs(est["imu.roll"] - rt.bias.roll) < 2e-4 and abs(est["imu.gyro_z"] - rt.bias.gyro[2]) < 3e-4
    for i in range(4):
        assert rt.errors[f"roller_angles[{i}]"] < 0.8
    assert rt.errors["centering_backlash"] < 0.5
    r = np.array(est_offsets := [est[f"wheel_radius_offsets[{i}]"] for i in range(4)])
    t = np.array(truth.wheel_radius_offsets)
    assert np.abs((r - r.mean()) - (t - t.mean())).max() < 1e-4, est_offsets  # the differences between wheels


def test_spacing_mode_is_the_kinematics_ddot_row():
    """The report's d-mode current weights come from the forward kinematics: (i1 - i2 - i3 + i4) / 4 for the
    default +-45 deg rollers, and driving the wheels along them moves d only."""
    p = RobotParams.default()
    m = spacing_mode(p)
    np.testing.assert_allclose(m, [0.25, -0.25, -0.25, 0.25], atol=1e-12)
    v = kinematics.body_velocity(m, p.d_init, p.wheel_radius, p.wheel_spacing, p.roller_angles)
    np.testing.assert_allclose(v[:3], 0.0, atol=1e-12)
    assert v[3] > 0


@pytest.mark.integration  # runtime and replay runs, ~5 s
def test_the_runtime_sees_the_tilt_one_policy_step_late_as_the_replay_models(tmp_path):
    """Why sysid.replay.TILT_LAG_STEPS is 1: the same run of the same simulated robot logged through a bus without
    transport latency and through the default one (0.2 ms from sample to bus) differs in the tilt by exactly one
    policy step (the attitude frame misses the policy's cycle), and in nothing else by a clean shift."""
    truth = perturbed()
    logs = []
    for tx in (0.0, Latency().tx_latency):
        path = tmp_path / f"x_moves_{tx}.csv"
        run_virtual(3.5, policy="excite:x_moves", params=truth, seed=7, log_path=str(path),
                    robot_kw={"latency": Latency(tx_latency=tx)})
        logs.append(read_log(path, "x_moves"))
    m = min(len(lg.obs) for lg in logs)

    def shift(key: str) -> tuple[int, float]:
        """(the lag of the latency's log behind the other's, in policy steps; residual there / residual at 0)"""
        x, y = (lg.obs[:m, layout.OBS_SLICES[key]][:, 0] for lg in logs)
        err = {L: float(np.mean((x[10 - L : m - 10 - L] - y[10:m - 10]) ** 2)) for L in (-2, -1, 0, 1, 2)}
        best = min(err, key=err.get)
        return best, err[best] / max(err[0], 1e-30)

    lag, ratio = shift("tilt")
    assert lag == rp.TILT_LAG_STEPS == 1 and ratio < 0.05
    for key in ("gyro", "spacing"):
        assert shift(key)[0] == 0, key
