"""A policy file that does not match its metadata is refused at load, before the runtime can arm: the ONNX graph's
input / output widths against ``obs_size`` / ``output_size``, the file's SHA-256 against ``onnx_sha256``."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams
from policies import learned

PARAMS = RobotParams.default()
RUNTIMES = ["onnxruntime", "numpy"]


def _tiny(tmp_path, n_in=layout.OBS_SIZE, n_out=layout.ACTION_SIZE, meta_changes=None, name="p"):
    """A one-layer graph obs (n_in) -> action (n_out) and its metadata (correction "full")."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper  # noqa: PLC0415 (onnx: after the importorskip)

    w = numpy_helper.from_array(np.full((n_out, n_in), 0.01, np.float32), "W")
    b = numpy_helper.from_array(np.zeros(n_out, np.float32), "B")
    node = helper.make_node("Gemm", ["obs", "W", "B"], ["u"], transB=1)
    graph = helper.make_graph([node], "tiny", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [None, n_in])],
                              [helper.make_tensor_value_info("u", TensorProto.FLOAT, [None, n_out])], [w, b])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    path = tmp_path / f"{name}.onnx"
    onnx.save(model, str(path))
    meta = {"format": learned.FORMAT, "obs_version": layout.OBS_VERSION, "obs_size": layout.OBS_SIZE,
            "action_size": layout.ACTION_SIZE, "action_mode": "speed", "dt": 0.005, "params_digest": PARAMS.digest(),
            "base": None, "correction": "full", "residual_scale": 0.0, "output_size": layout.ACTION_SIZE,
            "input": "obs", "output": "u", "onnx_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    meta.update(meta_changes or {})
    path.with_suffix(".json").write_text(json.dumps(meta))
    return path


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_a_matching_file_loads(tmp_path, runtime):
    pol = learned.load(_tiny(tmp_path), PARAMS, 0.005, runtime=runtime)
    assert pol.act(np.zeros(layout.OBS_SIZE, np.float32)).shape == (4,)


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_output_width_other_than_the_metadata_is_refused(tmp_path, runtime):
    with pytest.raises(PolicyMismatchError, match="graph has 3 outputs"):
        learned.load(_tiny(tmp_path, n_out=3), PARAMS, 0.005, runtime=runtime)


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_input_width_other_than_the_metadata_is_refused(tmp_path, runtime):
    with pytest.raises(PolicyMismatchError, match="input width 21 != obs_size 22"):
        learned.load(_tiny(tmp_path, n_in=21), PARAMS, 0.005, runtime=runtime)


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_a_graph_that_does_not_belong_to_its_metadata_is_refused(tmp_path, runtime):
    path = _tiny(tmp_path)
    other = _tiny(tmp_path, name="other")
    other.write_bytes(path.read_bytes() + b"")  # same bytes: still fine
    learned.load(other, PARAMS, 0.005, runtime=runtime)
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["onnx_sha256"] = "0" * 64
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="SHA-256"):
        learned.load(path, PARAMS, 0.005, runtime=runtime)
    del meta["onnx_sha256"]
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(PolicyMismatchError, match="no onnx_sha256"):
        learned.load(path, PARAMS, 0.005, runtime=runtime)


def test_the_shipped_file_edited_after_export_is_refused(tmp_path):
    dst = tmp_path / "learned.onnx"
    shutil.copy(learned.SHIPPED_PATH, dst)
    shutil.copy(learned.metadata_path(learned.SHIPPED_PATH), dst.with_suffix(".json"))
    learned.load(dst, PARAMS, 0.005)
    data = bytearray(dst.read_bytes())
    data[-1] ^= 0x01
    dst.write_bytes(bytes(data))
    with pytest.raises(PolicyMismatchError, match="SHA-256"):
        learned.load(dst, PARAMS, 0.005)


def test_the_runtime_refuses_such_a_file_before_arming(tmp_path):
    """Through the CLI's path: policies.make -> refused, exit 2, one line."""
    path = _tiny(tmp_path, n_out=3)
    r = subprocess.run([sys.executable, "-m", "simrobot.run", "--clock", "virtual", "--policy", str(path),
                        "--seconds", "0.5"], cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "graph has 3 outputs" in r.stderr and "Traceback" not in r.stderr
