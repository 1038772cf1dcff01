"""The one strict config loader of ODD Gym: a mapping (a YAML or JSON document) -> a (nested, frozen) dataclass.

Every configuration the project reads is a dataclass -- the env config (:class:`odd_gym.config.EnvConfig`), the
robot parameters (:class:`odd_gym.params.RobotParams`), the PID gains (:class:`policies.pid.PidGains`), the training
config (:class:`train.config.TrainConfig`, with the action map :class:`policies.action_map.ActionMapSpec` as its
``env.action`` section) -- and every one is read by :func:`build`, from a mapping that :func:`read_mapping` reads
from a file (YAML through the strict reader :mod:`odd_gym.yamlio`; JSON, e.g. a sensor calibration, with the same
refusals):

* a key that is not a field is refused, with the nearest field's name (``did you mean 'gamma'?``) or the known ones;
* a field without a default, and one a caller names in ``required``, must be given;
* each value is checked against its field's annotation, and converted:

  - ``float``: a finite number; an int is taken (as a float), a bool, a string, NaN or inf is not;
  - ``int``: an integer, or an integral float (``1000.0``); ``1.5`` and bools are not;
  - ``bool``: ``true`` / ``false`` only; ``str``: a string only;
  - ``tuple[float, float]``: a list of exactly two; ``tuple[int, ...]``, ``list[str]``: a list of any length;
  - ``X | None`` (``Optional``): null or an X; ``A | B``: the first that takes the value;
  - ``Literal["a", "b"]`` and an :class:`enum.Enum`: one of its values, with a did-you-mean;
  - a nested dataclass: a mapping, read the same way (or an instance, taken as it is);
  - ``dict`` / ``dict[K, V]``: a mapping (its items checked); ``Any``: anything;

* ranges and relations between fields stay the dataclass's own ``__post_init__`` (it raises a ``ValueError``, often
  a :class:`~odd_gym.errors.ConfigError` of its own); what it raises becomes the same one line.

Every failure is one :class:`~odd_gym.errors.ConfigError` -- or the subclass the caller names (``error=``:
:class:`~odd_gym.errors.InvalidParamsError`, :class:`train.config.TrainConfigError`, ...), so a caller that catches
the old type still does -- whose message is one line: the source (usually ``"<what> <file>"``), the key path, the
problem::

    training config train/configs/x.yaml: ppo.learning_rate: expected a number, got str 'fast'

Plain: the standard library and :mod:`odd_gym.yamlio` (PyYAML) only, so the robot side (``deploy/``) may import it.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import math
import numbers
import types
import typing
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

from odd_gym.errors import ConfigError
from odd_gym.yamlio import YamlError, decode, load_file

__all__ = ["build", "check_fields", "convert", "field_type", "read_mapping", "suggest", "to_plain"]

T = TypeVar("T")

#: Characters of a value's ``repr`` a message shows (a long list or string is cut: the message stays one line).
REPR_MAX = 60


class _Refusal(Exception):
    """Internal: a problem at a key path, raised inside the recursion and turned into the caller's error once."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.message = message


def _line(*parts: str) -> str:
    return ": ".join(p for p in parts if p)


def _raise(error: type[ConfigError], source: str, refusal: _Refusal) -> typing.NoReturn:
    raise error(_line(source, refusal.where, refusal.message)) from None


def build(cls: type[T], data: Any, *, source: str = "", where: str = "", required: Collection[str] = (),
          missing_hint: str = "", error: type[ConfigError] = ConfigError) -> T:
    """An instance of the dataclass ``cls`` from the mapping ``data``, every key and value checked (module docstring).

    ``source`` starts every message (e.g. ``"env config file env.yaml"``), ``where`` is the key path of ``data``
    itself (``"env.config"``); ``required`` names fields that must be given although they have a default (at this
    level), ``missing_hint`` is appended to the message that lists the missing ones. Raises ``error`` (one line)."""
    try:
        return _build(cls, data, where, required, missing_hint)
    except _Refusal as refusal:
        _raise(error, source, refusal)


def convert(value: Any, tp: Any, *, source: str = "", where: str = "", error: type[ConfigError] = ConfigError) -> Any:
    """``value`` checked against the annotation ``tp`` and converted (an int to a float, a list to a tuple, a
    mapping to a dataclass); ``error`` (one line: ``source``, ``where``, the problem) if it does not fit."""
    try:
        return _convert(value, tp, where)
    except _Refusal as refusal:
        _raise(error, source, refusal)


def check_fields(obj: Any, *, source: str = "", error: type[ConfigError] = ConfigError) -> None:
    """Every field of the (frozen) dataclass instance ``obj`` checked against its annotation and stored converted, as
    :func:`build` checks a mapping: a config made in Python (``EnvConfig(policy_dt=None)``) is refused in one line as
    the same value in a file is (a ``__post_init__`` calls it before its range checks)."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        try:
            value = _convert(getattr(obj, f.name), hints[f.name], f.name)
        except _Refusal as refusal:
            _raise(error, source, refusal)
        object.__setattr__(obj, f.name, value)


def read_mapping(path: str | Path, what: str, *, empty: str, error: type[ConfigError] = ConfigError,
                 syntax: Literal["yaml", "json"] = "yaml") -> dict[str, Any]:
    """The mapping at the top of the YAML (or, ``syntax="json"``, JSON) file ``path``: unreadable, not text, not
    valid, a duplicate key refused (:func:`odd_gym.yamlio.load_file`; JSON alike). Every message starts with
    ``"{what} {path}"``; an empty file (or only comments) is refused with ``"{what} {path} is empty" + empty``, a
    document that is not a mapping with its type."""
    try:
        data = load_file(path, what) if syntax == "yaml" else _load_json(Path(path), f"{what} {path}")
    except YamlError as exc:
        raise error(str(exc)) from None
    if data is None:
        raise error(f"{what} {path} is empty{empty}")
    if not isinstance(data, dict):
        raise error(f"{what} {path}: expected a mapping of keys to values, got {_got(data)}")
    return data


def field_type(cls: type, path: Sequence[str], *, source: str = "", error: type[ConfigError] = ConfigError) -> Any:
    """The annotation of the field at the key path ``path`` (``["sac", "gamma"]``) below the dataclass ``cls``: a
    typo is refused with a did-you-mean before anything is built, a path through a value with ``"... is a value,
    not a section"``."""
    tp: Any = cls
    where = ""
    for key in path:
        section = _section(tp)
        if section is None:
            _raise(error, source, _Refusal("", f"{where} is a value, not a section"))
        names = _names(section)
        if key not in names:
            _raise(error, source, _Refusal(_join(where, key), f"unknown key; {suggest(key, names)}"))
        tp = _hints(section)[key]
        where = _join(where, key)
    return tp


def suggest(key: str, names: Collection[str]) -> str:
    """``"did you mean 'x'?"`` for the name in ``names`` nearest to ``key``, or ``"known: a, b, c"`` if none is near."""
    near = difflib.get_close_matches(key, [str(n) for n in names], n=1, cutoff=0.6)
    return f"did you mean {near[0]!r}?" if near else f"known: {', '.join(sorted(map(str, names)))}"


def to_plain(obj: Any) -> Any:
    """Plain YAML/JSON data of a config: dataclasses as dicts (every field), tuples as lists, enums as their values;
    :func:`build` reads it back to an equal config."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj


# ---------------------------------------------------------------------------------------------
# JSON files (YAML ones: odd_gym.yamlio)
# ---------------------------------------------------------------------------------------------
def _load_json(path: Path, source: str) -> Any:
    """The JSON document in ``path`` (None if the file is blank), refused as :func:`odd_gym.yamlio.load_file`
    refuses a YAML file: one :class:`~odd_gym.yamlio.YamlError` line (unreadable, not text, not JSON, a duplicate
    key)."""
    try:
        text = decode(path.read_bytes(), source, "a JSON file")
    except OSError as exc:
        raise YamlError(f"{source}: {exc.strerror or exc}") from None
    if not text.strip():
        return None
    try:
        return json.loads(text, object_pairs_hook=_unique)
    except json.JSONDecodeError as exc:
        raise YamlError(f"{source}: not valid JSON at line {exc.lineno}: {exc.msg}") from None
    except ValueError as exc:  # _unique's
        raise YamlError(f"{source}: {exc}") from None
    except RecursionError:
        raise YamlError(f"{source}: not valid JSON: nested too deeply") from None


def _unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict, a duplicate key refused (as the YAML reader refuses one)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


# ---------------------------------------------------------------------------------------------
# The recursion (raises _Refusal; the public functions turn it into the caller's error)
# ---------------------------------------------------------------------------------------------
_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of ``cls`` (``from __future__ import annotations`` makes them strings), cached."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.init]


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _repr(value: Any) -> str:
    """``repr(value)``, cut to :data:`REPR_MAX` characters."""
    text = repr(value)
    return text if len(text) <= REPR_MAX else text[:REPR_MAX - 3] + "..."


def _got(value: Any) -> str:
    """``value`` for a message: its type and (cut) repr; ``null`` for None, as the YAML file wrote it."""
    return "null" if value is None else f"{type(value).__name__} {_repr(value)}"


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) is typing.Union or isinstance(tp, types.UnionType)


def _section(tp: Any) -> type | None:
    """The dataclass a key path may go into at ``tp`` (``X | None``: X), or None for a value."""
    if _is_union(tp):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = inner[0] if len(inner) == 1 else None
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _build(cls: type[T], data: Any, where: str, required: Collection[str] = (), missing_hint: str = "") -> T:
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise _Refusal(where, f"expected a mapping of keys to values, got {_got(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    for key in data:
        if key not in fields:
            raise _Refusal(_join(where, str(key)), f"unknown key; {suggest(str(key), fields)}")
    missing = [name for name, f in fields.items() if name not in data and (
        name in required or (f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING))]
    if missing:
        raise _Refusal(where, f"missing {'key' if len(missing) == 1 else 'keys'} {', '.join(missing)}{missing_hint}")
    hints = _hints(cls)
    kw = {key: _convert(value, hints[key], _join(where, key)) for key, value in data.items()}
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:  # the dataclass's own checks (__post_init__): ranges, relations
        raise _Refusal(where, str(exc)) from None


def _describe(tp: Any) -> str:
    """``tp`` in words, for "expected ..." (a union: its alternatives)."""
    if _is_union(tp):
        return " or ".join(_describe(a) for a in typing.get_args(tp))
    origin = typing.get_origin(tp) or tp
    words = {type(None): "null", bool: "true or false", int: "an integer", float: "a number", str: "a string",
             tuple: "a list", list: "a list", dict: "a mapping"}
    if origin in words:
        return words[origin]
    if origin is Literal:
        return f"one of {list(typing.get_args(tp))}"
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    if tp is float:
        return _number(value, where)
    if tp is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise _Refusal(where, f"expected an integer, got {_got(value)}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise _Refusal(where, f"expected true or false, got {_got(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise _Refusal(where, f"expected a string, got {_got(value)}")
        return value
    if tp is Any:
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build(tp, value, where)
    if _is_union(tp):
        return _convert_union(value, tp, where)
    origin = typing.get_origin(tp)
    if origin is Literal:
        return _choice(value, list(typing.get_args(tp)), where)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return value if isinstance(value, tp) else tp(_choice(value, [m.value for m in tp], where))
    if origin in (tuple, list):
        return _convert_sequence(value, tp, origin, where)
    if tp is dict or origin is dict:
        if not isinstance(value, Mapping):
            raise _Refusal(where, f"expected a mapping, got {_got(value)}")
        kt, vt = typing.get_args(tp) or (Any, Any)
        return {_convert(k, kt, where): _convert(v, vt, _join(where, str(k))) for k, v in value.items()}
    raise TypeError(f"{where}: odd_gym.loader has no rule for the field type {tp!r}")  # a new kind needs a case here


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _Refusal(where, f"expected a number, got {_got(value)}")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise _Refusal(where, f"expected a finite number, got {_got(value)}")
    return out


def _convert_union(value: Any, tp: Any, where: str) -> Any:
    args = typing.get_args(tp)
    if value is None:
        if type(None) in args:
            return None
        raise _Refusal(where, f"must not be null (expected {_describe(tp)})")
    alternatives = [a for a in args if a is not type(None)]
    refusals = []
    for a in alternatives:
        try:
            return _convert(value, a, where)
        except _Refusal as refusal:
            refusals.append(refusal)
    if len(refusals) == 1:  # X | None: X's own message (it may point inside the value)
        raise refusals[0]
    raise _Refusal(where, f"expected {_describe(tp)}, got {_got(value)}")


def _convert_sequence(value: Any, tp: Any, origin: type, where: str) -> Any:
    array = getattr(value, "ndim", None) == 1  # a 1-D numpy array, from Python code
    if isinstance(value, (str, bytes, Mapping)) or not (isinstance(value, Sequence) or array):
        raise _Refusal(where, f"expected a list, got {_got(value)}")
    args = typing.get_args(tp)
    if origin is list or not args or (len(args) == 2 and args[1] is Ellipsis):
        item = args[0] if args else Any
        items = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    else:
        if len(value) != len(args):
            raise _Refusal(where, f"expected {len(args)} values, got {len(value)}")
        items = [_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))]
    return tuple(items) if origin is tuple else items


def _choice(value: Any, allowed: list[Any], where: str) -> Any:
    """``value`` if it is one of ``allowed`` (of the same type: ``true`` is not ``1``), with a did-you-mean if not."""
    for a in allowed:
        if type(value) is type(a) and value == a:
            return a
    near = difflib.get_close_matches(str(value), [str(a) for a in allowed], n=1, cutoff=0.6)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise _Refusal(where, f"must be one of {allowed}, got {_repr(value)}{hint}")
