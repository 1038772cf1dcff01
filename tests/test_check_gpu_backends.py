"""tools/check_gpu_backends.py: its harness, checked with CPU MuJoCo standing in for a GPU backend (MJX and MuJoCo
Warp are not project dependencies; docs/model.md has their figures)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from odd_gym.model import build_model
from odd_gym.params import RobotParams

_PATH = Path(__file__).resolve().parents[1] / "tools" / "check_gpu_backends.py"
_spec = importlib.util.spec_from_file_location("check_gpu_backends", _PATH)
cgb = importlib.util.module_from_spec(_spec)
sys.modules["check_gpu_backends"] = cgb  # dataclasses resolve their module by name
_spec.loader.exec_module(cgb)


@pytest.fixture(scope="module")
def virtual() -> mujoco.MjModel:
    return build_model(RobotParams.default(), contact="virtual")


class _Perturbed(cgb.CpuBackend):
    """CPU MuJoCo with the platform 1 mm higher at the start: a backend that is measurably wrong."""

    name = "perturbed"

    def start(self, m, d, nworld=1):
        d.qpos[cgb.Layout.of(m).root_q + 2] += 1e-3
        mujoco.mj_forward(m, d)
        super().start(m, d, nworld)


def test_layout_finds_the_plant_quantities(virtual):
    lay = cgb.Layout.of(virtual)
    assert lay.root_q == 0
    assert len(lay.slides_q) == 6 and len(lay.wheels_q) == 4
    assert lay.gyro.stop - lay.gyro.start == 3 and lay.accel.stop - lay.accel.start == 3
    names = {virtual.sensor(i).name for i in range(virtual.nsensor) if virtual.sensor_adr[i] in set(lay.touch)}
    assert names == {"touch_platform_plate", "touch_payload_box", "touch_left_group_frame", "touch_right_group_frame"}


def test_identical_backend_shows_no_difference_and_the_same_touch(virtual):
    rows = cgb.check_model("v", virtual, [("cpu-again", cgb.CpuBackend, "")], timing_steps=5, nworld=1)
    assert [r["scenario"] for r in rows] == [s.name for s in cgb.SCENARIOS]
    for r in rows:
        for col in ("root m", "att rad", "slides m", "wheels rad", "gyro", "accel"):
            assert float(r[col]) == 0.0, (r["scenario"], col)
        a, b = r["tilt deg"].split("/")
        assert a == b
        ta, tb = r["touch s"].split("/")
        assert ta == tb
    floor = next(r for r in rows if r["scenario"] == "floor")
    t_touch = float(floor["touch s"].split("/")[0])
    assert 0.1 < t_touch < cgb.FLOOR_MAX  # the robot released at 0.2 rad does reach the floor
    assert int(floor["steps"]) == round((t_touch + cgb.FLOOR_EXTRA) / virtual.opt.timestep)
    assert float(floor["tilt deg"].split("/")[0]) > 60.0
    assert "ms/step" in rows[0] and "cpu ms/step" in rows[0]


def test_a_wrong_backend_is_reported(virtual):
    rows = cgb.check_model("v", virtual, [("perturbed", _Perturbed, "")], timing_steps=5, nworld=1)
    stand = rows[0]
    assert float(stand["root m"]) >= 0.9e-3


def test_a_refusing_backend_is_reported_verbatim(virtual):
    class Refuses(cgb.CpuBackend):
        def load(self, m):
            raise NotImplementedError("mjGEOM_CAPSULE is unsupported.")

    rows = cgb.check_model("v", virtual, [("refuses", Refuses, ""), ("absent", None, "not installed")],
                           timing_steps=5, nworld=1)
    assert rows[0]["result"] == "put_model refused: NotImplementedError: mjGEOM_CAPSULE is unsupported."
    assert rows[1]["result"] == "not installed"


def test_features_name_what_a_backend_must_support(virtual):
    text = "\n".join(cgb.features(virtual))
    for word in ("free", "slide", "hinge", "frictionloss on 2", "capsule x4", "box x4", "joint x5", "contact x4",
                 "framequat", "accelerometer", "mjCONE_PYRAMIDAL", "mjSOL_NEWTON", "mjINT_EULER"):
        assert word in text, word


def test_initial_state_pitches_and_sinks(virtual):
    d = cgb.initial_state(virtual, 0.2, 1e-4)
    lay = cgb.Layout.of(virtual)
    assert d.qpos[2] == pytest.approx(virtual.qpos0[2] - 1e-4, abs=1e-15)
    assert cgb.tilt_deg(d.qpos, lay) == pytest.approx(np.degrees(0.2), abs=1e-9)


def test_table_puts_extra_columns_before_the_result(capsys):
    cgb.print_table([{"model": "a", "result": "x", "ms/step x16": "1"}, {"model": "b"}])
    header = capsys.readouterr().out.splitlines()[0]
    assert header == "| model | ms/step x16 | result |"


def test_attitude_difference_is_the_rotation_angle():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    assert np.all(cgb.attitude_difference(q, q) == 0.0)
    angle = np.array([1e-9, 1e-4, 0.3, 2.0, 3.0])
    axis = rng.normal(size=(5, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    rot = np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], axis=1)
    qb = np.zeros_like(q)
    for i in range(5):
        mujoco.mju_mulQuat(qb[i], q[i], rot[i])
    np.testing.assert_allclose(cgb.attitude_difference(q, qb), angle, rtol=1e-6)
    np.testing.assert_allclose(cgb.attitude_difference(q, -qb), angle, rtol=1e-6)  # q and -q: one rotation
