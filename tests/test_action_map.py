"""policies/action_map.py, the one owner of "network output -> wheel command": each parameterisation against its
formula written out here, the settings' validation, the metadata round trip, and the decision hold."""

from __future__ import annotations

import numpy as np
import pytest

from odd_gym import layout
from odd_gym.errors import PolicyMismatchError
from odd_gym.params import RobotParams
from policies.action_map import IK_SCALE, ActionMapSpec, NetworkPolicy
from policies.pid import CascadePid

PARAMS = RobotParams.default()
PREV = layout.OBS_SLICES["prev_action"]


def _obs(rng: np.random.Generator, n: int) -> np.ndarray:
    o = rng.normal(0, 0.2, (n, layout.OBS_SIZE))
    o[:, PREV] = rng.uniform(-1, 1, (n, 4))
    return o


@pytest.mark.parametrize("spec, formula", [
    (ActionMapSpec(), lambda u, o, pid: np.clip(u, -1, 1)),
    (ActionMapSpec(residual_scale=0.1), lambda u, o, pid: np.clip(o[PREV] + 0.1 * np.clip(u, -1, 1), -1, 1)),
    (ActionMapSpec(base="pid", residual_scale=0.2),
     lambda u, o, pid: np.clip(pid.act(o) + 0.2 * np.clip(u, -1, 1), -1, 1)),
    (ActionMapSpec(base="pid", correction="forward", residual_scale=0.2),
     lambda u, o, pid: np.clip(pid.act(o) + 0.2 * np.clip(u[0], -1, 1), -1, 1)),
    (ActionMapSpec(base="pid", correction="loops", loop_scale=(0.1, 0.2, 0.3)),
     lambda u, o, pid: pid.act(o, correction=np.array([0.1, 0.2, 0.3]) * np.clip(u, -1, 1))),
])
def test_each_parameterisation_is_its_formula(spec, formula):
    rng = np.random.default_rng(0)
    amap = spec.build(PARAMS, 0.005)
    pid = CascadePid(PARAMS, 0.005, correction_washout_s=spec.washout_s)
    amap.reset()
    for o in _obs(rng, 50):
        u = rng.uniform(-1.5, 1.5, spec.output_size)  # beyond [-1, 1] too: the map clips
        np.testing.assert_allclose(amap(u, o), formula(u, o, pid), atol=1e-12)
    with pytest.raises(ValueError, match="network output"):
        amap(np.zeros(spec.output_size + 1), o)


@pytest.mark.parametrize("spec", [ActionMapSpec(base="pid", residual_scale=0.2),
                                  ActionMapSpec(base="pid", correction="forward", residual_scale=0.2),
                                  ActionMapSpec(base="pid", correction="loops", loop_scale=(0.1, 0.2, 0.3))])
def test_each_row_of_a_pid_base_batch_map_is_the_loaders_map(spec):
    """The training env's map (BatchMap, one CascadePid of n robots) and n loader maps (ActionMap), bit for bit."""
    rng = np.random.default_rng(3)
    n = 3
    batch, single = spec.build_batch(PARAMS, 0.005, n), [spec.build(PARAMS, 0.005) for _ in range(n)]
    for k in range(40):
        o = _obs(rng, n)
        u = rng.uniform(-1.5, 1.5, (n, spec.output_size))
        if k == 20:
            batch.reset(np.array([2]))
            single[2].reset()
        np.testing.assert_array_equal(batch(u, o), np.stack([m(u[i], o[i]) for i, m in enumerate(single)]))


@pytest.mark.parametrize("kw, words", [
    ({"base": "lqr"}, "base"),
    ({"correction": "loops"}, "needs base: pid"),
    ({"base": "pid", "correction": "loops", "loop_scale": (0.1, 0.2)}, "loop_scale"),
    ({"residual_scale": -0.1}, "residual_scale"),
    ({"washout_s": 0.0}, "washout_s"),
])
def test_bad_settings_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        ActionMapSpec(**kw)


def test_metadata_round_trip_and_refusals():
    for spec in (ActionMapSpec(), ActionMapSpec(residual_scale=0.05), ActionMapSpec(base="pid", residual_scale=0.2),
                 ActionMapSpec(base="pid", correction="forward", residual_scale=0.2),
                 ActionMapSpec(base="pid", correction="loops", loop_scale=(0.0, 0.0, 1.0), washout_s=2.0)):
        assert ActionMapSpec.from_metadata(spec.to_metadata()) == spec
    meta = ActionMapSpec(base="pid", correction="loops").to_metadata()
    with pytest.raises(PolicyMismatchError, match="PID gains"):
        ActionMapSpec.from_metadata(dict(meta, base_gains_sha256="0" * 64))
    with pytest.raises(PolicyMismatchError, match="loop inputs"):
        ActionMapSpec.from_metadata(dict(meta, correction_names=["pitch_ref", "xdot", "ddot"]))
    with pytest.raises(PolicyMismatchError, match="output_size"):
        ActionMapSpec.from_metadata(dict(meta, output_size=4))
    ik = ActionMapSpec(base="ik", ik_scale=IK_SCALE, inputs=("v_cmd",)).to_metadata()
    assert ActionMapSpec.from_metadata({k: v for k, v in ik.items() if k != "ik_cubic"}).ik_cubic == (0.0,) * 4
    for change, message in [({"loop_scale": None}, "policy.onnx: loop_scale: expected a list, got null"),
                            ({"loop_scale": [0.1, "x", 0.1]}, "policy.onnx: loop_scale[1]: expected a number"),
                            ({"residual_scale": True}, "policy.onnx: residual_scale: expected a number, got bool")]:
        with pytest.raises(PolicyMismatchError) as exc:  # the loader's line (odd_gym/loader.py), re-raised
            ActionMapSpec.from_metadata({**meta, **change}, source="policy.onnx")
        assert str(exc.value).startswith(message), str(exc.value)
    for change, message in [({"ik_scale": None}, "ik_scale: expected a list, got null"),
                            ({"v_max": "fast"}, "v_max: expected a number, got str 'fast'"),
                            ({"inputs": ["v_cmd", 3]}, "inputs[1]: expected a string, got int 3")]:
        with pytest.raises(PolicyMismatchError, match=message.replace("[", r"\[")):
            ActionMapSpec.from_metadata({**ik, **change})


def test_network_policy_holds_each_decision():
    calls = []

    def net(obs):
        calls.append(1)
        return np.full(4, 0.1 * len(calls))

    pol = NetworkPolicy(net, ActionMapSpec().build(PARAMS, 0.005), decimation=3, dt=0.005)
    acts = [pol.act(np.zeros(layout.OBS_SIZE))[0] for _ in range(7)]
    np.testing.assert_allclose(acts, [0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.3])
    pol.reset()
    pol.act(np.zeros(layout.OBS_SIZE))
    assert len(calls) == 4
    with pytest.raises(ValueError, match="decimation"):
        NetworkPolicy(net, ActionMapSpec().build(PARAMS, 0.005), decimation=0, dt=0.005)
