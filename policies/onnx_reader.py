"""Read the graph of an ONNX file without the ``onnx`` package: the nodes and the initializer tensors.

The robot install has onnxruntime but not ``onnx``; :class:`policies.learned.NumpyMlpPolicy` runs an exported
policy in numpy from what this module reads. An ONNX file is a protobuf ``ModelProto``
(https://github.com/onnx/onnx/blob/main/onnx/onnx.proto); this decodes the protobuf wire format and keeps only the
fields a feed-forward graph needs:

* ``ModelProto.graph`` (7) -> ``GraphProto.node`` (1), ``.initializer`` (5);
* ``NodeProto``: ``input`` (1), ``output`` (2), ``op_type`` (4), ``attribute`` (5), ``domain`` (7);
* ``AttributeProto``: ``name`` (1), ``f`` (2), ``i`` (3), ``ints`` (8), ``floats`` (7);
* ``TensorProto``: ``dims`` (1), ``data_type`` (2), ``float_data`` (4), ``int32_data`` (5), ``int64_data`` (7),
  ``name`` (8), ``raw_data`` (9), ``double_data`` (10), ``data_location`` (14).

Anything else it cannot represent (external tensor data, string tensors, sub-graphs in attributes, an op domain
other than the default) raises :class:`OnnxReadError` with one line. Pure Python + numpy.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym.errors import PolicyMismatchError


class OnnxReadError(PolicyMismatchError):
    """An ONNX file this reader cannot decode (malformed, or uses a feature it does not support)."""


#: TensorProto.DataType -> numpy dtype (the types an exported policy uses).
DTYPES = {1: np.float32, 6: np.int32, 7: np.int64, 11: np.float64}


@dataclass
class Node:
    """One graph node: ``op_type`` applied to ``inputs`` giving ``outputs``; ``attrs`` name -> int/float/list."""

    op_type: str
    inputs: list[str]
    outputs: list[str]
    attrs: dict[str, int | float | list] = field(default_factory=dict)


@dataclass
class Graph:
    nodes: list[Node]
    initializers: dict[str, np.ndarray]


# ---------------------------------------------------------------------------------------------
# The protobuf wire format
# ---------------------------------------------------------------------------------------------
def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf):
            raise OnnxReadError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise OnnxReadError("varint longer than 64 bits")


def _fields(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """Yield (field number, wire type, value) of one message: an int for varints (wire type 0), bytes otherwise
    (typed ``Any``: each caller knows its field's wire type)."""
    pos, n = 0, len(buf)
    while pos < n:
        key, pos = _varint(buf, pos)
        num, wt = key >> 3, key & 7
        v: int | bytes
        if wt == 0:
            v, pos = _varint(buf, pos)
        elif wt == 1:
            v, pos = buf[pos : pos + 8], pos + 8
        elif wt == 2:
            size, pos = _varint(buf, pos)
            v, pos = buf[pos : pos + size], pos + size
        elif wt == 5:
            v, pos = buf[pos : pos + 4], pos + 4
        else:
            raise OnnxReadError(f"unsupported protobuf wire type {wt} (field {num})")
        if pos > n:
            raise OnnxReadError(f"truncated field {num}")
        yield num, wt, v


def _signed(v: int) -> int:
    return v - (1 << 64) if v >= 1 << 63 else v


def _ints(wt: int, v: int | bytes) -> list[int]:
    """A repeated int64/int32 field entry, packed (wire type 2) or not."""
    if wt == 0:
        return [_signed(v)]  # type: ignore[arg-type]
    out, pos = [], 0
    while pos < len(v):  # type: ignore[arg-type]
        x, pos = _varint(v, pos)  # type: ignore[arg-type]
        out.append(_signed(x))
    return out


def _fixed(wt: int, v: bytes, fmt: str) -> list[float]:
    """A repeated float (``f``, wire type 5) or double (``d``, wire type 1) entry, packed or not."""
    size = struct.calcsize(fmt)
    if len(v) % size:
        raise OnnxReadError("packed floats of a wrong length")
    return list(struct.unpack(f"<{len(v) // size}{fmt}", v))


# ---------------------------------------------------------------------------------------------
# ONNX messages
# ---------------------------------------------------------------------------------------------
def _tensor(buf: bytes) -> tuple[str, np.ndarray]:
    dims: list[int] = []
    dtype, name, raw = 0, "", None
    data: dict[int, list] = {4: [], 5: [], 7: [], 10: []}
    for num, wt, v in _fields(buf):
        if num == 1:
            dims += _ints(wt, v)
        elif num == 2:
            dtype = int(v)
        elif num == 8:
            name = bytes(v).decode()
        elif num == 9:
            raw = bytes(v)
        elif num == 4:
            data[4] += _fixed(wt, v, "f")
        elif num in (5, 7):
            data[num] += _ints(wt, v)
        elif num == 10:
            data[10] += _fixed(wt, v, "d")
        elif num == 14 and v == 1:
            raise OnnxReadError(f"tensor {name or '?'} keeps its data in an external file (not supported)")
        elif num == 6:
            raise OnnxReadError(f"tensor {name or '?'} holds strings (not supported)")
    if dtype not in DTYPES:
        raise OnnxReadError(f"tensor {name!r} has ONNX data type {dtype}; supported: {sorted(DTYPES)}")
    np_dtype = np.dtype(DTYPES[dtype]).newbyteorder("<")
    if raw is not None:
        arr = np.frombuffer(raw, dtype=np_dtype)
    else:
        src = {1: 4, 6: 5, 7: 7, 11: 10}[dtype]
        arr = np.asarray(data[src], dtype=np_dtype)
    count = int(np.prod(dims)) if dims else 1
    if arr.size != count:
        raise OnnxReadError(f"tensor {name!r}: {arr.size} values for shape {dims}")
    return name, arr.astype(DTYPES[dtype]).reshape(dims)


def _attribute(buf: bytes) -> tuple[str, int | float | list]:
    name, value = "", None
    ints: list[int] = []
    floats: list[float] = []
    for num, wt, v in _fields(buf):
        if num == 1:
            name = bytes(v).decode()
        elif num == 2:
            value = struct.unpack("<f", v)[0]
        elif num == 3:
            value = _signed(int(v))
        elif num == 7:
            floats += _fixed(wt, v, "f")
        elif num == 8:
            ints += _ints(wt, v)
        elif num in (4, 5, 6, 9, 10, 11):
            raise OnnxReadError(f"attribute {name or '?'}: strings, tensors and graphs are not supported")
    if value is None:
        value = ints if ints else floats
    return name, value


def _node(buf: bytes) -> Node:
    node = Node("", [], [])
    for num, _wt, v in _fields(buf):
        if num == 1:
            node.inputs.append(bytes(v).decode())
        elif num == 2:
            node.outputs.append(bytes(v).decode())
        elif num == 4:
            node.op_type = bytes(v).decode()
        elif num == 5:
            k, a = _attribute(v)
            node.attrs[k] = a
        elif num == 7 and v not in (b"", b"ai.onnx"):
            raise OnnxReadError(f"node {node.op_type or '?'} is in op domain {bytes(v).decode()!r}")
    return node


def parse(blob: bytes) -> Graph:
    """The nodes (in file order, which ONNX requires to be topological) and initializers of a serialised model."""
    graph = None
    try:
        for num, wt, v in _fields(blob):
            if num == 7 and wt == 2:
                graph = v
        if graph is None:
            raise OnnxReadError("no graph in the model")
        nodes, inits = [], {}
        for num, wt, v in _fields(graph):
            if num == 1 and wt == 2:
                nodes.append(_node(v))
            elif num == 5 and wt == 2:
                name, arr = _tensor(v)
                inits[name] = arr
    except (struct.error, UnicodeDecodeError, IndexError, TypeError) as exc:
        raise OnnxReadError(f"malformed ONNX protobuf: {exc}") from exc
    return Graph(nodes=nodes, initializers=inits)


def read(path: str | Path) -> Graph:
    """:func:`parse` of the file at ``path``; errors name the file."""
    p = Path(path)
    try:
        return parse(p.read_bytes())
    except OnnxReadError as exc:
        raise OnnxReadError(f"{p}: {exc}") from exc
