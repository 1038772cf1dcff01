"""Export a trained SB3 policy to ONNX + a metadata JSON for :mod:`policies.learned` (which needs no torch).

The ONNX graph (format ``odd-policy-v2``) is built node by node from the network's weights (no tracing exporter):
it maps the *raw* network input (float32, ``[N, input_size]``: the observation, then the action map's extra inputs
if it has any, ``inputs`` in the metadata) to the network's output ``u`` (``[N, output_size]``, in [-1, 1]) and
contains

1. the observation normalisation of VecNormalize: ``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``;
2. the actor MLP (PPO: the deterministic Gaussian mean; SAC: ``tanh`` of the mean), clipped to [-1, 1].

What turns ``u`` into wheel commands (a PID base, the residual step, loop scales) is *not* in the graph: it is
:class:`policies.action_map.ActionMap`, whose settings (:meth:`policies.action_map.ActionMapSpec.to_metadata`) the
metadata carries and which the loader rebuilds, the same code the training env ran. ``decimation`` k in the
metadata: the graph is evaluated every k-th control period and its output held in between.

The graph uses only the ops :class:`policies.learned.NumpyMlpPolicy` runs (``OPS``), with the tensors in
``raw_data``: :mod:`policies.onnx_reader` reads it without the ``onnx`` package, so the numpy fallback works on the
robot install (:func:`_write` checks this on every file it writes).

Beside it, ``<name>.json`` carries the metadata loading checks (observation version, size and names, control
period, action mode, robot parameter digest) plus provenance (config, seed, git revision, the training command line,
timesteps). Everything that differs between two runs of one command (the run's name, its wall-clock) is there, not
in the ONNX file: the same config and seed on the same machine give the same ``.onnx`` bytes (docs/training.md,
"Reproducibility"; ``tests/test_reproducible_training.py``).

``python -m train.export RUN_DIR [--checkpoint PATH] [--out DIR]`` exports a run's final model (or a checkpoint);
``python -m train.export --upgrade OLD.onnx [--out DIR]`` rewrites an ``odd-policy-v1`` file (the map's stateless
part inside the graph) as v2 from its own weights: the same actions, now through the shared map.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch.nn as nn
from onnx import TensorProto, helper, numpy_helper
from stable_baselines3 import PPO, SAC

from odd_gym import layout
from odd_gym.params import RobotParams
from policies import onnx_reader
from policies.action_map import ActionMapSpec
from policies.learned import FORMAT, NumpyMlpPolicy, metadata_path
from train import config as train_config

ACTIVATIONS = {"Tanh": "Tanh", "ReLU": "Relu", "ELU": "Elu"}
ALGOS = {"ppo": PPO, "sac": SAC}


def actor_layers(model: Any) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, bool]:
    """(list of (W [out, in], b) of the actor, activation op name, squash with tanh) of an SB3 PPO or SAC."""
    pol = model.policy
    if hasattr(pol, "mlp_extractor"):  # PPO / A2C
        mods = list(pol.mlp_extractor.policy_net) + [pol.action_net]
        squash = False
    else:  # SAC
        mods = list(pol.actor.latent_pi) + [pol.actor.mu]
        squash = True
    layers, act = [], None
    for m in mods:
        if isinstance(m, nn.Linear):
            layers.append((m.weight.detach().cpu().numpy().astype(np.float32),
                           m.bias.detach().cpu().numpy().astype(np.float32)))
        else:
            name = type(m).__name__
            if name not in ACTIVATIONS:
                raise ValueError(f"unsupported activation {name}; supported: {sorted(ACTIVATIONS)}")
            if act not in (None, name):
                raise ValueError("mixed activations are not supported")
            act = name
    return layers, ACTIVATIONS[act or "Tanh"], squash


def build_onnx(layers, activation: str, squash: bool, obs_mean: np.ndarray, obs_var: np.ndarray, epsilon: float,
               clip_obs: float) -> onnx.ModelProto:
    """The ONNX ModelProto: obs -> normalisation -> MLP (-> tanh) -> clip to [-1, 1] = ``u``."""
    f32 = np.float32
    inits = [
        numpy_helper.from_array(obs_mean.astype(f32), "obs_mean"),
        numpy_helper.from_array((1.0 / np.sqrt(obs_var.astype(np.float64) + epsilon)).astype(f32), "obs_inv_std"),
        numpy_helper.from_array(np.array(-clip_obs, f32), "clip_lo"),
        numpy_helper.from_array(np.array(clip_obs, f32), "clip_hi"),
        numpy_helper.from_array(np.array(-1.0, f32), "one_lo"),
        numpy_helper.from_array(np.array(1.0, f32), "one_hi"),
    ]
    nodes = [
        helper.make_node("Sub", ["obs", "obs_mean"], ["obs_c"]),
        helper.make_node("Mul", ["obs_c", "obs_inv_std"], ["obs_s"]),
        helper.make_node("Clip", ["obs_s", "clip_lo", "clip_hi"], ["x0"]),
    ]
    x = "x0"
    for i, (w, b) in enumerate(layers):
        inits += [numpy_helper.from_array(w, f"W{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("Gemm", [x, f"W{i}", f"b{i}"], [f"h{i}"], transB=1))
        x = f"h{i}"
        if i < len(layers) - 1:
            nodes.append(helper.make_node(activation, [x], [f"a{i}"]))
            x = f"a{i}"
    if squash:
        nodes.append(helper.make_node("Tanh", [x], ["u_sq"]))
        x = "u_sq"
    nodes.append(helper.make_node("Clip", [x, "one_lo", "one_hi"], ["u"]))
    return _model(nodes, inits, int(layers[-1][0].shape[0]), int(layers[0][0].shape[1]))


def _model(nodes: list, inits: list, n_out: int, n_in: int = layout.OBS_SIZE) -> onnx.ModelProto:
    graph = helper.make_graph(
        nodes, "odd_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", n_in])],
        [helper.make_tensor_value_info("u", TensorProto.FLOAT, ["N", n_out])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="odd_gym.train")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def _write(proto: onnx.ModelProto, meta: dict[str, Any], out: Path, name: str) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    onnx_path = out / f"{name}.onnx"
    onnx.save(proto, str(onnx_path))
    blob = onnx_path.read_bytes()
    _check_numpy_readable(blob)
    meta = dict(meta, onnx_sha256=hashlib.sha256(blob).hexdigest())
    json_path = metadata_path(onnx_path)
    json_path.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return onnx_path, json_path


def _check_numpy_readable(blob: bytes) -> None:
    """The written graph must be one the robot's numpy fallback reads and runs (no ``onnx`` package there)."""
    ops = {n.op_type for n in onnx_reader.parse(blob).nodes}
    if not ops <= set(NumpyMlpPolicy.OPS):
        raise ValueError(f"the exported graph uses ops {sorted(ops - set(NumpyMlpPolicy.OPS))} that the numpy "
                         "fallback (policies.learned.NumpyMlpPolicy) does not run")


def export(model: Any, vecnorm: Any, out_dir: str | Path, *, spec: ActionMapSpec, name: str = "learned",
           dt: float = 0.005, params_digest: str, action_mode: str = "speed", provenance: dict | None = None,
           decimation: int = 1) -> tuple[Path, Path]:
    """Write ``out_dir/<name>.onnx`` and ``out_dir/<name>.json``; return their paths.

    ``vecnorm``: the VecNormalize whose ``obs_rms`` normalised training observations (None: identity);
    ``spec``: the action map the network was trained with (its output width must match)."""
    layers, act, squash = actor_layers(model)
    n_out = int(layers[-1][0].shape[0])
    if n_out != spec.output_size:
        raise ValueError(f"the network has {n_out} outputs, the action map {spec} takes {spec.output_size}")
    if vecnorm is not None and getattr(vecnorm, "norm_obs", False):
        mean, var = np.asarray(vecnorm.obs_rms.mean), np.asarray(vecnorm.obs_rms.var)
        eps, clip = float(vecnorm.epsilon), float(vecnorm.clip_obs)
    else:
        mean, var, eps, clip = np.zeros(spec.input_size), np.ones(spec.input_size), 0.0, 1e9
    k = getattr(model.policy, "actor_inputs", None)
    if k is not None:  # an asymmetric actor-critic (train/asymmetric.py): the actor's columns, the rest are zeroed
        if k != spec.input_size:
            raise ValueError(f"the actor takes {k} inputs, the action map's observation + inputs {spec.input_size}")
        (w0, b0), rest = layers[0], layers[1:]
        layers = [(np.ascontiguousarray(w0[:, :k]), b0), *rest]
        mean, var = mean[:k], var[:k]
    if mean.shape != (spec.input_size,) or int(layers[0][0].shape[1]) != spec.input_size:
        raise ValueError(f"the network takes {layers[0][0].shape[1]} inputs (normalisation {mean.shape}), the "
                         f"action map's observation + inputs {list(spec.inputs)} are {spec.input_size}")
    proto = build_onnx(layers, act, squash, mean, var, eps, clip)
    meta = {
        "format": FORMAT,
        "obs_version": layout.OBS_VERSION,
        "obs_size": layout.OBS_SIZE,
        "obs_names": list(layout.OBS_NAMES),
        "action_size": layout.ACTION_SIZE,
        "action_mode": action_mode,
        "dt": float(dt),
        "decimation": int(decimation),
        "params_digest": params_digest,
        **spec.to_metadata(),
        "activation": act,
        "hidden": [int(w.shape[0]) for w, _ in layers[:-1]],
        "input": "obs", "output": "u",
        "provenance": provenance or {},
    }
    return _write(proto, meta, Path(out_dir), name)


def upgrade_v1(onnx_path: str | Path, out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Rewrite an ``odd-policy-v1`` file (graph output ``action``: the network's ``u`` followed by the map's
    stateless tail) as ``odd-policy-v2``: the graph up to ``u``, the same weights, the metadata's map fields kept
    (they describe the map the loader now applies). ``out_dir`` None: in place."""
    src = Path(onnx_path)
    meta = json.loads(metadata_path(src).read_text())
    if meta.get("format") != "odd-policy-v1":
        raise ValueError(f"{src}: format {meta.get('format')!r}, expected odd-policy-v1")
    old = onnx.load(str(src))
    nodes, keep = [], False
    for node in old.graph.node:  # v1 graphs: ... -> Clip(x, -1, 1) -> "u" -> tail -> "action"
        nodes.append(node)
        if "u" in node.output:
            keep = True
            break
    if not keep:
        raise ValueError(f"{src}: no tensor 'u' in the graph; not a train/export.py v1 file")
    used = {i for n in nodes for i in n.input}
    inits = [t for t in old.graph.initializer if t.name in used]
    gemms = [n for n in nodes if n.op_type == "Gemm"]
    n_out = int(next(numpy_helper.to_array(t) for t in inits if t.name == gemms[-1].input[1]).shape[0])
    spec = ActionMapSpec.from_metadata(meta, str(src))  # refuses what the map cannot rebuild
    meta = dict(meta, format=FORMAT, output="u", **spec.to_metadata())
    meta["upgraded_from"] = {"format": "odd-policy-v1", "onnx_sha256": meta.pop("onnx_sha256", None)}
    if n_out != spec.output_size:
        raise ValueError(f"{src}: the network has {n_out} outputs, its map takes {spec.output_size}")
    return _write(_model(nodes, inits, n_out), meta, Path(out_dir) if out_dir else src.parent, src.stem)


def export_run(run_dir: str | Path, checkpoint: str | Path | None = None, out: str | Path | None = None,
               name: str = "learned") -> tuple[Path, Path]:
    """Export the final model of a ``train.ppo`` run (or one of its checkpoints)."""
    run = Path(run_dir)
    cfg = train_config.load_run(run)
    meta = json.loads((run / "meta.json").read_text())
    zip_path = Path(checkpoint) if checkpoint else run / "final" / "model.zip"
    model = ALGOS[cfg.algo].load(zip_path, device="cpu")
    vn_path = zip_path.with_name(zip_path.name.replace("model", "vecnormalize").replace(".zip", ".pkl"))
    vecnorm = None
    if vn_path.exists():  # a training artefact on the training machine, never on the robot
        with open(vn_path, "rb") as f:
            vecnorm = pickle.load(f)
    # what made it: the command line and the commit (``-dirty``: tracked files differed from it) the run started
    # with, and how often it was resumed (a resumed run's envs restart on other seeds: not the same bits as one
    # that ran through). Runs from before 2026-12-21 have no ``command`` in meta.json: None.
    prov = {"run": run.name, "seed": cfg.seed, "git": meta.get("git"), "command": meta.get("command"),
            "resumes": len(meta.get("resumed", [])), "config": train_config.to_dict(cfg),
            "timesteps": int(model.num_timesteps), "model": str(zip_path.relative_to(run)),
            "train_wall_s": meta.get("train_wall_s")}
    return export(model, vecnorm, out or run / "export", spec=cfg.env.action, name=name, dt=cfg.dt,
                  params_digest=RobotParams.default().digest(), provenance=prov, decimation=cfg.env.decimation)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path, nargs="?", help="a train.ppo run folder")
    ap.add_argument("--checkpoint", type=Path, default=None, help="a checkpoints/model_<steps>.zip of the run")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default RUN_DIR/export; --upgrade: "
                                                           "in place)")
    ap.add_argument("--name", default="learned")
    ap.add_argument("--upgrade", type=Path, default=None, metavar="OLD.onnx",
                    help="rewrite an odd-policy-v1 file as v2 (same weights, same actions)")
    args = ap.parse_args(argv)
    if (args.upgrade is None) == (args.run_dir is None):
        ap.error("give a run folder or --upgrade FILE")
    try:
        paths = upgrade_v1(args.upgrade, args.out) if args.upgrade else export_run(args.run_dir, args.checkpoint,
                                                                                    args.out, args.name)
    except (ValueError, OSError) as exc:
        ap.exit(2, f"train.export: {exc}\n")
    print("wrote", *paths)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
