"""The one strict YAML reader of ODD Gym: every YAML file the project reads goes through :func:`load_file` (or
:func:`load_text`), so each of them refuses the same things with one line.

What it does differently from ``yaml.safe_load``:

* a **duplicate key** in a mapping is refused (PyYAML keeps the last one silently: a file that sets a value twice
  means one of them is a mistake);
* **floats in exponent notation without a dot** (``2e-5``, ``1E+3``, ``3e4``) are floats (YAML 1.1, and so PyYAML,
  reads them as strings; YAML 1.2 and every user read them as numbers);
* a file that is **not UTF-8 text** (a binary, a zip, an ONNX file given by mistake) is refused with one line naming
  the first bad byte, not a ``UnicodeDecodeError``;
* every YAML syntax error is one line with its line number.

Errors are :class:`YamlError` (an :class:`~odd_gym.errors.OddGymError` and a ``ValueError``); the config loader
(:func:`odd_gym.loader.read_mapping`) turns it into the config kind's :class:`~odd_gym.errors.ConfigError`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from odd_gym.errors import OddGymError

__all__ = ["YamlError", "StrictLoader", "load_text", "load_file"]


class YamlError(OddGymError, ValueError):
    """A YAML document that cannot be read: not text, not valid YAML, or a mapping with a duplicate key."""


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses duplicate keys and reads ``2e-5`` as a float."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # the base class raises its own error for an unhashable key
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first at line {seen[key] + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


# YAML 1.1's float pattern with the dot made optional in the exponent form (what YAML 1.2 accepts).
_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X)
# Replace the float resolver (keep the others): the first-character index PyYAML uses for implicit resolvers.
StrictLoader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
    for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def _one_line(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    where = f" at line {mark.line + 1}" if mark is not None else ""
    problem = getattr(exc, "problem", None) or (str(exc).splitlines() or ["invalid YAML"])[0]
    return f"not valid YAML{where}: {problem}"


def load_text(text: str, source: str = "YAML") -> Any:
    """The document in ``text`` (``source`` names it in the message of a :class:`YamlError`)."""
    try:
        return yaml.load(text, Loader=StrictLoader)  # noqa: S506 (StrictLoader is a SafeLoader)
    except yaml.YAMLError as exc:
        raise YamlError(f"{source}: {_one_line(exc)}") from None
    except RecursionError:
        raise YamlError(f"{source}: not valid YAML: nested too deeply") from None


def decode(data: bytes, source: str, expected: str = "a YAML file") -> str:
    """``data`` as UTF-8 text, or a one-line :class:`YamlError` naming the first byte that is not (and saying that
    ``expected`` was expected)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise YamlError(f"{source}: not a text file (byte 0x{data[exc.start]:02x} at offset {exc.start} is not "
                        f"UTF-8); expected {expected}") from None
    if "\x00" in text:
        raise YamlError(f"{source}: not a text file (a NUL byte at offset {text.index(chr(0))}); expected {expected}")
    return text.removeprefix("\ufeff")


def load_file(path: str | Path, what: str = "YAML file") -> Any:
    """The document in the file at ``path``; every problem (unreadable, not text, not YAML, duplicate key) is one
    :class:`YamlError` line starting with ``"{what} {path}: "``."""
    p = Path(path)
    source = f"{what} {p}"
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise YamlError(f"{source}: {exc.strerror or exc}") from None
    return load_text(decode(data, source), source)
