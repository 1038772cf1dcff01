"""Exported learned policies (``train/export.py``): an ONNX graph + a metadata JSON beside it, run without torch.

* :class:`OnnxPolicy` runs the graph with onnxruntime (the robot extra);
* :class:`NumpyMlpPolicy` runs the same graph in pure numpy; :mod:`policies.onnx_reader` reads the file without
  the ``onnx`` package, so the fallback works on the robot install (onnxruntime, no ``onnx``).

Both implement :class:`policies.base.Policy`. The graph (format ``odd-policy-v2``) maps the raw observation to the
network's output ``u`` in [-1, 1]: the observation normalisation and the MLP are inside it, nothing is unpickled.
``u`` becomes the wheel command through :class:`policies.action_map.ActionMap`, rebuilt from the metadata: the same
code the training env runs. A file of the older format ``odd-policy-v1`` (the map's stateless part inside the
graph) is refused with the command that upgrades it (``python -m train.export --upgrade FILE``).

Loading checks the metadata against the env/robot it is given (see :func:`check_metadata`): observation version
and size, control period, action mode, and the digest of the robot parameters; and the graph against its metadata:
the file's SHA-256 against ``onnx_sha256`` (:func:`check_file_digest`), the graph's input and output widths
against ``obs_size`` and the action map's ``output_size``, and the shape of its answer to one observation -- so a
policy file that does not match is refused before the runtime arms. The digest of the parameters is compared with the
*nominal* robot the caller passes (the benchmark passes the nominal robot also when it runs randomised ones);
``allow_param_mismatch=True`` accepts another robot (sim-to-sim evaluation on purpose) with a warning.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams
from policies import onnx_reader
from policies.action_map import ActionMapSpec, NetworkBatch, NetworkPolicy

#: The policy shipped with the repository (``policies.make("learned", env)``).
SHIPPED_PATH = Path(__file__).with_name("shipped") / "learned.onnx"
#: The previous shipped policy, kept as an ablation (the tuned PID plus a learned spacing-rate correction inside its
#: distance loop): loadable by path, ``policies.make(str(RESIDUAL_PATH), env)``.
RESIDUAL_PATH = Path(__file__).with_name("shipped") / "residual.onnx"
#: The policy PPO learned from scratch on ODD-v1's reward, no teacher and no clone (``policies.make("scratch", env)``;
#: ``train/configs/scratch.yaml``, docs/training.md).
SCRATCH_PATH = Path(__file__).with_name("shipped") / "scratch.onnx"
FORMAT = "odd-policy-v2"
#: Formats that :func:`check_metadata` refuses with the command that upgrades them.
OLD_FORMATS = ("odd-policy-v1",)


def metadata_path(onnx_path: str | Path) -> Path:
    return Path(onnx_path).with_suffix(".json")


def load_metadata(onnx_path: str | Path) -> dict[str, Any]:
    p = Path(onnx_path)
    if not p.is_file():
        raise FileNotFoundError(f"policy file not found: {p}")
    mp = metadata_path(p)
    if not mp.is_file():
        raise PolicyMismatchError(f"{p}: no metadata file {mp.name} beside it; export with train/export.py")
    try:
        meta = json.loads(mp.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise PolicyMismatchError(f"{mp}: not a policy metadata file (not UTF-8 text: byte "
                                  f"{exc.object[exc.start]:#04x} at offset {exc.start})") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise PolicyMismatchError(f"{mp}: not a policy metadata file (invalid JSON: {exc})") from None
    if not isinstance(meta, dict):
        raise PolicyMismatchError(f"{mp}: not a policy metadata file (a JSON object expected, got a "
                                  f"{type(meta).__name__})")
    return meta


def check_metadata(meta: dict[str, Any], params: Any, dt: float, action_mode: str = "speed", *,
                   allow_param_mismatch: bool = False, source: str = "policy") -> None:
    """Raise :class:`PolicyMismatchError` listing every way ``meta`` does not fit the robot/env."""
    problems = []
    if meta.get("format") in OLD_FORMATS:
        raise PolicyMismatchError(f"{source} is an {meta.get('format')} file (the action map inside the graph); "
                                  f"upgrade it to {FORMAT}: python -m train.export --upgrade {source}")
    if meta.get("format") != FORMAT:
        problems.append(f"format {meta.get('format')!r} is not {FORMAT!r}")
    if meta.get("obs_version") != layout.OBS_VERSION:
        problems.append(f"observation version {meta.get('obs_version')!r} != the env's {layout.OBS_VERSION!r}")
    if meta.get("obs_size") != layout.OBS_SIZE:
        problems.append(f"observation size {meta.get('obs_size')} != the env's {layout.OBS_SIZE}")
    if meta.get("action_size") != layout.ACTION_SIZE:
        problems.append(f"action size {meta.get('action_size')} != {layout.ACTION_SIZE}")
    if meta.get("action_mode") != action_mode:
        problems.append(f"action mode {meta.get('action_mode')!r} != the env's {action_mode!r}")
    m_dt = meta.get("dt")
    if not isinstance(m_dt, (int, float)) or abs(float(m_dt) - float(dt)) > 1e-9:
        problems.append(f"control period {m_dt} s != the env's {dt} s")
    if problems:
        raise PolicyMismatchError(f"{source} does not match this env: " + "; ".join(problems))
    digest = params.digest() if params is not None else None
    recorded = meta.get("params_digest")
    # A file of odd-gym 0.1.0 records the digest of the exact float text (RobotParams.legacy_digest): it loads
    # on the robot it was made for.
    if digest is not None and recorded != digest and recorded != params.legacy_digest():
        msg = (f"{source} was trained for robot parameters {recorded}, this robot is {digest} "
               "(odd_gym.RobotParams.digest)")
        if not allow_param_mismatch:
            raise PolicyMismatchError(msg + "; pass allow_param_mismatch=True to evaluate it on another robot anyway")
        warnings.warn(msg + " (allowed: allow_param_mismatch=True)", stacklevel=3)


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_file_digest(meta: dict[str, Any], path: str | Path) -> None:
    """Refuse a graph whose bytes are not the ones its metadata was written for (``onnx_sha256``)."""
    sha = meta.get("onnx_sha256")
    if not sha:
        raise PolicyMismatchError(f"{path}: the metadata has no onnx_sha256 (re-export with train/export.py)")
    actual = file_sha256(path)
    if sha != actual:
        raise PolicyMismatchError(f"{path}: the file's SHA-256 {actual[:12]} != the metadata's onnx_sha256 "
                                  f"{str(sha)[:12]} (the .onnx and its .json do not belong together)")


class _Base:
    """The graph (``act_batch``: network input [N, input_size] -- the observation, then the action map's extra
    inputs (``inputs`` in the metadata) -- -> network output u [N, output_size]) behind the shared
    :class:`policies.action_map.NetworkPolicy` (decision hold + :class:`policies.action_map.ActionMap`)."""

    dt: float
    action_mode: str
    obs_version: str
    #: not a designed balancer (:data:`policies.base.BALANCER_DOC`): a learned policy's balance is whatever it
    #: learned, so the runtime runs it as the policy, never as the fallback that catches it.
    balancer = False

    def __init__(self, path: str | Path, params: Any, dt: float, action_mode: str = "speed",
                 allow_param_mismatch: bool = False) -> None:
        self.path = Path(path)
        self.meta = load_metadata(self.path)
        check_metadata(self.meta, params, dt, action_mode, allow_param_mismatch=allow_param_mismatch,
                       source=str(self.path))
        check_file_digest(self.meta, self.path)
        self.dt = float(self.meta["dt"])
        self.action_mode = str(self.meta["action_mode"])
        self.obs_version = str(self.meta["obs_version"])
        k = self.meta.get("decimation", 1)
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k != int(k) or k < 1:
            raise PolicyMismatchError(f"{self.path}: decimation {k!r} must be a whole number >= 1 (policy periods "
                                      "per decision)")
        self.decimation = int(k)
        for key in ("input", "output"):
            if not isinstance(self.meta.get(key, ""), str):
                raise PolicyMismatchError(f"{self.path}: the metadata's {key} {self.meta.get(key)!r} is no name")
        self.action_spec = ActionMapSpec.from_metadata(self.meta, str(self.path))
        problems = self.action_spec.range_problems(params if params is not None else RobotParams.default(), self.dt)
        if problems:
            raise PolicyMismatchError(f"{self.path}: the metadata's action map is out of range: {'; '.join(problems)}")
        if self.action_spec.base == "pid" and params is None:
            raise PolicyMismatchError(f"{self.path} has a PID base, which needs the robot parameters")
        self._params = params
        self._policy = NetworkPolicy(self._network, self.action_spec.build(params, dt), self.decimation, self.dt,
                                     self.action_mode, self.obs_version)

    def _check_output_size(self, n: Any) -> None:
        """Refuse a graph whose output width is not what the metadata's action map takes."""
        if n != self.action_spec.output_size:
            raise PolicyMismatchError(f"{self.path}: the graph has {n} outputs, its metadata's action map takes "
                                      f"{self.action_spec.output_size}")

    def _check_input_size(self, n: Any) -> None:
        """Refuse a graph whose input width (when known) is not the observation plus the map's extra inputs."""
        if isinstance(n, int) and n != self.action_spec.input_size:
            raise PolicyMismatchError(f"{self.path}: the graph's input width {n} != obs_size "
                                      f"{self.meta.get('obs_size')} + the inputs {list(self.action_spec.inputs)}")

    def _check_probe(self) -> None:
        """Run one zero network input: the graph must answer with shape (1, output_size)."""
        try:
            out = self.act_batch(np.zeros((1, self.action_spec.input_size), dtype=np.float32))
        except Exception as exc:  # noqa: BLE001 - a graph that cannot run one observation is refused
            raise PolicyMismatchError(f"{self.path}: the graph fails on one observation: {type(exc).__name__}: "
                                      f"{exc}") from None
        want = (1, self.action_spec.output_size)
        if tuple(np.shape(out)) != want:
            raise PolicyMismatchError(f"{self.path}: the graph answers one observation with shape "
                                      f"{tuple(np.shape(out))}, expected {want}")

    def _network(self, x: np.ndarray) -> np.ndarray:
        """The graph on one network input (the observation, then the map's extra inputs)."""
        return self.act_batch(np.asarray(x, dtype=np.float32).reshape(1, self.action_spec.input_size))[0]

    def reset(self) -> None:
        """The graph is stateless (the previous action is part of the observation); the decision count and a
        PID base are reset."""
        self._policy.reset()

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The normalised action for one observation: the graph's output through the policy's action map."""
        return self._policy.act(observation)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - overridden
        """The network output u (in [-1, 1]) for a batch of raw network inputs, shape [N, output_size]."""
        raise NotImplementedError


class OnnxPolicy(_Base):
    """The exported graph run by onnxruntime (one thread: the robot runtime has other work)."""

    def __init__(self, path: str | Path, params: Any, dt: float, action_mode: str = "speed",
                 allow_param_mismatch: bool = False) -> None:
        super().__init__(path, params, dt, action_mode, allow_param_mismatch)
        import onnxruntime as ort  # noqa: PLC0415 (the robot extra: the numpy interpreter runs without it)

        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        try:
            self._sess = ort.InferenceSession(str(self.path), sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime's InvalidProtobuf / Fail / ...: one line
            text = " ".join(str(exc).split())
            raise PolicyMismatchError(f"{self.path}: onnxruntime cannot load the graph ({type(exc).__name__}: "
                                      f"{text[:300]})") from None
        self._in = self.meta.get("input", "obs")
        self._out = [self.meta.get("output", "u")]
        outs = {o.name: o.shape for o in self._sess.get_outputs()}
        if self._out[0] not in outs:
            raise PolicyMismatchError(f"{self.path}: the graph has no output {self._out[0]!r} (has {sorted(outs)})")
        ins = {i.name: i.shape for i in self._sess.get_inputs()}
        if self._in not in ins or len(ins) != 1:
            raise PolicyMismatchError(f"{self.path}: the graph's inputs {sorted(ins)} are not [{self._in!r}]")
        self._check_input_size(ins[self._in][-1] if ins[self._in] else None)
        self._check_output_size(outs[self._out[0]][-1])
        self._check_probe()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self._sess.run(self._out, {self._in: np.asarray(obs, dtype=np.float32)})[0]

    def batch(self, n: int) -> NetworkBatch | None:
        """This policy for ``n`` robots at once (:class:`policies.action_map.NetworkBatch`: one graph call for all,
        the map row by row), for the batched episode runner; None where it holds decisions (decimation > 1: the
        runner then acts robot by robot). onnxruntime answers a row of a batch as it answers the row alone (checked
        to the last bit on the shipped graph, tests/test_episode.py); the numpy runner's matrix products do not
        (~4e-7), so :class:`NumpyMlpPolicy` has no ``batch``."""
        if self.decimation != 1:
            return None
        return NetworkBatch(self.act_batch, self.action_spec, self._params, self.dt, n)


class NumpyMlpPolicy(_Base):
    """The exported graph evaluated in numpy (float32, the same operations in the same order); read by
    :mod:`policies.onnx_reader`, so neither ``onnx`` nor onnxruntime is needed."""

    #: The ops :func:`train.export.build_onnx` writes (and Add, Identity).
    OPS = ("Sub", "Mul", "Add", "Clip", "Gemm", "Identity", "Tanh", "Relu", "Elu")

    def __init__(self, path: str | Path, params: Any, dt: float, action_mode: str = "speed",
                 allow_param_mismatch: bool = False) -> None:
        super().__init__(path, params, dt, action_mode, allow_param_mismatch)
        graph = onnx_reader.read(self.path)
        self._w = graph.initializers
        self._nodes = graph.nodes
        for n in self._nodes:
            if n.op_type not in self.OPS:
                raise PolicyMismatchError(f"{self.path}: unsupported ONNX op {n.op_type} for the numpy runner "
                                          f"(supported: {', '.join(self.OPS)})")
        gemms = [n for n in self._nodes if n.op_type == "Gemm"]
        if gemms:
            w = self._w[gemms[-1].inputs[1]]
            self._check_output_size(int(w.shape[0] if gemms[-1].attrs.get("transB", 0) else w.shape[1]))
        else:
            self._check_output_size(None)
        self._act: dict[str, Callable[[np.ndarray], np.ndarray]] = {
            "Tanh": np.tanh, "Relu": lambda x: np.maximum(x, 0, dtype=np.float32),
            "Elu": lambda x: np.asarray(np.where(x > 0, x, np.expm1(np.minimum(x, 0))), dtype=np.float32)}
        self._check_input_size(self._input_width())
        self._check_probe()

    def _input_width(self) -> int | None:
        """The observation width the graph's first operation on its input implies (a Gemm's weight, or the
        normalisation's constant), None if it cannot tell."""
        name = self.meta.get("input", "obs")
        for n in self._nodes:
            if name not in n.inputs:
                continue
            if n.op_type == "Gemm" and n.inputs[0] == name and len(n.inputs) > 1 and n.inputs[1] in self._w:
                w = self._w[n.inputs[1]]
                return int(w.shape[1] if n.attrs.get("transB", 0) else w.shape[0])
            consts = [self._w[x] for x in n.inputs if x in self._w and np.ndim(self._w[x]) >= 1]
            if n.op_type in ("Sub", "Mul", "Add") and consts and consts[0].shape[-1] > 1:
                return int(consts[0].shape[-1])
            return None
        return None

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        v = dict(self._w)
        v[self.meta.get("input", "obs")] = np.asarray(obs, dtype=np.float32)
        for n in self._nodes:
            i: list[Any] = [v[x] if x else None for x in n.inputs]
            op = n.op_type
            if op == "Sub":
                y = i[0] - i[1]
            elif op == "Mul":
                y = i[0] * i[1]
            elif op == "Add":
                y = i[0] + i[1]
            elif op == "Clip":
                lo = i[1] if len(i) > 1 and i[1] is not None else -np.inf
                hi = i[2] if len(i) > 2 and i[2] is not None else np.inf
                y = np.minimum(np.maximum(i[0], lo), hi)
            elif op == "Gemm":
                a = i[0].T if n.attrs.get("transA", 0) else i[0]
                b = i[1].T if n.attrs.get("transB", 0) else i[1]
                y = _float_attr(n.attrs, "alpha") * (a @ b)
                if len(i) > 2 and i[2] is not None:
                    y = y + _float_attr(n.attrs, "beta") * i[2]
            elif op == "Identity":
                y = i[0]
            else:
                y = self._act[op](i[0])
            v[n.outputs[0]] = np.asarray(y, dtype=np.float32)
        return v[self.meta.get("output", "u")]


def _float_attr(attrs: dict[str, Any], key: str, default: float = 1.0) -> float:
    """A Gemm node's float attribute (``alpha``, ``beta``)."""
    value = attrs.get(key, default)
    if not isinstance(value, (int, float)):
        raise PolicyMismatchError(f"Gemm attribute {key} must be a number, got {value!r}")
    return float(value)


def load(path: str | Path, params: Any, dt: float, action_mode: str = "speed", *,
         allow_param_mismatch: bool = False, runtime: str = "auto") -> _Base:
    """An exported policy: onnxruntime if importable (``runtime="auto"``/``"onnxruntime"``), else numpy."""
    if runtime not in ("auto", "onnxruntime", "numpy"):
        raise ValueError(f"runtime must be auto, onnxruntime or numpy, got {runtime!r}")
    if runtime in ("auto", "onnxruntime"):
        try:
            import onnxruntime  # noqa: F401, PLC0415 (is the robot extra installed?)
        except ImportError:
            if runtime == "onnxruntime":
                raise
        else:
            return OnnxPolicy(path, params, dt, action_mode, allow_param_mismatch)
    return NumpyMlpPolicy(path, params, dt, action_mode, allow_param_mismatch)
