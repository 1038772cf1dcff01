"""The built robot's imperfections in the model: slides (Stribeck friction, asymmetry), centering play and stiffness,
per-wheel radius, the noslip option, their randomisation; and that at their defaults nothing changes."""

from __future__ import annotations

import hashlib
import json
import math

import mujoco
import numpy as np
import pytest

from eval.studies.creep import rolling_error
from odd_gym.errors import InvalidParamsError
from odd_gym.model import SOLVERS, ModelIndex, build_model
from odd_gym.model.builder import CENTERING_TENDON, STRIBECK_ACTUATORS, centering_stiffness_limit
from odd_gym.params import ADDED_FIELDS, RobotParams, _canon
from odd_gym.plant import Plant
from odd_gym.randomization import Randomization, sample

D = RobotParams.default()


def _ids(m: mujoco.MjModel):
    o = mujoco.mjtObj
    act = [mujoco.mj_name2id(m, o.mjOBJ_ACTUATOR, n) for n in STRIBECK_ACTUATORS]
    ten = mujoco.mj_name2id(m, o.mjOBJ_TENDON, CENTERING_TENDON)
    return act, ten


def test_added_fields_default_to_the_ideal_robot_and_keep_its_digest():
    p = RobotParams()
    assert all(getattr(D, k) == getattr(p, k) for k in ADDED_FIELDS)
    # the digest of the first release's field set (what policy files and calibrations recorded)
    old = {k: v for k, v in D.to_dict().items() if k not in ADDED_FIELDS}
    blob = json.dumps(old, sort_keys=True, separators=(",", ":"), default=float)
    assert D.legacy_digest() == hashlib.sha256(blob.encode()).hexdigest()[:16]
    canon = {k: [_canon(x) for x in v] if isinstance(v, list) else _canon(v) for k, v in old.items()}
    blob = json.dumps(canon, sort_keys=True, separators=(",", ":"))
    assert D.digest() == hashlib.sha256(blob.encode()).hexdigest()[:16]
    for name, value in [("slide_stiction", 0.5), ("slide_asymmetry", 0.1), ("centering_backlash", 1e-4),
                        ("wheel_radius_offsets", (1e-4, 0, 0, 0)), ("noslip_iterations", 2)]:
        assert D.replace(**{name: value}).digest() != D.digest(), name


def test_default_model_has_the_new_elements_idle():
    """Same sizes for every robot (a batch can mix them), and on the ideal robot the new elements exert nothing:
    the Stribeck actuators have zero gain, the centering tendon no stiffness or limit, the equality is active."""
    m = build_model(D)
    act, ten = _ids(m)
    assert np.all(m.actuator_gainprm[act, 2] == 0.0)
    assert m.tendon_stiffness[ten] == 0.0 and not m.tendon_limited[ten]
    assert m.eq_active0[ModelIndex.from_model(m).equality_centering]
    v1 = SOLVERS["v1"]["virtual"]
    assert m.opt.noslip_iterations == v1.noslip_iterations and m.opt.ls_iterations == v1.ls_iterations == 8
    m0 = build_model(D, solver="v0")  # ODD-v0's contact settings
    assert m0.opt.noslip_iterations == 0 and m0.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    real = build_model(RobotParams.realistic())
    for attr in ("nq", "nv", "nu", "nbody", "ngeom", "ntendon", "neq", "nmesh", "nmeshvert", "nsensordata"):
        assert getattr(real, attr) == getattr(m, attr), attr
    d = mujoco.MjData(m)
    ModelIndex.from_model(m).set_pose(m, d, 0.32)
    d.ctrl[ModelIndex.from_model(m).motor_actuators] = [1.0, -1.0, 0.5, -0.5]
    for _ in range(200):
        mujoco.mj_step(m, d)
        assert np.all(d.actuator_force[act] == 0.0) and d.ten_length is not None


def test_realistic_profile_loads_and_differs_only_in_the_imperfections():
    r = RobotParams.realistic()
    diff = {k for k, v in r.to_dict().items() if v != D.to_dict()[k]}
    assert diff <= ADDED_FIELDS | {"roller_angles"}
    assert r.slide_stiction > 0 and r.centering_backlash > 0 and r.noslip_iterations > 0
    assert RobotParams.load("realistic") == r and RobotParams.load("ideal") == D
    with pytest.raises(InvalidParamsError, match="neither a profile"):
        RobotParams.load("no_such_robot")


def _slide_response(p: RobotParams, force: float, seconds: float = 1.5) -> tuple[float, float, float]:
    """Floating robot (no gravity, root held), the same outward force on both slides: (final left and right slide
    speeds m/s, q_left - q_right m)."""
    m = build_model(p, timestep=0.001)
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    idx = ModelIndex.from_model(m)
    idx.set_pose(m, d, 0.22)
    root = d.qpos[idx.root_qpos:idx.root_qpos + 7].copy()
    for _ in range(int(seconds / m.opt.timestep)):
        d.qfrc_applied[idx.slide_left_qvel] = force
        d.qfrc_applied[idx.slide_right_qvel] = force
        d.qpos[idx.root_qpos:idx.root_qpos + 7] = root
        d.qvel[idx.root_qvel:idx.root_qvel + 6] = 0.0
        mujoco.mj_step(m, d)
    return (float(d.qvel[idx.slide_left_qvel]), float(d.qvel[idx.slide_right_qvel]),
            float(d.qpos[idx.slide_left_qpos] - d.qpos[idx.slide_right_qpos]))


def test_stiction_holds_below_breakaway_and_slides_at_coulomb_above():
    p = D.replace(slide_stiction=2.0, noslip_iterations=2)  # breakaway 5 N per slide, Coulomb 3 N
    v_l, v_r, _ = _slide_response(p, 4.5)
    assert abs(v_l) < 2e-3 and abs(v_r) < 2e-3  # held (creep of the solver's friction only)
    v_l, v_r, _ = _slide_response(p, 5.5, seconds=0.3)
    assert v_l > 0.05 and v_r > 0.05  # broke away and accelerates: sliding friction is below 5.5 N
    # once sliding, the net friction is Coulomb + viscous: 4.0 N of push keeps it going (it would not start it)
    m = build_model(p, timestep=0.001)
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    idx = ModelIndex.from_model(m)
    idx.set_pose(m, d, 0.22)
    d.qvel[idx.slide_left_qvel] = d.qvel[idx.slide_right_qvel] = 0.1
    root = d.qpos[idx.root_qpos:idx.root_qpos + 7].copy()
    for _ in range(300):
        d.qfrc_applied[[idx.slide_left_qvel, idx.slide_right_qvel]] = 4.0
        d.qpos[idx.root_qpos:idx.root_qpos + 7] = root
        d.qvel[idx.root_qvel:idx.root_qvel + 6] = 0.0
        mujoco.mj_step(m, d)
    assert d.qvel[idx.slide_left_qvel] > 0.05


def test_asymmetric_slides_and_centering_play():
    # left slide 4.5 N, right 1.5 N; 2.5 N on each: the right group runs ahead through the play (0.5 mm of
    # q_left - q_right each way), then the play's end couples both: 5 N against 6 N, they stop
    _, _, s = _slide_response(D.replace(slide_asymmetry=0.5, centering_backlash=1e-3), 2.5, seconds=0.3)
    assert -0.6e-3 < s < -0.4e-3
    _, _, s = _slide_response(D.replace(slide_asymmetry=0.5), 2.5, seconds=0.3)
    assert abs(s) < 0.1e-3  # rigid: the equality holds them together
    with pytest.raises(ValueError, match="too stiff"):
        build_model(D.replace(centering_stiffness=5e5))
    m = build_model(D)
    assert 1e4 < centering_stiffness_limit(m) < 3e4


def test_per_wheel_radius_reaches_the_contact():
    p = D.replace(wheel_radius_offsets=(3e-4, -2e-4, 0.0, 1e-4))
    m = build_model(p)
    for i, r in enumerate(p.wheel_radii, start=1):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wheel{i}_contact")
        assert m.geom_size[g, 0] == pytest.approx(r)
    with pytest.raises(InvalidParamsError, match="wheel_radius_offsets"):
        D.replace(wheel_radius_offsets=(0.0, 0.0, 0.0))


def test_noslip_removes_the_creep_at_10_mm_per_s():
    """The issue's target: rolling error along the driven direction <= 1 % of ddot at 10 mm/s (virtual model), on
    the default (v1) contact settings and with a robot's own noslip pass on v0's; v0 alone creeps."""
    e0, _ = rolling_error(D, (0.0, 0.0, 0.0, 0.01), seconds=2.0, solver="v0")
    e2, _ = rolling_error(D.replace(noslip_iterations=2), (0.0, 0.0, 0.0, 0.01), seconds=2.0, solver="v0")
    e1, _ = rolling_error(D, (0.0, 0.0, 0.0, 0.01), seconds=2.0)
    assert abs(e0[3]) > 0.05 * 0.01  # ODD-v0's solver: ~8.5 % (docs/model.md)
    assert abs(e2[3]) < 0.01 * 0.01
    assert abs(e1[3]) < 0.01 * 0.01


def test_default_randomization_is_unchanged_and_extended_draws_batchable_robots():
    r = Randomization()
    assert r.imperfections() == [] and len(r.table()) == 7
    p, _, drawn = sample(3, r)
    assert set(drawn) == {"payload_mass_scale", "payload_com_height_scale", "ground_friction",
                          "torque_constant_scale", "current_loop_tau_scale", "imu_noise_scale", "imu_delay"}
    assert {k: getattr(p, k) for k in ADDED_FIELDS} == {k: getattr(D, k) for k in ADDED_FIELDS}
    x = Randomization.extended()
    robots = [sample(s, x)[0] for s in range(4)]
    for q, (_, _, dr) in zip(robots, [sample(s, x) for s in range(4)], strict=True):
        assert sample(0, x)[2]["payload_mass_scale"] == sample(0, r)[2]["payload_mass_scale"]  # same first draws
        assert 0.67 * D.slide_friction <= q.slide_friction <= 1.67 * D.slide_friction
        assert 0 <= q.centering_backlash <= 1e-3 and abs(q.slide_asymmetry) <= 0.3
        assert all(abs(o) <= 4e-4 for o in q.wheel_radius_offsets)
        assert all(abs(a - b) <= math.radians(1.0) + 1e-12 for a, b in zip(q.roller_angles, D.roller_angles,
                                                                           strict=True))
        assert "wheel_radius_offset4" in dr
    plant = Plant([D, *robots])  # one batch: every robot's model has the same sizes
    plant.step(2)
    with pytest.raises(ValueError):
        Randomization(centering_stiffness=(0.0, 1e5))


def test_v0_contact_settings_are_odd_v0s():
    """``solver="v0"`` builds ODD-v0's solver options (written out here from the builder before v1), so ODD-v0 keeps its
    trajectories; the default (v1) differs from them."""
    for contact, impratio, iters, ls in (("virtual", 1.5 * (D.roller_friction / D.ground_friction) ** 2, 20, 8),
                                         ("rollers", 10.0, 30, 10)):
        o = build_model(D, contact, solver="v0").opt
        assert o.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and o.solver == mujoco.mjtSolver.mjSOL_NEWTON
        assert o.impratio == pytest.approx(impratio, rel=1e-12) and o.iterations == iters and o.ls_iterations == ls
        assert o.tolerance == 1e-8 and o.noslip_iterations == 0 and o.noslip_tolerance == 1e-6
        assert o.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert build_model(D, solver="v0").opt.noslip_iterations == 0
    with pytest.raises(ValueError, match="unknown solver"):
        build_model(D, solver="v9")
