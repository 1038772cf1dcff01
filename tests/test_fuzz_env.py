"""Issue 19: a fuzz test of the env's entry points -- ``gym.make("ODD-v1", **kwargs)``, ``gym.make_vec("ODD-v1")``
(:class:`odd_gym.vector_env.OddVectorEnv`), their ``step``, ``reset(seed=..., options=...)``, ``set_command`` and
``push`` -- fed random values of random type, dtype and shape (NaN, inf, huge, complex, strings, bools, object
arrays, lists of the wrong length, ragged lists, mappings, ...) with hypothesis (derandomised: the same examples
every run; no example database written).

Each call either works -- finite observations in the documented spaces, a finite reward, and what it was given
taken as given (an accepted command is the command observed) -- or is a refusal: an exception the project raises on
purpose (:mod:`odd_gym.errors`, or the ``ValueError`` / ``IndexError`` the code documents), from a ``raise``
statement in ``odd_gym/`` (never an error of numpy, MuJoCo or Python escaping), with a one-line message. A value is
accepted exactly when it is valid (a refused valid action fails the test as an accepted NaN does), a refused call
leaves the env usable, and no example takes longer than :data:`CASE_TIMEOUT_S`. The ``@example`` rows are the bugs
the fuzzer found (CHANGELOG, issue 19), kept as regressions."""

from __future__ import annotations

import linecache
import math
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import odd_gym  # noqa: F401  (registers ODD-v1)
from odd_gym import layout
from odd_gym.config import MAX_COMMAND, EnvConfig
from odd_gym.errors import OddGymError
from odd_gym.params import RobotParams
from odd_gym.sensors import SensorNoise
from odd_gym.task import RESET_OPTIONS
from tests.fuzzing import bounded as _bounded

PACKAGE = Path(odd_gym.__file__).resolve().parent
#: s: one example may take this long at most (a hang fails the test)
CASE_TIMEOUT_S = 20.0
FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])

N_VEC = 2
OBS = layout.OBS_SIZE
CMD = layout.OBS_SLICES["command"]


# ------------------------------------------------------------------------------------------------
# The checks
# ------------------------------------------------------------------------------------------------
def bounded(what: Any):
    """No hang: :func:`tests.fuzzing.bounded` at :data:`CASE_TIMEOUT_S`."""
    return _bounded(what, CASE_TIMEOUT_S)


def refusal(exc: BaseException, allowed: tuple[type[BaseException], ...], what: Any) -> str:
    """``exc`` is a refusal: one of ``allowed``, raised by a ``raise`` statement in ``odd_gym/``, one line."""
    if isinstance(exc, TimeoutError):
        raise exc
    if not isinstance(exc, allowed):
        raise AssertionError(f"{what!r}: {type(exc).__name__} is no refusal: {exc}") from exc
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    assert tb is not None
    path = Path(tb.tb_frame.f_code.co_filename).resolve()
    line = linecache.getline(str(path), tb.tb_lineno).strip()
    assert path.is_relative_to(PACKAGE) and line.startswith("raise "), (
        f"{what!r}: {type(exc).__name__} escaped from {path}:{tb.tb_lineno} ({line}): {exc}")
    msg = str(exc)
    assert msg and "\n" not in msg and len(msg) < 600, f"{what!r}: not a one-line message: {msg!r}"
    return msg


def finite_obs(obs: Any, shape: tuple[int, ...], what: Any) -> None:
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.shape == shape, (what, obs)
    assert np.all(np.isfinite(obs)), f"{what!r}: a non-finite observation {obs}"


def check_step(env: gym.Env, action: Any, shape: tuple[int, ...], what: Any = None) -> tuple:
    out = env.step(action)
    obs, reward, terminated, truncated, info = out
    finite_obs(obs, shape, what if what is not None else action)
    assert np.all(np.isfinite(reward)), (what, action, reward)
    assert env.observation_space.contains(obs), (what, obs)
    return out


def real_valid(x: Any, shape: tuple[int, ...], limit: float = math.inf) -> bool:
    """What the env documents as a valid action (command, ...): real numbers (bools, ints, floats) of ``shape``,
    all finite as float64 (and within +-``limit``)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.asarray(x)
            if a.dtype.kind not in "biuf":
                return False
            a = a.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        return False
    return a.shape == shape and bool(np.all(np.isfinite(a))) and bool(np.all(np.abs(a) <= limit))


# ------------------------------------------------------------------------------------------------
# The values
# ------------------------------------------------------------------------------------------------
SPECIAL = [math.nan, math.inf, -math.inf, 1e300, -1e300, 3.5e38, 1e38, 0.0, -0.0, 1.0, -1.0, 0.5, 5e-324, 1e9]
DTYPES = [np.float16, np.float32, np.float64, np.longdouble, np.int8, np.int64, np.uint8, np.uint64, np.bool_,
          np.complex64, np.complex128, np.dtype("U4"), np.dtype("S2"), np.dtype("datetime64[s]"),
          np.dtype("timedelta64[s]")]

scalar = st.one_of(st.sampled_from(SPECIAL), st.floats(), st.integers(-(2**70), 2**70), st.booleans(),
                   st.complex_numbers(), st.text(max_size=4), st.none(), st.binary(max_size=3),
                   st.floats(-1.0, 1.0))


def _shapes(target: tuple[int, ...]) -> st.SearchStrategy:
    near = [target, (), (0,), (target[-1] - 1,), (target[-1] + 1,), (1, *target), (*target, 1), (2 * target[-1],)]
    if len(target) == 2:
        near += [(target[1],), (target[0] + 1, target[1]), (target[0], target[1] - 1), (target[1], target[0])]
    return st.one_of(st.sampled_from(near), hnp.array_shapes(min_dims=0, max_dims=3, max_side=5))


def _object_array(shape):
    return hnp.arrays(object, shape, elements=scalar)


def values(target: tuple[int, ...]) -> st.SearchStrategy:
    """Anything an action / command / impulse of shape ``target`` could be given as (valid ones most often)."""
    n = math.prod(target)
    good = st.one_of(hnp.arrays(st.sampled_from([np.float32, np.float64]), target,
                                elements=st.floats(-1.5, 1.5, width=32)),
                     hnp.arrays(np.int64, target, elements=st.integers(-1, 1)), hnp.arrays(np.bool_, target))
    typed = st.builds(lambda dt, shape: (dt, shape), st.sampled_from(DTYPES), _shapes(target)).flatmap(
        lambda ds: hnp.arrays(ds[0], ds[1]) if ds[0] != np.dtype(object) else _object_array(ds[1]))
    flat = st.lists(scalar, min_size=0, max_size=n + 2)
    lists = st.one_of(flat, st.lists(st.floats(-2, 2) | st.sampled_from(SPECIAL), min_size=n, max_size=n))
    if len(target) == 2:
        rows = st.lists(st.lists(st.floats(-2, 2) | st.sampled_from(SPECIAL), min_size=target[1] - 1,
                                 max_size=target[1] + 1), min_size=target[0] - 1, max_size=target[0] + 1)
        lists = st.one_of(lists, rows, rows.map(tuple))
    else:
        lists = st.one_of(lists, lists.map(tuple), st.lists(st.lists(st.floats(-1, 1), max_size=3), max_size=4))
    odd = st.one_of(scalar, _object_array(target), st.dictionaries(st.text(max_size=2), scalar, max_size=3),
                    st.just({"a": 1}.keys()), st.just(range(4)))
    return st.one_of(good, good, typed, lists, odd)


# ------------------------------------------------------------------------------------------------
# The envs (made once: each example resets them)
# ------------------------------------------------------------------------------------------------
_ENVS: dict[str, Any] = {}
RESET = {"pitch": 0.0, "yaw": 0.0, "command": [0.0, 0.0, 0.0, 0.0], "d": 0.32}


def single() -> gym.Env:
    if "single" not in _ENVS:
        _ENVS["single"] = gym.make("ODD-v1")
    env = _ENVS["single"]
    env.reset(seed=0, options=RESET)
    return env


def vector() -> gym.vector.VectorEnv:
    if "vector" not in _ENVS:
        _ENVS["vector"] = gym.make_vec("ODD-v1", num_envs=N_VEC, vectorization_mode="vector_entry_point")
    env = _ENVS["vector"]
    env.reset(seed=0, options=RESET)
    return env


def usable(env: Any, vec: bool) -> None:
    """After a refusal the env goes on: a valid step gives finite observations."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if vec:
            check_step(env, np.zeros((N_VEC, 4)), (N_VEC, OBS), "a step after a refusal")
        else:
            check_step(env, np.zeros(4, np.float32), (OBS,), "a step after a refusal")


def _obs(env: Any) -> np.ndarray:
    return env.unwrapped.task.obs.copy()


# ------------------------------------------------------------------------------------------------
# step
# ------------------------------------------------------------------------------------------------
def _step_case(env: Any, a: Any, shape: tuple[int, ...], tally: Counter) -> None:
    vec = len(shape) == 2
    valid = real_valid(a, (N_VEC, 4) if vec else (4,))
    before = _obs(env)
    with bounded(a), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            terminated = check_step(env, a, shape)[2]
        except Exception as exc:  # noqa: BLE001 - the point of the test
            refusal(exc, (OddGymError,), a)
            assert not valid, f"a valid action refused: {a!r}: {exc}"
            assert np.array_equal(_obs(env), before), f"a refused action changed the env: {a!r}"
            tally["refused"] += 1
            usable(env, vec)
            return
    assert valid, f"an invalid action accepted: {a!r}"
    tally["accepted"] += 1
    if not vec and terminated:
        env.reset(seed=1, options=RESET)


def test_fuzz_single_env_step():
    tally: Counter = Counter()

    @FUZZ
    @given(actions=st.lists(values((4,)), min_size=1, max_size=3))
    @example(actions=[np.zeros(4, "datetime64[s]")])  # its refusal's message spanned three lines
    @example(actions=[np.array([0.1 + 0.5j, 0, 0, 0]), [0.0, 1.0, True, np.float16(0.5)], [1e300, -1e300, 2, -2]])
    def run(actions):
        env = single()
        for a in actions:
            _step_case(env, a, (OBS,), tally)

    run()
    assert tally["accepted"] and tally["refused"], tally  # both sides of the checks reached


def test_fuzz_vector_env_step():
    tally: Counter = Counter()

    @FUZZ
    @given(actions=st.lists(values((N_VEC, 4)), min_size=1, max_size=3))
    @example(actions=[np.full((N_VEC, 4), math.nan, dtype=object)])  # its refusal's message spanned two lines
    @example(actions=[np.zeros((N_VEC, 4), complex), np.zeros(4), [[0.0] * 4] * N_VEC])
    def run(actions):
        env = vector()
        for a in actions:
            _step_case(env, a, (N_VEC, OBS), tally)

    run()
    assert tally["accepted"] and tally["refused"], tally


# ------------------------------------------------------------------------------------------------
# reset(seed, options)
# ------------------------------------------------------------------------------------------------
option_value = st.one_of(st.floats(-0.7, 0.7), st.floats(0.19, 0.51), scalar, values((4,)))
options = st.one_of(
    st.none(),
    st.dictionaries(st.sampled_from(RESET_OPTIONS), option_value, max_size=4),
    st.dictionaries(st.sampled_from([*RESET_OPTIONS, "reset_mask", "seed", "", "D"]), option_value, max_size=3),
    scalar, st.lists(scalar, max_size=2), st.just([("d", 0.3)]),
)
seeds = st.one_of(st.none(), st.integers(0, 2**32), st.integers(-5, 2**130), st.sampled_from([True, np.int64(3)]),
                  scalar)


def _reset_case(env: Any, seed: Any, opts: Any, shape: tuple[int, ...], tally: Counter) -> None:
    vec = len(shape) == 2
    what = {"seed": seed, "options": opts}
    before = _obs(env)
    with bounded(what), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            obs, info = env.reset(seed=seed, options=opts)
        except Exception as exc:  # noqa: BLE001 - the point of the test
            refusal(exc, (OddGymError, ValueError), what)
            assert np.array_equal(_obs(env), before), f"a refused reset changed the env: {what!r}"
            tally["refused"] += 1
            usable(env, vec)
            return
    tally["accepted"] += 1
    finite_obs(obs, shape, what)
    assert isinstance(opts, dict) or opts is None, f"reset options that are no mapping accepted: {what!r}"
    if isinstance(seed, (list, tuple)):
        seed_list = seed
    else:
        seed_list = [seed]
    for s in seed_list:
        assert s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0), (
            f"a nonsense seed accepted: {what!r}")
    opts = opts or {}
    if "command" in opts:  # taken as given
        cmd = np.asarray(opts["command"], np.float32)
        assert np.array_equal(obs[..., CMD], np.broadcast_to(cmd, obs[..., CMD].shape)), (what, obs[..., CMD])
    if "d" in opts:
        assert isinstance(opts["d"], (int, float, np.number)), f"a reset option d that is no number: {what!r}"
        assert np.all(info["d"] == float(opts["d"])), (what, info["d"])
    if "reset_mask" in opts:
        assert np.asarray(opts["reset_mask"]).dtype == np.bool_, f"a reset_mask that is no bools: {what!r}"
    usable(env, vec)


def test_fuzz_single_env_reset():
    tally: Counter = Counter()

    @FUZZ
    @given(seed=seeds, opts=options)
    @example(seed=-1, opts=None)  # gymnasium.error.Error (no project error) before
    @example(seed=np.int64(3), opts=None)  # refused by the single env, taken by the vector env: now taken by both
    @example(seed=None, opts=math.nan)  # TypeError: 'float' object is not iterable
    @example(seed=None, opts="ab")  # ValueError: dictionary update sequence element #0 has length 1
    @example(seed=None, opts={"d": "0.3"})  # a string taken as a number
    @example(seed=None, opts={"command": [0.0, 0.0, 0.0, 1e300]})  # an inf observation
    def run(seed, opts):
        _reset_case(single(), seed, opts, (OBS,), tally)

    run()
    assert tally["accepted"] and tally["refused"], tally


def test_fuzz_vector_env_reset():
    tally: Counter = Counter()

    @FUZZ
    @given(seed=st.one_of(seeds, st.lists(st.one_of(st.none(), st.integers(-1, 9), scalar), max_size=3)),
           opts=st.one_of(options, st.builds(lambda o, m: {**(o if isinstance(o, dict) else {}), "reset_mask": m},
                                             options, values((N_VEC,)))))
    @example(seed=math.nan, opts=None)  # TypeError: 'float' object is not iterable
    @example(seed=[0, -1], opts=None)  # robot 0 reset, then gymnasium.error.Error for robot 1
    @example(seed=None, opts={"reset_mask": np.array([0.5, 0.0])})  # a float mask taken as bools
    @example(seed=None, opts=math.nan)  # TypeError
    def run(seed, opts):
        _reset_case(vector(), seed, opts, (N_VEC, OBS), tally)

    run()
    assert tally["accepted"] and tally["refused"], tally


# ------------------------------------------------------------------------------------------------
# set_command, push
# ------------------------------------------------------------------------------------------------
robots = st.one_of(st.integers(-3, N_VEC + 1), st.sampled_from([np.int64(1), True, 1.0, "0", None, [0]]))


def test_fuzz_set_command_and_push():
    tally: Counter = Counter()

    @settings(FUZZ, max_examples=40)
    @given(cmd=values((4,)), robot=robots, impulse=values((2,)) | values((3,)),
           duration=st.one_of(st.floats(0, 0.1), scalar))
    @example(cmd=[0.0, 0.0, 0.0, 1e300], robot=0, impulse=[1.0, 0.0], duration=0.01)  # an inf observation
    @example(cmd=np.array([-10**10, 0, 0, 0]), robot=1, impulse=np.full(3, 1e15j, dtype=object),
             duration=0.01)  # refusals of two-line messages
    def run(cmd, robot, impulse, duration):
        for vec in (False, True):
            env = vector() if vec else single()
            shape = (N_VEC, OBS) if vec else (OBS,)
            what: Any = {"robot": robot, "command": cmd} if vec else cmd
            robot_ok = not vec or (isinstance(robot, (int, np.integer)) and not isinstance(robot, bool)
                                   and 0 <= robot < N_VEC)
            ok = real_valid(cmd, (4,), MAX_COMMAND) and robot_ok
            allowed = (OddGymError, IndexError) if vec else (OddGymError,)  # IndexError: the robot (documented)
            zeros = np.zeros((N_VEC, 4)) if vec else np.zeros(4)
            with bounded(what), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    if vec:
                        env.set_command(robot, cmd)
                    else:
                        env.unwrapped.set_command(cmd)
                except Exception as exc:  # noqa: BLE001 - the point of the test
                    refusal(exc, allowed, what)
                    assert not ok, f"a valid command refused: {exc}"
                    tally["refused"] += 1
                else:
                    assert ok, f"an invalid command accepted: {what!r}"
                    tally["accepted"] += 1
                    row = check_step(env, zeros, shape, what)[0]
                    row = row[robot] if vec else row
                    assert np.array_equal(row[CMD], np.asarray(cmd, np.float32)), (what, row[CMD])
                what = {"robot": robot, "impulse": impulse, "duration": duration}
                try:
                    if vec:
                        env.unwrapped.push(robot, impulse, duration)
                    else:
                        env.unwrapped.push(impulse, duration)
                except Exception as exc:  # noqa: BLE001 - the point of the test
                    refusal(exc, allowed, what)
                else:
                    assert robot_ok and (real_valid(impulse, (2,)) or real_valid(impulse, (3,))), (
                        f"an invalid push accepted: {what}")
                    for _ in range(3):
                        check_step(env, zeros, shape, what)

    run()
    assert tally["accepted"] and tally["refused"], tally


# ------------------------------------------------------------------------------------------------
# gym.make / gym.make_vec keyword arguments
# ------------------------------------------------------------------------------------------------
CONFIG_KEYS = ["policy_dt", "physics_dt", "max_pitch", "slide_stop_tol", "init_pitch_max", "init_d_random",
               "reward_kind", "commands", "measured", "reward", "nosuch"]
number = st.one_of(st.sampled_from([0.0025, 0.005, 0.01, 0.0, -0.005, 0.3, 1.0, 10.0, 1e-9, 1e9, math.nan]),
                   st.floats(-1, 1), st.integers(-3, 3), scalar)
section = st.dictionaries(st.sampled_from(["xdot_max", "hold_min_s", "hold_max_s", "p_zero", "d_margin", "fall",
                                           "alive", "scale_xdot", "track_lin", "sigma_lin", "x"]), number, max_size=3)
configs = st.one_of(
    st.none(),
    st.tuples(st.just("from_dict"),  # the strict loader (what a YAML file goes through)
              st.dictionaries(st.sampled_from(CONFIG_KEYS), number | section, max_size=3)),
    st.tuples(st.just("replace"),  # from Python: EnvConfig(...)
              st.dictionaries(st.sampled_from(CONFIG_KEYS[:5]), number, max_size=2)),
    st.sampled_from([EnvConfig.v0(), EnvConfig(policy_dt=0.01), EnvConfig(physics_dt=0.001)]),
    scalar, st.dictionaries(st.sampled_from(CONFIG_KEYS), number, max_size=2),
)
PARAM_FIELDS = ["payload_mass", "wheel_radius", "d_min", "d_max", "max_current", "torque_constant",
                "noslip_iterations"]
NOISE_FIELDS = ["gyro_std", "imu_delay", "draw_wire_accuracy", "draw_wire_bias_share"]
KWARGS = {
    "config": configs,
    "params": st.one_of(st.none(), st.dictionaries(st.sampled_from(PARAM_FIELDS), number, min_size=1, max_size=2),
                        scalar),
    "contact": st.sampled_from(["virtual", "rollers", "Virtual", "", None, 1]),
    "action_mode": st.sampled_from(["speed", "current", "torque", None, 0]),
    "sensor_noise": st.one_of(st.none(), st.dictionaries(st.sampled_from(NOISE_FIELDS), number, min_size=1,
                                                         max_size=2), scalar),
    "render_mode": st.sampled_from([None, "rgb_array", "human", "ansi", "RGB_ARRAY"]),  # gym.make needs a str
    "width": st.one_of(st.sampled_from([64, 640, 0, -1, 10**9, 2.5, "64", None]), scalar),
    "height": st.one_of(st.sampled_from([48, 480, 0, -1, 10**9, 2.5, "48", None]), scalar),
    "solver": st.sampled_from([None, "v0", "v1", "v2", "", 1]),
    "nosuch": scalar,
}
VEC_KWARGS = {
    **{k: v for k, v in KWARGS.items() if k not in ("render_mode", "width", "height")},
    "num_envs": st.one_of(st.integers(-1, 3), st.sampled_from([2**16 + 1, 10**9, 2**70]),
                          scalar.filter(lambda v: not isinstance(v, int) or isinstance(v, bool))),
    "max_episode_steps": st.one_of(st.none(), st.integers(-1, 3000), scalar),
    "autoreset_mode": st.sampled_from(["NextStep", "SameStep", "Disabled", "x", 0, None]),
    "resample_steps": st.one_of(st.integers(-1, 10**6), scalar),
    "nthread": st.one_of(st.none(), st.integers(-1, 4), scalar),
}


def _build_kwargs(raw: dict[str, Any]) -> dict[str, Any]:
    """The drawn keyword arguments, configs and robots built (a refusal there is a refusal of the case)."""
    kw = dict(raw)
    cfg = kw.get("config")
    if isinstance(cfg, tuple):
        kw["config"] = EnvConfig.from_dict(cfg[1]) if cfg[0] == "from_dict" else EnvConfig().replace(**cfg[1])
    if isinstance(kw.get("params"), dict):
        kw["params"] = RobotParams().replace(**kw["params"])
    if isinstance(kw.get("sensor_noise"), dict):
        kw["sensor_noise"] = SensorNoise(**kw["sensor_noise"])
    return kw


def _documented(exc: BaseException) -> bool:
    """Python's own refusal of a keyword argument the entry point does not take (``gym.make`` passes them on)."""
    return isinstance(exc, TypeError) and "unexpected keyword argument" in str(exc)


def _make_or_refuse(make: Callable[[], Any], raw: Any, tally: Counter) -> Any:
    """``make()``, counted as made; or its exception checked as a refusal (or a documented library error), counted
    as refused, and None."""
    try:
        env = make()
    except Exception as exc:  # noqa: BLE001 - the point of the test
        if not _documented(exc):
            refusal(exc, (OddGymError, ValueError), raw)
        tally["refused"] += 1
        return None
    tally["made"] += 1
    return env


def test_fuzz_make_kwargs():
    tally: Counter = Counter()

    @settings(FUZZ, max_examples=40)
    @given(raw=st.fixed_dictionaries({}, optional=KWARGS))
    @example(raw={"config": math.nan})  # AttributeError: 'float' object has no attribute 'policy_dt'
    @example(raw={"params": math.nan})  # TypeError: 'float' object is not iterable
    @example(raw={"params": b"\x00\x00"})  # TypeError: params: expected RobotParams, got int
    @example(raw={"height": math.nan})  # ValueError: cannot convert float NaN to integer (int() of it)
    @example(raw={"width": 10**9, "render_mode": "rgb_array"})  # a 10**9 px wide frame accepted
    @example(raw={"config": ("replace", {"init_pitch_max": None})})  # TypeError: bad operand type for unary -
    @example(raw={"config": ("replace", {"init_pitch_max": math.nan})})  # OverflowError in rng.uniform
    @example(raw={"config": ("replace", {"slide_stop_tol": 0j})})  # numba TypingError
    @example(raw={"config": ("replace", {"physics_dt": ""})})  # TypeError: '<=' not supported
    @example(raw={"config": ("from_dict", {"init_pitch_max": -0.0})})  # ValueError: high - low < 0 (numpy)
    @example(raw={"config": ("from_dict", {"policy_dt": 1e300})})  # a hang (1e302 physics steps a step)
    @example(raw={"config": ("from_dict", {"policy_dt": 5e-324})})  # OverflowError
    @example(raw={"config": ("from_dict", {"policy_dt": 4.9e-102})})  # ValueError: Maximum allowed dimension
    @example(raw={"config": ("from_dict", {"measured": {"scale_xdot": 5e-324}})})  # a -inf reward
    @example(raw={"config": ("from_dict", {"commands": {"d_margin": 0.3}})})  # ValueError: high - low < 0
    @example(raw={"sensor_noise": {"imu_delay": 1e9}})  # a delay buffer of 10**11 samples
    def run(raw):
        with bounded(raw), warnings.catch_warnings(), pytest.MonkeyPatch.context() as mp:
            warnings.simplefilter("ignore")
            mp.delenv("DISPLAY", raising=False)  # render_mode="human": refused (no window opens)
            mp.delenv("WAYLAND_DISPLAY", raising=False)
            env = _make_or_refuse(lambda: gym.make("ODD-v1", **_build_kwargs(raw)), raw, tally)
            if env is None:
                return
            obs, _ = env.reset(seed=0)
            finite_obs(obs, (OBS,), raw)
            for _ in range(5):
                check_step(env, env.action_space.sample(), (OBS,), raw)
            if env.unwrapped.render_mode == "rgb_array":
                frame = env.render()
                assert frame.shape == (env.unwrapped._height, env.unwrapped._width, 3)
            env.close()

    run()
    assert tally["made"] and tally["refused"], tally


def test_fuzz_make_vec_kwargs():
    tally: Counter = Counter()

    @settings(FUZZ, max_examples=25)
    @given(raw=st.fixed_dictionaries({}, optional=VEC_KWARGS))
    @example(raw={"autoreset_mode": "x"})  # ValueError from enum.py, not the env's own
    @example(raw={"params": b"\x00\x00"})  # TypeError: params: expected RobotParams, got int
    @example(raw={"num_envs": 10**9})  # would build 10**9 robots
    def run(raw):
        raw = {"num_envs": 2, **raw}
        with bounded(raw), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = _make_or_refuse(lambda: gym.make_vec("ODD-v1", vectorization_mode="vector_entry_point",
                                                       **_build_kwargs(raw)), raw, tally)
            if env is None:
                return
            n = env.num_envs
            obs, _ = env.reset(seed=0)
            finite_obs(obs, (n, OBS), raw)
            for _ in range(3):
                check_step(env, env.action_space.sample(), (n, OBS), raw)
            env.close()

    run()
    assert tally["made"] and tally["refused"], tally
