"""odd_gym/loader.py: the one strict config loader -- unknown keys with a did-you-mean, every value checked against
its field's annotation, the dataclass's own range checks, and every failure one ConfigError line naming the file and
the key path, for every config kind of the project."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest

from deploy.calibration import Calibration
from odd_gym import config, loader
from odd_gym.config import EnvConfig
from odd_gym.errors import CalibrationError, ConfigError, InvalidParamsError, OddGymError
from odd_gym.params import RobotParams
from policies.pid import PidGains, load_gains
from train import config as train_config
from train.config import TrainConfigError

ROOT = Path(__file__).resolve().parent.parent


class Mode(enum.Enum):
    FAST = "fast"
    SLOW = "slow"


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    steps: int = 3

    def __post_init__(self) -> None:
        if not self.gain > 0:
            raise ValueError(f"gain must be > 0, got {self.gain}")


@dataclass(frozen=True)
class Outer:
    rate: float = 0.5
    enabled: bool = True
    name: str = "x"
    pair: tuple[float, float] = (0.0, 1.0)
    layers: tuple[int, ...] = (64, 64)
    limit: float | None = None
    kind: Literal["ppo", "sac"] = "ppo"
    mode: Mode = Mode.FAST
    inner: Inner = field(default_factory=Inner)
    notes: dict[str, float] = field(default_factory=dict)
    extra: Any = None


@dataclass(frozen=True)
class Needs:
    kp: float
    kd: float = 0.0


def _refusal(data: Any, cls: type = Outer, **kw: Any) -> str:
    with pytest.raises(ConfigError) as exc:
        loader.build(cls, data, **kw)
    msg = str(exc.value)
    assert "\n" not in msg, msg
    return msg


def test_a_mapping_becomes_the_dataclass_with_values_converted():
    cfg = loader.build(Outer, {"rate": 2, "pair": [1, 2], "layers": [8], "limit": 3, "kind": "sac", "mode": "slow",
                               "inner": {"steps": 4.0}, "notes": {"a": 1}, "extra": [1, "x"]})
    assert cfg == Outer(rate=2.0, pair=(1.0, 2.0), layers=(8,), limit=3.0, kind="sac", mode=Mode.SLOW,
                        inner=Inner(steps=4), notes={"a": 1.0}, extra=[1, "x"])
    assert isinstance(cfg.rate, float) and isinstance(cfg.inner.steps, int) and isinstance(cfg.pair, tuple)
    assert loader.build(Outer, {}) == Outer() and loader.build(Outer, {"inner": Inner(gain=2.0)}).inner.gain == 2.0
    assert loader.build(Outer, loader.to_plain(cfg)) == cfg  # to_plain writes what build reads back


@pytest.mark.parametrize("data, message", [
    ({"rat": 1}, "cfg.yaml: rat: unknown key; did you mean 'rate'?"),
    ({"inner": {"gian": 1}}, "cfg.yaml: inner.gian: unknown key; did you mean 'gain'?"),
    ({"zzz": 1}, "cfg.yaml: zzz: unknown key; known: enabled, extra, inner, kind, layers, limit, mode, name, notes, "),
    ({"rate": "fast"}, "cfg.yaml: rate: expected a number, got str 'fast'"),
    ({"rate": True}, "cfg.yaml: rate: expected a number, got bool True"),
    ({"rate": float("nan")}, "cfg.yaml: rate: expected a finite number, got float nan"),
    ({"rate": 10**400}, "cfg.yaml: rate: expected a finite number"),
    ({"rate": None}, "cfg.yaml: rate: expected a number, got null"),
    ({"inner": {"steps": 1.5}}, "cfg.yaml: inner.steps: expected an integer, got float 1.5"),
    ({"inner": {"steps": True}}, "cfg.yaml: inner.steps: expected an integer, got bool True"),
    ({"enabled": 1}, "cfg.yaml: enabled: expected true or false, got int 1"),
    ({"name": 3}, "cfg.yaml: name: expected a string, got int 3"),
    ({"pair": [1]}, "cfg.yaml: pair: expected 2 values, got 1"),
    ({"pair": [1, 2, 3]}, "cfg.yaml: pair: expected 2 values, got 3"),
    ({"pair": "1, 2"}, "cfg.yaml: pair: expected a list, got str '1, 2'"),
    ({"layers": [64, "x"]}, "cfg.yaml: layers[1]: expected an integer, got str 'x'"),
    ({"limit": "big"}, "cfg.yaml: limit: expected a number, got str 'big'"),
    ({"kind": "sacc"}, "cfg.yaml: kind: must be one of ['ppo', 'sac'], got 'sacc' (did you mean 'sac'?)"),
    ({"mode": "slwo"}, "cfg.yaml: mode: must be one of ['fast', 'slow'], got 'slwo' (did you mean 'slow'?)"),
    ({"inner": 3}, "cfg.yaml: inner: expected a mapping of keys to values, got int 3"),
    ({"inner": {"gain": -1}}, "cfg.yaml: inner: gain must be > 0, got -1.0"),
    ({"notes": {"a": "b"}}, "cfg.yaml: notes.a: expected a number, got str 'b'"),
    ([1, 2], "cfg.yaml: expected a mapping of keys to values, got list [1, 2]"),
    ({"name": ["x" * 200]}, "cfg.yaml: name: expected a string, got list ['xxxxx"),
])
def test_each_refusal_is_one_line_naming_the_file_and_the_key_path(data, message):
    msg = _refusal(data, source="cfg.yaml")
    assert msg.startswith(message), msg
    assert len(msg) < 200, msg  # a long value is cut


def test_optional_takes_null_or_its_type():
    assert loader.build(Outer, {"limit": None}).limit is None and loader.build(Outer, {"limit": 2}).limit == 2.0
    assert _refusal({"limit": [1]}) == "limit: expected a number, got list [1]"


def test_a_union_takes_the_first_alternative_that_fits():
    @dataclass(frozen=True)
    class U:
        coef: str | float = "auto"

    assert loader.build(U, {"coef": 0.1}).coef == 0.1 and loader.build(U, {"coef": "auto"}).coef == "auto"
    assert _refusal({"coef": True}, U) == "coef: expected a string or a number, got bool True"


def test_missing_keys_fields_without_a_default_and_required_ones():
    assert _refusal({}, Needs, source="gains.yaml") == "gains.yaml: missing key kp"
    assert _refusal({}, Needs, required=["kd"], missing_hint=" (see docs)") == "missing keys kp, kd (see docs)"
    assert loader.build(Needs, {"kp": 1}) == Needs(kp=1.0)


def test_a_caller_names_its_own_error_type_and_the_nested_path():
    with pytest.raises(InvalidParamsError, match=r"^robot: inner\.gain: expected a number"):
        loader.build(Outer, {"inner": {"gain": "x"}}, source="robot", error=InvalidParamsError)
    with pytest.raises(ConfigError, match=r"^env\.inner\.steps: expected an integer"):
        loader.build(Inner, {"steps": "x"}, where="env.inner")


def test_convert_checks_one_value_and_python_values_fit_too():
    assert loader.convert(np.float32(0.5), float) == 0.5 and loader.convert(np.int64(3), int) == 3
    assert loader.convert(np.array([1.0, 2.0]), tuple[float, float]) == (1.0, 2.0)
    with pytest.raises(ConfigError, match=r"^--set x: a\.b: expected a list, got int 3$"):
        loader.convert(3, tuple[int, ...], source="--set x", where="a.b")
    with pytest.raises(TypeError, match="no rule for the field type"):  # a field type the loader has no rule for
        loader.convert(1, set[int])


def test_field_type_follows_a_key_path_with_a_did_you_mean():
    assert loader.field_type(Outer, ["inner", "gain"]) is float
    with pytest.raises(ConfigError, match=r"^--set inner\.gian=1: inner\.gian: unknown key; did you mean 'gain'\?$"):
        loader.field_type(Outer, ["inner", "gian"], source="--set inner.gian=1")
    with pytest.raises(ConfigError, match="^rate is a value, not a section$"):
        loader.field_type(Outer, ["rate", "x"])


def test_read_mapping_refuses_files_in_one_line(tmp_path):
    f = tmp_path / "c.yaml"
    for text, message in [("", f"thing {f} is empty: say something"),
                          ("- 1\n", f"thing {f}: expected a mapping of keys to values, got list [1]"),
                          ("a: 1\na: 2\n", "duplicate key 'a'"), ("a: [1\n", "not valid YAML at line")]:
        f.write_text(text)
        with pytest.raises(ConfigError) as exc:
            loader.read_mapping(f, "thing", empty=": say something")
        assert message in str(exc.value) and "\n" not in str(exc.value)
    f.write_text("a: 2e-5\n")
    assert loader.read_mapping(f, "thing", empty="") == {"a": 2e-5}


@pytest.mark.parametrize("content, message", [
    (b'{"a": 1, "a": 2}', "duplicate key 'a'"), (b'{"a": ', "not valid JSON at line 1"), (b"  \n", "is empty"),
    (b"[1]", "expected a mapping"), (b"\x89PNG\x00", "not a text file (byte 0x89 at offset 0 is not UTF-8); "
                                                     "expected a JSON file"), (b"[" * 100_000, "not valid JSON"),
])
def test_read_mapping_reads_json_with_the_same_refusals(tmp_path, content, message):
    f = tmp_path / "c.json"
    f.write_bytes(content)
    with pytest.raises(ConfigError) as exc:
        loader.read_mapping(f, "calibration file", empty=": recalibrate", syntax="json")
    assert str(exc.value).startswith(f"calibration file {f}") and message in str(exc.value), str(exc.value)
    f.write_text('{"a": [1, 2.5e-3]}')
    assert loader.read_mapping(f, "calibration file", empty="", syntax="json") == {"a": [1, 0.0025]}


def test_a_calibration_file_reads_with_the_loader(tmp_path):
    """deploy/calibration.py's ``Calibration.load`` reads with the loader: its refusals, one CalibrationError line
    naming the file (docs/parameters.md)."""
    cal = Calibration(tilt_offset=(0.01, -0.02), esc_signs=(1, -1, 1, -1), encoder_offsets=(1, 2, 3, 4))
    f = tmp_path / "c.json"
    cal.save(f)
    assert Calibration.load(f) == cal
    raw = json.loads(f.read_text())
    for change, message in [({"esc_signs": [1, 1.5, 1, 1]}, "esc_signs[1]: expected an integer, got float 1.5"),
                            ({"esc_signs": [1, 2, 1, 1]}, "esc_signs must be four values, each +1 or -1"),
                            ({"gyro_bias": [0, True, 0]}, "gyro_bias[1]: expected a number, got bool True"),
                            ({"extr": 1}, "extr: unknown key; known:"),
                            ({"version": "odd-calib-v0"}, "calibration version 'odd-calib-v0', expected"),
                            ({"encoder_offsets": [0, 0, 0, 9000]}, "implausible: encoder_offsets")]:
        f.write_text(json.dumps({**raw, **change}))
        with pytest.raises(CalibrationError) as exc:
            Calibration.load(f)
        msg = str(exc.value)
        assert msg.startswith(f"calibration file {f}") and message in msg and "\n" not in msg, msg
    f.write_text(json.dumps({k: v for k, v in raw.items() if k != "draw_wire_offset"}))
    with pytest.raises(CalibrationError, match="missing key draw_wire_offset .recalibrate: python -m deploy"):
        Calibration.load(f)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def test_one_error_type_across_every_config_kind(tmp_path):
    """Every config kind refuses with a ConfigError (its own subclass where it has one, so the old ``except``
    clauses still catch), one line naming the file and the key."""
    cases = [
        (lambda: EnvConfig.from_yaml(_write(tmp_path, "env.yaml", "commands:\n  xdot_max: fast\n")),
         ConfigError, "env config file", "commands.xdot_max: expected a number, got str 'fast'"),
        (lambda: RobotParams.from_yaml(_write(tmp_path, "robot.yaml", "base: default\nwheel_radus: 0.08\n")),
         InvalidParamsError, "robot parameters file", "wheel_radus: unknown key; did you mean 'wheel_radius'?"),
        (lambda: train_config.load(_write(tmp_path, "x.yaml", "total_timesteps: 10\nppo:\n  learning_rate: fast\n")),
         train_config.TrainConfigError, "training config", "ppo.learning_rate: expected a number, got str 'fast'"),
        (lambda: train_config.load(ROOT / "train/configs/ppo.yaml", ["ppo.n_steps=true"]),
         train_config.TrainConfigError, "--set ppo.n_steps=true", "ppo.n_steps: expected an integer, got bool True"),
        (lambda: load_gains(_write(tmp_path, "gains.yaml", "balance: {kp: 1}\nsteering: {}\ndistance: {}\n")),
         ConfigError, "PID gains file", "balance: missing keys kd, kp_v, ki_v, pos_limit, out_limit, i_limit"),
        (lambda: Calibration.load(_write(tmp_path, "c.json", '{"version": "odd-calib-v1", "tilt_offset": [0, 0]}')),
         CalibrationError, "calibration file", "missing keys gyro_bias, draw_wire_offset, encoder_offsets, esc_signs"),
    ]
    for call, error, source, message in cases:
        with pytest.raises(ConfigError) as exc:
            call()
        msg = str(exc.value)
        assert isinstance(exc.value, error) and isinstance(exc.value, (OddGymError, ValueError)), msg
        assert msg.startswith(source) and message in msg and "\n" not in msg, msg


def test_the_old_error_types_are_the_config_error():
    assert config.ConfigError is ConfigError
    assert issubclass(InvalidParamsError, ConfigError) and issubclass(TrainConfigError, ConfigError)
    assert issubclass(CalibrationError, ConfigError)
    assert issubclass(ConfigError, ValueError) and issubclass(ConfigError, OddGymError)


def test_the_shipped_pid_gains_and_their_search_record(tmp_path):
    g = load_gains()
    assert isinstance(g, PidGains) and g != PidGains()
    data = json.loads(json.dumps(loader.to_plain(g)))
    assert loader.build(PidGains, data) == g
    with pytest.raises(ConfigError, match=r"gains\.yaml: balence: unknown key; did you mean 'balance'\?"):
        load_gains(_write(tmp_path, "gains.yaml", "balence: {}\n"))
    with pytest.raises(ConfigError, match=r"gains\.yaml: missing keys steering, distance"):
        load_gains(_write(tmp_path, "gains.yaml", "searched: {method: x}\nbalance: " + json.dumps(data["balance"])))
