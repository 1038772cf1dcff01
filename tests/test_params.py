"""RobotParams: defaults load, every field is documented with a unit, bad robots are refused."""

from __future__ import annotations

import dataclasses
import inspect
import math
import re

import numpy as np
import pytest
import yaml

from odd_gym import RobotParams, actuators, params
from odd_gym.errors import InvalidParamsError
from odd_gym.params import DEFAULT_PARAMS_PATH


def test_default_yaml_is_exactly_the_dataclass_defaults():
    p = RobotParams.default()
    q = RobotParams()
    for f in dataclasses.fields(RobotParams):
        assert getattr(p, f.name) == getattr(q, f.name), f.name  # exact: one robot, one digest
    assert p == q and p.digest() == q.digest()
    assert q.gear_ratio == pytest.approx(3591.0 / 187.0, rel=1e-10)


def test_yaml_names_every_field():
    data = yaml.safe_load(DEFAULT_PARAMS_PATH.read_text())
    names = {f.name for f in dataclasses.fields(RobotParams)} - {"roller_angles"}
    assert names | {"roller_angles_deg"} == set(data)


def test_every_field_has_a_docstring_with_a_unit():
    src = inspect.getsource(RobotParams)
    for f in dataclasses.fields(RobotParams):
        m = re.search(rf"\n    {f.name}: (?:(?!\n    \w+:).)*?\n    \"\"\"([^\"]+)", src, re.DOTALL)
        assert m, f"{f.name} has no docstring"
        assert ":" in m.group(1)[:30], f"{f.name}: docstring must start with its unit, e.g. 'm: ...'"


def test_derived_quantities():
    p = RobotParams.default()
    assert p.total_mass == pytest.approx(4 * p.wheel_mass + 2 * p.group_mass + p.platform_mass + p.payload_mass)
    assert p.wheel_armature == pytest.approx(p.gear_ratio**2 * p.rotor_inertia)
    # 24.48 rpm/V at 24 V: 587.5 rpm = 61.5 rad/s ideal no-load speed at the output.
    assert p.no_load_wheel_speed == pytest.approx(24.0 * 24.48 * 2 * math.pi / 60)
    assert p.max_wheel_torque == pytest.approx(6.0)


def test_digest_is_stable_and_sensitive():
    p = RobotParams.default()
    assert p.digest() == RobotParams.default().digest()
    assert p.digest() != p.replace(payload_mass=p.payload_mass + 0.1).digest()
    # a change in the 10th significant digit is another robot
    assert p.digest() != p.replace(gear_ratio=p.gear_ratio * (1 + 1e-9)).digest()


def test_digest_ignores_float_formatting():
    p = RobotParams.default()
    # the same numbers typed differently: ints for floats, a float sum's last bit, -0.0
    assert p.replace(max_current=20, supply_voltage=24).digest() == p.digest()
    assert p.replace(wheel_spacing=0.095 * (1 + 2e-16)).digest() == p.digest()
    assert p.replace(gear_ratio=p.gear_ratio * (1 + 1e-14)).digest() == p.digest()
    assert p.replace(ground_friction=0.1 + 0.8).digest() == p.replace(ground_friction=0.9).digest()
    assert p.replace(slide_damping=-0.0).digest() == p.replace(slide_damping=0.0).digest()


def test_digest_value_is_pinned():
    # Changing the digest's definition orphans every exported policy and calibration file: update the shipped
    # policies/shipped/learned.json and the CHANGELOG when this changes on purpose.
    assert RobotParams.default().digest() == "d9c6f05eef7e29e2"
    # odd-gym 0.1.0's digest of the default robot stays recognised
    assert RobotParams.default().legacy_digest() == "1e41ba5ee318a7c4"


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"wheel_spacing": 0.19}, "overlap"),
        ({"wheel_mass": 0.0}, "wheel_mass must be > 0"),
        ({"payload_mass": -1.0}, "payload_mass"),
        ({"d_min": 0.6}, "d_min"),
        ({"d_init": 0.1}, "d_init"),
        ({"wheel_radius": float("nan")}, "finite"),
        ({"roller_angles": (0.7, 0.7, -0.7, -0.7)}, "singular"),
        ({"roller_angles": (0.7, 0.0, -0.7, 0.7)}, "0 < |alpha| < pi/2"),
        ({"ground_friction": 0.01}, "roller_friction"),
        ({"payload_inertia": (0.1, 0.02, 0.02)}, "triangle inequality"),
        ({"suspension_stiffness": 500.0}, "bump stops"),
    ],
)
def test_invalid_robots_are_refused(changes, message):
    with pytest.raises(InvalidParamsError, match=re.escape(message)):
        RobotParams.default().replace(**changes)


def test_pattern_singular_inside_the_range_is_refused():
    # tan pattern (1, -1, 1, 1): sigma_1 = (T1-T2)(T3-T4) d + (T1 T4 - T2 T3) w = 0*d + 2w != 0 -> fine;
    # (1, -1, 1, 0.5): sigma_1 = 2*0.5*d + (0.5 + 1) w = d + 1.5 w > 0 -> fine;
    # (1, -1, 1, 3): sigma_1 = 2*(-2) d + (3 + 1) w = -4d + 4w: zero at d = w, below d_min -> fine;
    # (1, 2, 1, 3): (−1)(−2) d + (3 − 2) w = 2d + w -> fine; (1, 2, 3, 1): (−1)(2) d + (1 − 6) w = −2d − 5w -> fine;
    # (2, 1, 1, 2): (1)(−1) d + (4 − 1) w = −d + 3w: zero at d = 3w = 0.285 m, inside [0.20, 0.50] -> refused.
    t = (2.0, 1.0, 1.0, 2.0)
    with pytest.raises(InvalidParamsError, match="singular"):
        RobotParams.default().replace(roller_angles=tuple(math.atan(x) for x in t))
    p = RobotParams.default().replace(roller_angles=tuple(math.atan(x) for x in (1.0, -1.0, 1.0, 3.0)))
    assert np.all(np.sign(p.drive_determinant([p.d_min, p.d_max])) == -1)


def test_unknown_yaml_key_is_refused(tmp_path):
    data = yaml.safe_load(DEFAULT_PARAMS_PATH.read_text())
    data["wheel_radus"] = 0.08
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(InvalidParamsError, match="wheel_radus"):
        RobotParams.from_yaml(f)


def test_yaml_round_trip(tmp_path):
    p = RobotParams.default().replace(payload_mass=2.0)
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(p.to_dict()))
    assert RobotParams.from_yaml(f) == p


def _write(tmp_path, text: str):
    f = tmp_path / "robot.yaml"
    f.write_text(text)
    return f


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg, msg
    return msg


def test_empty_yaml_is_refused(tmp_path):
    for text in ("", "# only a comment\n", "null\n"):
        with pytest.raises(InvalidParamsError, match="empty") as exc:
            RobotParams.from_yaml(_write(tmp_path, text))
        _one_line(exc)


def test_missing_keys_are_refused_without_a_base(tmp_path):
    with pytest.raises(InvalidParamsError, match="missing keys.*gear_ratio") as exc:
        RobotParams.from_yaml(_write(tmp_path, "wheel_radius: 0.08\n"))
    assert "base: default" in _one_line(exc)


def test_base_default_takes_the_rest_from_the_shipped_robot(tmp_path):
    p = RobotParams.from_yaml(_write(tmp_path, "base: default\nwheel_radius: 0.08\n"))
    assert p == RobotParams.default().replace(wheel_radius=0.08)
    assert RobotParams.from_yaml(_write(tmp_path, "base: default\n")) == RobotParams.default()
    with pytest.raises(InvalidParamsError, match="base must be 'default'") as exc:
        RobotParams.from_yaml(_write(tmp_path, "base: other.yaml\n"))
    _one_line(exc)


@pytest.mark.parametrize("text, key", [
    ("wheel_radius: true", "wheel_radius"),
    ("wheel_radius: 'big'", "wheel_radius"),
    ("payload_inertia: [0.045, true, 0.03]", "payload_inertia"),
    ("payload_inertia: 0.04", "payload_inertia"),
    ("roller_angles_deg: [45, -45, 45]", "roller_angles_deg"),
    ("max_current: 200", "max_current"),
    ("max_current: 20.5", "max_current"),
    ("d_min: .nan", "d_min"),
])
def test_bad_values_are_refused_with_one_line_naming_the_key(tmp_path, text, key):
    with pytest.raises(InvalidParamsError) as exc:
        RobotParams.from_yaml(_write(tmp_path, f"base: default\n{text}\n"))
    assert key in _one_line(exc)


def test_max_current_at_the_c620_limit_is_accepted():
    assert RobotParams().replace(max_current=20.0).max_current == 20.0
    with pytest.raises(InvalidParamsError, match="C620"):
        RobotParams(max_current=20.001)


def test_c620_limit_is_the_one_the_actuators_use():
    assert params.C620_MAX_CURRENT_A == actuators.C620_MAX_CURRENT_A == 20.0


def test_boolean_and_string_fields_are_refused_in_python_too():
    with pytest.raises(InvalidParamsError, match="wheel_radius: expected a number, got bool True"):
        RobotParams(wheel_radius=True)
    with pytest.raises(InvalidParamsError, match="roller_angles"):
        RobotParams(roller_angles="0.7")
    assert RobotParams(max_current=20).max_current == 20.0 and isinstance(RobotParams(max_current=20).max_current,
                                                                           float)


def test_unreadable_files_give_one_line(tmp_path):
    with pytest.raises(InvalidParamsError, match="nosuch.yaml") as exc:
        RobotParams.from_yaml(tmp_path / "nosuch.yaml")
    _one_line(exc)
    with pytest.raises(InvalidParamsError, match="not valid YAML at line 3") as exc:
        RobotParams.from_yaml(_write(tmp_path, "base: default\nwheel_radius: [0.08\n"))
    _one_line(exc)
    with pytest.raises(InvalidParamsError, match="mapping") as exc:
        RobotParams.from_yaml(_write(tmp_path, "- 1\n- 2\n"))
    _one_line(exc)
