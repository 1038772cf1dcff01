"""The LQR baseline: closed-loop stability of the linear model (over d, IMU delays, frictions, randomised robots), the
design for another robot, signs, the estimator's start, the shipped gains, and balance in ODD-v0."""

from __future__ import annotations

import json
import subprocess
import sys
from functools import lru_cache

import gymnasium as gym
import numpy as np
import pytest

import odd_gym  # noqa: F401 - registers ODD-v1
import policies
from odd_gym import RobotParams, layout
from odd_gym.env import OddEnv
from odd_gym.errors import PolicyMismatchError
from odd_gym.kinematics import drive_matrix, wheel_rates
from odd_gym.randomization import sample
from odd_gym.sensors import SensorNoise
from policies import lqr
from policies import lqr_design as design
from policies.pid import D_REF_MARGIN

P = RobotParams.default()
DT = 0.005
#: smallest damping ratio accepted for the closed loop's modes below 100 rad/s ("well damped")
ZETA_MIN = 0.2
#: largest spectral radius accepted: stable, the slowest mode (offset removal: the integrals and the IMU-bias
#: estimates, seconds by design) faster than a 10 s time constant
RHO_MAX = float(np.exp(-DT / 10.0))


@lru_cache(maxsize=1)
def nominal_gains() -> lqr.LqrGains:
    return lqr.LqrGains.load(lqr.SHIPPED_PATH)


@lru_cache(maxsize=32)
def full_model(params: RobotParams, d: float, **kw) -> design.FullModel:
    return design.linearise(params, d, DT, **kw)


def figures(params: RobotParams, d: float, gains: lqr.LqrGains, delay: int = 1, **kw) -> tuple[float, float]:
    return design.loop_figures(design.closed_loop(full_model(params, d, **kw), gains, delay), DT)


def obs(command=(0, 0, 0, 0), pitch=0.0, pitch_rate=0.0, yaw_rate=0.0, d=0.32, wheel=(0, 0, 0, 0)) -> np.ndarray:
    return layout.build_observation(np.array(command, float), [pitch, 0.0], [0.0, pitch_rate, yaw_rate],
                                    [0.0, 0.0, 9.81], np.array(wheel, float), d, 0.0, np.zeros(4))


def run_env(pol, env: OddEnv, command, seconds: float, seed: int = 0, **reset) -> dict[str, np.ndarray]:
    obs_, _ = env.reset(seed=seed, options={"command": np.asarray(command, float), "pitch": 0.0, "yaw": 0.0,
                                            **reset})
    pol.reset()
    log: dict[str, list] = {"v": [], "pitch": [], "current": [], "d": []}
    for _ in range(int(round(seconds / env.dt))):
        obs_, _, terminated, _, info = env.step(pol.act(obs_))
        log["v"].append(info["body_velocity"])
        log["pitch"].append(info["pitch"])
        log["current"].append(info["wheel_currents"])
        log["d"].append(info["d"])
        if terminated:
            raise AssertionError(f"terminated at t={info['time']:.2f} s following {command} (fell={info['fell']}, "
                                 f"end stop={info['slide_end_stop']})")
    return {k: np.array(v) for k, v in log.items()}


# ---------------------------------------------------------------------------------------------
# Shipped gains, file checks, the runtime's dependencies
# ---------------------------------------------------------------------------------------------
def test_policies_import_and_the_shipped_lqr_need_neither_mujoco_nor_torch_nor_the_design():
    """The runtime path (the robot's): the shipped gains load and act without MuJoCo, torch or the design module
    (SciPy's Riccati solvers live there)."""
    code = ("import sys, types; import policies; from odd_gym import RobotParams; "
            "pol = policies.make('lqr', types.SimpleNamespace(params=RobotParams.default(), dt=0.005)); "
            "print(pol.act(__import__('numpy').zeros(22)).tolist()); "
            "print(sorted(m for m in ('mujoco', 'torch', 'policies.lqr_design', 'scipy.linalg') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_shipped_gains_are_for_the_default_robot_and_reproduce():
    shipped = nominal_gains()
    assert shipped.params_digest == P.digest() and shipped.dt == DT
    assert shipped.design_version == lqr.DESIGN_VERSION
    fresh = design.cached_design(P, DT)
    for name in ("d_grid", "K", "Nz", "Nu", "Ae", "Be", "Ce", "L"):
        a, b = getattr(fresh, name), getattr(shipped, name)
        assert np.allclose(a, b, rtol=1e-4, atol=1e-6 * np.max(np.abs(b))), \
            f"{name} no longer what the design gives: python -m policies.lqr_design --write"
    assert fresh.xdot_step_lean == pytest.approx(shipped.xdot_step_lean, rel=1e-4)


def test_gains_refused_for_another_robot_or_period(tmp_path):
    other = P.replace(payload_mass=5.0)
    with pytest.raises(PolicyMismatchError, match="designed for robot parameters"):
        lqr.load(other, DT)
    with pytest.raises(PolicyMismatchError, match="control period"):
        lqr.load(P, 0.01)
    with pytest.warns(UserWarning, match="allowed"):
        assert isinstance(lqr.load(other, DT, allow_param_mismatch=True), lqr.LqrPolicy)
    data = json.loads(lqr.SHIPPED_PATH.read_text())
    data["design_version"] = lqr.DESIGN_VERSION + 1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(PolicyMismatchError, match="design version"):
        lqr.load(P, DT, bad)
    data = json.loads(lqr.SHIPPED_PATH.read_text())
    data["K"] = data["K"][:-1]
    bad.write_text(json.dumps(data))
    with pytest.raises(PolicyMismatchError, match="invalid LQR gains"):
        lqr.load(P, DT, bad)


def test_save_load_round_trip(tmp_path):
    g = nominal_gains()
    path = tmp_path / "g.json"
    g.save(path)
    h = lqr.LqrGains.load(path)
    assert np.array_equal(h.K, g.K) and np.array_equal(h.L, g.L) and h.params_digest == g.params_digest
    a = lqr.LqrPolicy(g).act(obs(pitch=0.02))
    b = lqr.LqrPolicy(h).act(obs(pitch=0.02))
    assert np.array_equal(a, b)


def test_make_designs_for_a_robot_without_shipped_gains():
    other = P.replace(payload_com_height=0.36)
    pol = lqr.make(other, DT)
    assert pol.gains.params_digest == other.digest()
    assert lqr.make(other, DT).gains is pol.gains  # cached per process
    assert "lqr" in policies.NAMES


# ---------------------------------------------------------------------------------------------
# The linear closed loop
# ---------------------------------------------------------------------------------------------
def spacings(gains: lqr.LqrGains) -> list[float]:
    """The grid and the midpoints between its points (where the schedule interpolates)."""
    g = gains.d_grid
    return sorted([*g, *(0.5 * (g[1:] + g[:-1]))])


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_closed_loop_is_stable_and_damped_over_the_slide_range(delay):
    """IMU delays of 0, 5 and 10 ms (the benchmark's randomisation range); the estimator assumes 5 ms."""
    g = nominal_gains()
    for d in spacings(g):
        rho, zeta = figures(P, float(d), g, delay)
        assert rho < RHO_MAX and zeta >= ZETA_MIN, f"d={d:.3f}, delay {delay}: rho {rho:.4f}, zeta {zeta:.2f}"


@pytest.mark.parametrize("kw", [{"friction_slope": P.motor_coulomb_friction / design.FRICTION_EPS},
                                {"slide_friction": True}])
def test_closed_loop_tolerates_the_coulomb_frictions_the_design_left_out(kw):
    g = nominal_gains()
    for d in g.d_grid[::2]:
        rho, zeta = figures(P, float(d), g, 1, **kw)
        assert rho < RHO_MAX and zeta >= ZETA_MIN, f"{kw} d={d:.3f}: rho {rho:.4f}, zeta {zeta:.2f}"


def test_closed_loop_stable_on_the_benchmarks_randomised_robots():
    """The nominal gains on the 20 robots odd_gym.randomization draws for the benchmark (seeds 1..20), each with its own
    IMU delay; at d_init and near both ends of the slides."""
    g = nominal_gains()
    worst = (0.0, 1.0)
    for seed in range(1, 21):
        params, noise, _ = sample(seed)
        delay = design.imu_delay_steps(noise.imu_delay, DT)
        for d in (g.d_grid[0], P.d_init, g.d_grid[-1]):
            rho, zeta = figures(params, float(d), g, delay)
            worst = (max(worst[0], rho), min(worst[1], zeta))
            assert rho < RHO_MAX and zeta >= ZETA_MIN, f"seed {seed}, d={d:.3f}: rho {rho:.4f}, zeta {zeta:.2f}"
    print(f"randomised robots: spectral radius <= {worst[0]:.4f}, damping >= {worst[1]:.2f}")


def test_the_design_model_is_the_one_the_env_follows():
    """The virtual contact's couplings stiffen under load (solimp 0.95 -> 0.99): ODD-v0's responses to steps of the
    wheel-speed targets (after the suspension settled) follow the loaded linearisation, not the one at zero torque;
    this is why the design uses the former."""
    j = drive_matrix(P.d_init, P.wheel_radius, P.wheel_spacing, P.roller_angles)
    models = {loaded: design.linearise(P, P.d_init, DT, loaded_equalities=loaded) for loaded in (True, False)}
    for k, (name, cmd) in enumerate((("xdot", 0.2), ("ydot", 0.2), ("phidot", 0.5), ("ddot", 0.05))):
        c = np.zeros(4)
        c[k] = cmd
        u = j @ c
        env = OddEnv(P, sensor_noise=SensorNoise.none())
        env.reset(seed=0, options={"command": np.zeros(4), "pitch": 0.0, "d": P.d_init, "yaw": 0.0})
        for _ in range(100):
            env.step(np.zeros(4))
        true = np.array([env.step(u / layout.WHEEL_SPEED_SCALE)[4]["body_velocity"][k] for _ in range(30)])
        errs = {}
        for loaded, full in models.items():
            x = np.zeros(full.Phi.shape[0])
            lin = []
            for _ in range(30):
                x = full.Phi @ x + full.Gamma @ u
                lin.append(full.Cz[design.Z[name]] @ x)
            errs[loaded] = float(np.sqrt(np.mean((np.array(lin) - true) ** 2)) / np.sqrt(np.mean(true**2)))
        print(f"{name} step: relative RMS error of the loaded model {errs[True]:.3f}, of the model at rest "
              f"{errs[False]:.3f}")
        assert errs[True] < 0.2 and errs[False] > 1.5 * errs[True], (name, errs)


def linear_run(pol, full: design.FullModel, delay: int = 1, steps: int = 2000) -> float:
    """Largest |wheel-speed target| (rad/s) over the last second of ``pol`` balancing the linear model ``full`` from
    a 0.01 rad lean (inf if it diverged): the policy object itself in the loop, observations built from the model."""
    pol.reset()
    x = np.zeros(full.Phi.shape[0])
    x[[i for i in range(full.Phi.shape[0]) if full.Cz[design.Z["pitch"], i] == 1.0][0]] = 0.01
    imu = [full.Cz[design.IMU_STATES] @ x] * (delay + 1)
    out = []
    for _ in range(steps):
        y = imu[-1 - delay]
        o = layout.build_observation(np.zeros(4), y[0:2], y[2:5], [0.0, 0.0, 9.81], full.Cw @ x,
                                     P.d_init + float(full.Cd[0] @ x), 0.0, np.zeros(4))
        a = pol.act(o.astype(float)) * layout.WHEEL_SPEED_SCALE
        x = full.Phi @ x + full.Gamma @ a
        imu.append(full.Cz[design.IMU_STATES] @ x)
        out.append(np.abs(a).max())
        if not np.all(np.isfinite(x)) or abs(imu[-1][0]) > 1.0:
            return float("inf")
    return float(max(out[-200:]))


def test_the_tuned_pid_is_stable_on_the_design_model_and_not_on_the_model_at_rest():
    """An independent route to the same choice: the PID (tuned in the nonlinear env, never on a linear model) settles
    on the loaded linearisation and diverges on the one at zero torque; the LQR's own closed loop agrees with the
    eigenvalues when its policy object runs on the linear model."""
    pid = policies.make("pid", type("E", (), {"params": P, "dt": DT})())
    assert linear_run(pid, full_model(P, P.d_init)) < 0.05
    assert linear_run(pid, full_model(P, P.d_init, loaded_equalities=False)) > 5.0
    assert linear_run(lqr.LqrPolicy(nominal_gains()), full_model(P, P.d_init)) < 0.05


def test_speed_loop_and_motor_are_in_the_model():
    """A held wheel-speed target: the modelled wheels reach it through the PI loop and the current lag, the current
    is what the PI asks for (the speed loop's states are part of the linear model)."""
    full = full_model(P, P.d_init)
    u = np.full(4, 2.0)
    x = full.Gamma @ u  # one policy step from rest
    w = full.Cw @ x
    assert np.all(w > 0.5) and np.all(w < 3.5)
    i = full.Ci @ x
    assert np.all(np.abs(i) > 0.1)
    for _ in range(40):
        x = full.Phi @ x + full.Gamma @ u
    assert np.allclose(full.Cw @ x, 2.0, atol=0.3)  # relative wheel speeds at the target (the body tips slowly)


# ---------------------------------------------------------------------------------------------
# Another robot, without retuning
# ---------------------------------------------------------------------------------------------
CHANGED = P.replace(payload_mass=5.0, payload_com_height=0.40, d_min=0.25, d_max=0.60, d_init=0.40)


@lru_cache(maxsize=1)
def changed_gains() -> lqr.LqrGains:
    return design.cached_design(CHANGED, DT)


def test_changed_robot_design_is_stable_over_its_slide_range():
    """Heavier payload (5 kg, +43 %), higher CoM (0.40 m, +25 %), a slide range of 0.25..0.60 m: the same design
    settings give a stable, damped loop, and gains that differ from the default robot's."""
    g = changed_gains()
    assert g.d_grid[0] == pytest.approx(0.25 + D_REF_MARGIN) and g.d_grid[-1] == pytest.approx(0.60 - D_REF_MARGIN)
    assert not np.allclose(g.K, nominal_gains().K, rtol=0.05)
    for d in g.d_grid[::2]:
        for delay in (0, 1, 2):
            rho, zeta = figures(CHANGED, float(d), g, delay)
            assert rho < RHO_MAX and zeta >= ZETA_MIN, f"d={d:.3f}, delay {delay}: rho {rho:.4f}, zeta {zeta:.2f}"


def test_changed_robot_balances_and_tracks_in_the_env():
    env = OddEnv(CHANGED)
    pol = policies.make("lqr", env)
    assert pol.gains.params_digest == CHANGED.digest()
    for cmd in ((0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.5, 0.0), (0.0, 0.2, 0.0, 0.05)):
        log = run_env(pol, env, cmd, 4.0, d=CHANGED.d_init)
        err = log["v"][200:] - np.array(cmd)
        assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.05, (cmd, np.sqrt(np.mean(err**2, axis=0)))
        assert np.sqrt(np.mean(log["pitch"][200:] ** 2)) < 0.05


# ---------------------------------------------------------------------------------------------
# Signs, determinism, bad input
# ---------------------------------------------------------------------------------------------
def test_forward_lean_drives_the_wheels_forward():
    pol = lqr.LqrPolicy(nominal_gains())
    for sign in (1.0, -1.0):
        pol.reset()
        for _ in range(10):
            a = pol.act(obs(pitch=0.05 * sign))
        assert np.all(np.sign(a) == sign) and np.allclose(a, a[0], rtol=0.05), a


def test_forward_command_first_backs_up_to_lean_forward():
    pol = lqr.LqrPolicy(nominal_gains())
    a = pol.act(obs(command=(0.3, 0, 0, 0)))
    assert np.all(a < 0)  # non-minimum phase: the wheels roll back so the body tips forward


def test_lateral_yaw_and_spacing_commands_go_through_the_kinematics():
    pol = lqr.LqrPolicy(nominal_gains())
    for cmd in ((0, 0.3, 0, 0), (0, 0, 0.8, 0), (0, 0, 0, 0.05)):
        pol.reset()
        a = pol.act(obs(command=cmd, d=0.32))
        mix = wheel_rates(np.array(cmd, float), 0.32, P.wheel_radius, P.wheel_spacing, P.roller_angles)
        assert np.all(np.sign(a) == np.sign(mix)), (cmd, a, mix)
    pol.reset()
    a = pol.act(obs(command=(0, 0, 0.5, 0)))
    assert a[0] < a[3] and a[1] < a[2]  # turning left (CCW): the left wheels (1, 2) slower


def test_spacing_error_spreads_the_groups():
    pol = lqr.LqrPolicy(nominal_gains())
    pol.act(obs(d=0.32))  # the reference latches the first measurement
    for _ in range(3):
        a = pol.act(obs(d=0.30))
    mix = wheel_rates([0, 0, 0, 1.0], 0.30, P.wheel_radius, P.wheel_spacing, P.roller_angles)
    assert np.all(np.sign(a) == np.sign(mix))


def test_act_is_deterministic_and_stateful_only_through_reset():
    rng = np.random.default_rng(0)
    seq = [obs(command=rng.uniform(-0.3, 0.3, 4) * [1, 1, 1, 0.2], pitch=rng.normal(0, 0.02),
               pitch_rate=rng.normal(0, 0.1), yaw_rate=rng.normal(0, 0.1), d=0.3 + 0.05 * rng.random(),
               wheel=rng.normal(0, 1, 4)) for _ in range(50)]
    pol = lqr.LqrPolicy(nominal_gains())
    first = [pol.act(o).copy() for o in seq]
    pol.reset()
    again = [pol.act(o).copy() for o in seq]
    other = lqr.LqrPolicy(nominal_gains())
    fresh = [other.act(o).copy() for o in seq]
    assert all(np.array_equal(a, b) and np.array_equal(a, c) for a, b, c in zip(first, again, fresh, strict=True))
    assert all(np.all(np.abs(a) <= 1.0) for a in first)


def test_bad_observations_are_refused_and_leave_the_state_alone():
    pol = lqr.LqrPolicy(nominal_gains())
    pol.act(obs(pitch=0.01))
    before = pol.act(obs(pitch=0.01)), pol._x.copy()
    bad = obs(pitch=0.01)
    bad[5] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pol.act(bad)
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros(5))
    assert np.array_equal(pol._x, before[1])


def test_the_estimator_starts_from_the_measurement():
    """At arming while rolling, the first estimate has the body velocity the encoders and gyro give."""
    pol = lqr.LqrPolicy(nominal_gains())
    wheel = wheel_rates([0.4, 0.1, 0.3, 0.0], 0.32, P.wheel_radius, P.wheel_spacing, P.roller_angles)
    pol.act(obs(command=(0.4, 0.1, 0.3, 0), yaw_rate=0.3, wheel=wheel))
    x = pol._initial_estimate(np.r_[0.0, 0.0, 0.0, 0.0, 0.3, wheel], 0.32)
    assert np.allclose(x[[2, 3, 4, 5]], [0.4, 0.1, 0.3, 0.0], atol=1e-9)
    assert pol._xdot_ref == pytest.approx(0.4)


def test_forward_command_governor():
    pol = lqr.LqrPolicy(nominal_gains())
    assert 0.3 < pol.max_step < 1.0 and pol.max_accel == pytest.approx(9.81 * np.tan(lqr.LEAN_LIMIT))
    pol.reset()
    pol._xdot_ref, pol._step_budget = 0.0, pol.max_step
    assert pol._shape_xdot(0.3) == pytest.approx(0.3)  # a small step passes at once
    pol._xdot_ref, pol._step_budget = 0.0, pol.max_step
    r = [pol._shape_xdot(0.8) for _ in range(200)]
    assert r[0] == pytest.approx(pol.max_step + pol.max_accel * DT)
    assert np.all(np.diff(r[1:]) <= pol.max_accel * DT + 1e-12) and r[-1] == pytest.approx(0.8)


# ---------------------------------------------------------------------------------------------
# In the env
# ---------------------------------------------------------------------------------------------
def test_balances_and_tracks_in_the_env():
    env = gym.make("ODD-v1")
    pol = policies.make("lqr", env)
    assert pol.dt == env.unwrapped.dt and pol.action_mode == env.unwrapped.action_mode
    for cmd in ((0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0), (0.0, 0.2, 0.5, 0.0), (0.0, 0.0, 0.0, 0.05)):
        log = run_env(pol, env.unwrapped, cmd, 4.0, d=P.d_init)
        err = log["v"][200:] - np.array(cmd)
        assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.04, (cmd, np.sqrt(np.mean(err**2, axis=0)))
    log = run_env(pol, env.unwrapped, (0.0, 0.0, 0.0, 0.0), 4.0, d=P.d_init)
    assert np.mean(np.abs(log["current"])) < 1.0  # standing on noisy sensors costs little current
    assert np.sqrt(np.mean(log["pitch"] ** 2)) < 0.01


def test_survives_the_largest_commands_and_end_stops():
    env = OddEnv(P)
    pol = lqr.LqrPolicy(nominal_gains())
    for cmd in ((0.8, 0.0, 0.0, 0.0), (0.8, 0.5, 1.5, 0.0), (-0.8, -0.5, -1.5, 0.0)):
        log = run_env(pol, env, cmd, 4.0, d=P.d_init)
        assert np.abs(log["pitch"]).max() < 0.4
    log = run_env(pol, env, (0.0, 0.0, 0.0, 0.12), 4.0, d=P.d_init)  # 0.48 m asked for, 0.165 m of slide left
    assert log["d"][-1] == pytest.approx(P.d_max - D_REF_MARGIN, abs=0.005)


def test_batch_rows_are_the_one_robot_policy_bit_for_bit():
    """LqrBatch row i acts as an LqrPolicy fed robot i's observations, to the last bit (act_batch for all rows,
    act_rows for some, leaving the others' states alone): over random observation streams with spacings inside and
    outside the schedule's grid, commands that saturate the wheels (the anti-windup branch) and drive d_ref into
    its limits, rows reset at different steps; refusals as act's."""
    gains = nominal_gains()
    n, steps = 5, 120
    rng = np.random.default_rng(3)
    batch = lqr.LqrPolicy(gains).batch(n)
    ones = [lqr.LqrPolicy(gains) for _ in range(n)]
    lo, hi = gains.d_limits
    d = rng.uniform(lo - 0.02, hi + 0.02, n)
    clipped = 0
    for k in range(steps):
        d = d + rng.normal(0.0, 0.004, n)
        rows = []
        for i in range(n):
            big = 3.0 if (k // 20 + i) % 3 == 0 else 0.3  # every third stretch asks for more than the wheels give
            rows.append(obs(command=rng.normal(0.0, big, 4), pitch=rng.normal(0, 0.05), pitch_rate=rng.normal(0, 0.5),
                            yaw_rate=rng.normal(0, 0.5), d=float(d[i]), wheel=rng.normal(0, 20, 4)))
        o = np.stack(rows).astype(np.float32)
        if k in (40, 77):
            reset = np.array([k % n, (k + 2) % n])
            batch.reset(reset)
            for i in reset:
                ones[i].reset()
        if k % 3 == 2:  # some steps ask for some rows only: the others' states must not move
            some = np.array([i for i in range(n) if (i + k) % 2 == 0])
            got = batch.act_rows(o, some)
            want = np.stack([ones[i].act(o[i]) for i in some])
        else:
            got = batch.act_batch(o)
            want = np.stack([p.act(o[i]) for i, p in enumerate(ones)])
        assert np.array_equal(got, want), k
        clipped += int(np.sum(np.max(np.abs(want), axis=1) >= 1.0))
    assert clipped >= 5  # the saturated branch ran (10 of 600 rows with this seed)
    with pytest.raises(ValueError, match="shape"):
        batch.act_batch(o[:2])
    o[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"rows \[1\]"):
        batch.act_batch(o)
    with pytest.raises(ValueError, match="n >= 1"):
        lqr.LqrPolicy(gains).batch(0)
