"""The ONNX reader of the numpy fallback: the same tensors and nodes as the ``onnx`` package reads, and the numpy
runner working where neither ``onnx`` nor onnxruntime can be imported (the robot install has no ``onnx``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams
from policies import learned, onnx_reader
from policies.learned import NumpyMlpPolicy

ROOT = Path(__file__).resolve().parent.parent
onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402


def _layers(rng: np.random.Generator, n_out: int) -> list[tuple[np.ndarray, np.ndarray]]:
    sizes = [layout.OBS_SIZE, 16, 8, n_out]
    return [(rng.normal(0, 1, (b, a)).astype(np.float32), rng.normal(0, 0.3, b).astype(np.float32))
            for a, b in zip(sizes[:-1], sizes[1:], strict=True)]


#: graph kinds train/export.py writes: (activation, SAC's tanh squash, network outputs)
KINDS = {"tanh-4": ("Tanh", False, 4), "relu-4": ("Relu", False, 4), "elu-squash-4": ("Elu", True, 4),
         "tanh-squash-1": ("Tanh", True, 1), "tanh-squash-3": ("Tanh", True, 3)}


def _graph(kind: str):
    """A graph of one kind, built by train/export.py's builder (needs torch: train/export imports it)."""
    pytest.importorskip("torch")
    from train.export import build_onnx  # noqa: PLC0415 (torch: after the importorskip)

    act, squash, n_out = KINDS[kind]
    rng = np.random.default_rng(len(kind))
    mean = rng.normal(0, 1, layout.OBS_SIZE)
    var = rng.uniform(0.1, 2.0, layout.OBS_SIZE)
    return build_onnx(_layers(rng, n_out), act, squash, mean, var, 1e-8, 10.0)


def _same_as_onnx_package(blob: bytes) -> None:
    model = onnx.load_from_string(blob)
    g = onnx_reader.parse(blob)
    want = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    assert set(g.initializers) == set(want)
    for k, a in want.items():
        assert g.initializers[k].dtype == a.dtype and g.initializers[k].shape == a.shape, k
        np.testing.assert_array_equal(g.initializers[k], a)
    assert len(g.nodes) == len(model.graph.node)
    for mine, theirs in zip(g.nodes, model.graph.node, strict=True):
        assert mine.op_type == theirs.op_type
        assert mine.inputs == list(theirs.input) and mine.outputs == list(theirs.output)
        assert mine.attrs == {a.name: helper.get_attribute_value(a) for a in theirs.attribute}


def test_reader_reads_the_shipped_policy_as_the_onnx_package_does():
    _same_as_onnx_package(learned.SHIPPED_PATH.read_bytes())


@pytest.mark.parametrize("kind", list(KINDS))
def test_reader_reads_every_graph_kind_as_the_onnx_package_does(kind):
    _same_as_onnx_package(_graph(kind).SerializeToString())


@pytest.mark.parametrize("kind", list(KINDS))
def test_numpy_runner_matches_onnxruntime_on_every_graph_kind(kind):
    import onnxruntime as ort  # noqa: PLC0415 (onnxruntime: the robot extra, for this test only)

    blob = _graph(kind).SerializeToString()
    runner = NumpyMlpPolicy.__new__(NumpyMlpPolicy)  # the graph alone: no metadata / action map needed here
    g = onnx_reader.parse(blob)
    runner._w, runner._nodes, runner.meta = g.initializers, g.nodes, {}
    runner._act = NumpyMlpPolicy(learned.SHIPPED_PATH, RobotParams.default(), 0.005)._act
    obs = np.random.default_rng(1).normal(0, 3, (256, layout.OBS_SIZE)).astype(np.float32)
    want = ort.InferenceSession(blob, providers=["CPUExecutionProvider"]).run(None, {"obs": obs})[0]
    got = runner.act_batch(obs)
    assert got.shape == want.shape == (256, KINDS[kind][2])
    assert np.max(np.abs(got - want)) <= 1e-5, kind


def test_numpy_fallback_runs_without_onnx_and_onnxruntime(tmp_path):
    """The robot install: no ``onnx``; here onnxruntime is blocked too, so ``runtime="auto"`` falls back."""
    width = json.loads(learned.metadata_path(learned.SHIPPED_PATH).read_text()).get("input_size", layout.OBS_SIZE)
    obs = np.random.default_rng(2).normal(0, 1, (8, width)).astype(np.float32)  # network inputs
    np.save(tmp_path / "obs.npy", obs)
    want = learned.load(learned.SHIPPED_PATH, RobotParams.default(), 0.005, runtime="onnxruntime").act_batch(obs)
    code = (
        "import sys; sys.modules['onnx'] = None; sys.modules['onnxruntime'] = None\n"
        "import numpy as np\n"
        "from odd_gym.params import RobotParams\n"
        "from policies import learned\n"
        f"obs = np.load({str(tmp_path / 'obs.npy')!r})\n"
        "pol = learned.load(learned.SHIPPED_PATH, RobotParams.default(), 0.005)\n"
        "assert type(pol).__name__ == 'NumpyMlpPolicy', type(pol)\n"
        f"np.save({str(tmp_path / 'got.npy')!r}, pol.act_batch(obs))\n"
        "pol.reset(); a = pol.act(obs[0, :22]); assert a.shape == (4,) and np.all(np.isfinite(a))\n"
        "assert 'onnx' not in {m.split('.')[0] for m, v in sys.modules.items() if v is not None}\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert np.max(np.abs(np.load(tmp_path / "got.npy") - want)) <= 1e-5


@pytest.mark.parametrize("blob, words", [
    (b"", "no graph"),
    (b"\x3a\x05\x0a\x03", "truncated"),         # graph field, length 5, but only 2 bytes follow
    (b"\x3a\x02\x0a\xff", "truncated"),          # a node whose length varint never ends
    (b"\x3b\x00", "wire type 3"),                # deprecated group wire type
])
def test_malformed_files_give_one_line(tmp_path, blob, words):
    path = tmp_path / "bad.onnx"
    path.write_bytes(blob)
    with pytest.raises(onnx_reader.OnnxReadError, match=words) as exc:
        onnx_reader.read(path)
    assert "\n" not in str(exc.value) and "bad.onnx" in str(exc.value)


def test_unsupported_op_is_refused(tmp_path):
    graph = helper.make_graph([helper.make_node("Sigmoid", ["obs"], ["action"])], "g",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", layout.OBS_SIZE])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", layout.OBS_SIZE])])
    path = tmp_path / "p.onnx"
    path.write_bytes(helper.make_model(graph).SerializeToString())
    meta = json.loads(learned.metadata_path(learned.SHIPPED_PATH).read_text())
    meta["onnx_sha256"] = learned.file_sha256(path)  # this graph's metadata: only the op is wrong
    learned.metadata_path(path).write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="unsupported ONNX op Sigmoid"):
        learned.NumpyMlpPolicy(path, RobotParams.default(), 0.005)
