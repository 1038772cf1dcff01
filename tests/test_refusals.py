"""Issue 19 (outside deploy/ and simrobot/): every bad input is refused in one line (exit 2 for a CLI), before
anything is written, and nothing that was there is lost. One test per input class; the message each gives is
asserted, so a change of wording is a visible change of the interface."""

from __future__ import annotations

import copy
import json
import os
import pickle
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.wrappers import RecordVideo

import odd_gym  # noqa: F401  (registers ODD-v0)
from deploy.runtime import log_columns
from odd_gym.config import ConfigError, EnvConfig
from odd_gym.env import NoDisplayError, OddEnv, SnapshotWriteError
from odd_gym.errors import InvalidActionError, InvalidParamsError
from odd_gym.params import RobotParams
from odd_gym.randomization import Randomization, sample
from odd_gym.vector_env import OddVectorEnv
from odd_gym.yamlio import YamlError, load_file, load_text
from simrobot import run_virtual
from sysid.__main__ import main as sysid_main
from sysid.logs import LogError, read_log
from train import config as C

ROOT = Path(__file__).resolve().parent.parent


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and msg, msg
    return msg


# ------------------------------------------------------------------------------------------------
# The strict YAML reader (odd_gym/yamlio.py) and the robot parameters
# ------------------------------------------------------------------------------------------------
def test_yaml_duplicate_keys_are_refused_and_exponent_floats_are_floats(tmp_path):
    with pytest.raises(YamlError) as exc:
        load_text("a: 1\nb:\n  c: 2\n  c: 3\n", "f.yaml")
    assert one_line(exc) == "f.yaml: not valid YAML at line 4: duplicate key 'c' (first at line 3)"
    assert load_text("a: 2e-5\nb: 1E+3\nc: -3e2\nd: 1.5\ne: 7\nf: 1e5x\ng: 0.5e-2") == {
        "a": 2e-5, "b": 1000.0, "c": -300.0, "d": 1.5, "e": 7, "f": "1e5x", "g": 0.005}


def test_binary_yaml_is_one_line_not_a_unicode_error(tmp_path):
    f = tmp_path / "robot.yaml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(YamlError) as exc:
        load_file(f, "robot parameters file")
    assert one_line(exc).startswith(f"robot parameters file {f}: not a text file (byte 0x89 at offset 0")
    f.write_bytes(b"a: 1\x00\n")
    with pytest.raises(YamlError, match="NUL byte at offset 4"):
        load_file(f)
    with pytest.raises(InvalidParamsError) as exc2:
        RobotParams.from_yaml(f)
    assert "not a text file" in one_line(exc2)


def test_robot_yaml_duplicate_key_and_exponent_float(tmp_path):
    f = tmp_path / "robot.yaml"
    f.write_text("base: default\npayload_mass: 4.0\npayload_mass: 5.0\n")
    with pytest.raises(InvalidParamsError) as exc:
        RobotParams.from_yaml(f)
    assert "duplicate key 'payload_mass' (first at line 2)" in one_line(exc)
    f.write_text("base: default\nrotor_inertia: 2e-5\n")  # PyYAML alone reads '2e-5' as a string
    assert RobotParams.from_yaml(f).rotor_inertia == 2e-5


@pytest.mark.parametrize("change, message", [
    (dict(group_com_height=-0.5), "group_com_height -0.5 m must lie between the floor (-wheel_radius = -0.0763 m) "
                                  "and the payload it carries (payload_com_height = 0.32 m)"),
    (dict(group_com_height=1000.0), "group_com_height 1000.0 m must lie between the floor"),
    (dict(payload_com_height=1000.0), "cannot hold the robot at 0.6 rad of tilt"),
    (dict(payload_mass=60.0), "cannot hold the robot at 0.6 rad of tilt"),
    (dict(max_current=1.0), "the four motors at the current limit (1.2 N m"),
    (dict(wheel_inertia=0.5), "wheel_inertia 0.5 kg m^2 exceeds wheel_mass x wheel_radius^2"),
])
def test_implausible_robot_parameters_are_refused(tmp_path, change, message):
    with pytest.raises(InvalidParamsError) as exc:
        RobotParams().replace(**change)
    assert message in one_line(exc)
    key, value = next(iter(change.items()))
    f = tmp_path / "robot.yaml"
    f.write_text(f"base: default\n{key}: {value}\n")  # the same from a file
    with pytest.raises(InvalidParamsError, match="invalid robot parameters"):
        RobotParams.from_yaml(f)


def test_the_shipped_and_benchmark_robots_are_plausible():
    RobotParams.default(), RobotParams.realistic()
    for seed in range(30):  # the benchmark's randomised robots stay within the bounds
        sample(seed, Randomization(), RobotParams.default())


def test_env_config_yaml_refuses_empty_duplicate_and_binary(tmp_path):
    f = tmp_path / "env.yaml"
    f.write_text("# nothing\n")
    with pytest.raises(ConfigError) as exc:
        EnvConfig.from_yaml(f)
    assert one_line(exc) == f"env config file {f} is empty: name the fields that differ from the defaults"
    f.write_text("max_pitch: 0.5\nmax_pitch: 0.4\n")
    with pytest.raises(ConfigError, match="duplicate key 'max_pitch'"):
        EnvConfig.from_yaml(f)
    f.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="not a text file"):
        EnvConfig.from_yaml(f)
    f.write_text("policy_dt: 5e-3\n")
    assert EnvConfig.from_yaml(f).policy_dt == 0.005


# ------------------------------------------------------------------------------------------------
# The env
# ------------------------------------------------------------------------------------------------
def _env(**kw):
    env = OddEnv(**kw)
    env.reset(seed=0, options={"pitch": 0.0, "yaw": 0.0, "command": np.zeros(4)})
    return env


def test_complex_actions_commands_and_pushes_are_refused():
    env = _env()
    t0 = env.task.time[0]
    with pytest.raises(InvalidActionError) as exc:
        env.step(np.array([0.1 + 0.5j, 0, 0, 0]))
    assert one_line(exc).endswith("(complex)")
    assert env.task.time[0] == t0  # nothing stepped
    with pytest.raises(InvalidActionError, match="must be 4 finite numbers"):
        env.set_command(np.array([0.3 + 1j, 0, 0, 0]))
    with pytest.raises(InvalidActionError, match="real numbers, got complex"):
        env.push(np.array([1j, 0]))
    with pytest.raises(InvalidActionError, match="push duration must lie in"):
        env.push([1.0, 0.0], duration=float("inf"))
    venv = OddVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(InvalidActionError, match="real numbers"):
        venv.step(np.zeros((2, 4), dtype=complex))


def test_vector_env_robot_index_and_num_envs_are_checked():
    venv = OddVectorEnv(2)
    venv.reset(seed=0)
    before = venv.command
    for bad in (-1, 2, 1.0, True, "0"):
        with pytest.raises(IndexError) as exc:
            venv.set_command(bad, [0.1, 0, 0, 0])
        assert one_line(exc) == f"robot must be a whole number in [0, 2), got {bad!r}"
        with pytest.raises(IndexError):
            venv.push(bad, [1.0, 0.0])
    assert np.array_equal(venv.command, before)  # the last robot was not addressed
    venv.set_command(np.int64(1), [0.1, 0, 0, 0])
    for bad in (2.5, 2.0, True, "2", 0):
        with pytest.raises(ValueError) as exc2:
            gym.make_vec("ODD-v0", num_envs=bad, vectorization_mode="vector_entry_point")
        assert one_line(exc2) == f"num_envs must be a whole number >= 1, got {bad!r}"


def test_an_absurd_push_is_refused_and_a_blow_up_ends_the_episode():
    env = _env()
    with pytest.raises(InvalidActionError) as exc:
        env.push([1e9, 0.0])
    assert one_line(exc).startswith("push impulse 1e+09 N s exceeds 102 N s")
    env.push([20.0, 0.0])  # the benchmark's largest push is accepted
    # a force the solver cannot integrate: MuJoCo resets the simulation; the env ends the episode, reward 0
    env = _env()
    env.data.xfrc_applied[env.index.platform_body, 0] = 1e12
    with pytest.warns(UserWarning, match="became unstable"):
        _, reward, terminated, _, info = env.step(np.zeros(4))
    assert terminated and reward == 0.0 and info["diverged"]
    _, reward, terminated, _, _ = env.step(np.zeros(4))  # stepping on stays terminated, earns nothing
    assert terminated and reward == 0.0
    env.reset(seed=1)
    assert not env.step(np.zeros(4))[2]  # a reset clears it
    venv = OddVectorEnv(2, autoreset_mode="SameStep")
    venv.reset(seed=0)
    venv.task.plant.backend.xfrc_applied[1, env.index.platform_body, 0] = 1e12
    _, rewards, terminated, _, infos = venv.step(np.zeros((2, 4)))
    assert terminated.tolist() == [False, True] and rewards[1] == 0.0 and infos["diverged"].tolist() == [False, True]


def test_the_env_pickles_and_deep_copies_and_continues_bit_for_bit():
    env = _env()
    for _ in range(5):
        env.step(np.full(4, 0.1))
    env.render_mode = None
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-0.3, 0.3, 4)
        ref = env.step(a)
        for c in copies:
            out = c.step(a)
            assert np.array_equal(out[0], ref[0]) and out[1] == ref[1]
    wrapped = gym.make("ODD-v0")
    wrapped.reset(seed=0)
    assert np.array_equal(copy.deepcopy(wrapped).step(np.zeros(4))[0], wrapped.step(np.zeros(4))[0])


def test_render_human_without_a_display_is_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(NoDisplayError) as exc:
        gym.make("ODD-v0", render_mode="human")
    assert one_line(exc).startswith('render_mode="human" needs a display (neither DISPLAY nor WAYLAND_DISPLAY')


def test_writes_to_the_data_snapshot_act_or_raise():
    pushed, free = _env(), _env()
    body = pushed.index.platform_body
    for k in range(40):  # 60 N for 0.1 s, the usual Gymnasium way (issue 22 item 1: it used to do nothing)
        if k < 20:
            pushed.unwrapped.data.xfrc_applied[body, 0] = 60.0
        elif k == 20:
            pushed.unwrapped.data.xfrc_applied[body] = 0.0
        vp = pushed.step(np.zeros(4))[4]["body_velocity"][0]
        vf = free.step(np.zeros(4))[4]["body_velocity"][0]
    assert vp > 0.1 and abs(vf) < 0.01
    d = pushed.data
    d.qpos[0] += 1.0
    with pytest.raises(SnapshotWriteError) as exc:
        pushed.step(np.zeros(4))
    msg = one_line(exc)
    assert "writes to qpos cannot act on the simulation" in msg and "env.unwrapped.push(impulse_Ns)" in msg
    pushed.step(np.zeros(4))  # refused once; the env goes on (the write was not applied)
    d = pushed.data  # MuJoCo's functions that fill derived fields are fine
    mujoco.mj_subtreeVel(pushed.model, d)
    pushed.step(np.zeros(4))


def test_render_fps_is_the_policy_rate():
    env = gym.make("ODD-v0", config=EnvConfig(policy_dt=0.01))
    assert env.metadata["render_fps"] == 100
    assert gym.make("ODD-v0").metadata["render_fps"] == 200


# ------------------------------------------------------------------------------------------------
# Training (train.ppo): refused before a run folder exists; resume falls back or refuses, meta.json intact
# ------------------------------------------------------------------------------------------------
@pytest.fixture()
def ppo_main():
    pytest.importorskip("stable_baselines3")
    from train.ppo import main  # noqa: PLC0415 (SB3 loads torch: after the importorskip)

    return main


@pytest.mark.parametrize("content, message", [
    (b"\x80\x04\x95\x00binary", "not a text file (byte 0x80 at offset 0"),
    (b"algo: ppo\n  seed: [1\n", "not valid YAML at line"),
    (b"", "is empty (or only comments): refused rather than starting a 3,000,000-step run"),
    (b"# all comments\n", "is empty (or only comments)"),
    (b"algo: ppo\nseed: 1\n", "names no total_timesteps: refused rather than starting a 3,000,000-step run"),
    (b"algo: ppo\nalgo: sac\ntotal_timesteps: 10\n", "duplicate key 'algo'"),
])
def test_a_bad_training_config_is_one_line_and_makes_no_folder(ppo_main, tmp_path, capsys, content, message):
    cfg = tmp_path / "c.yaml"
    cfg.write_bytes(content)
    out = tmp_path / "run"
    assert ppo_main(["--config", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err and err.startswith("train.ppo: training config"), err
    assert not out.exists()


@pytest.mark.parametrize("override, message", [
    ("ppo.learning_rate=-1", "ppo: learning_rate must be > 0, got -1.0"),
    ("ppo.gamma=1.5", "ppo: gamma must lie in (0, 1], got 1.5"),
    ("ppo.batch_size=1", "ppo: batch_size must be >= 2"),
    ("ppo.learning_rate=.nan", "--set ppo.learning_rate=.nan: ppo.learning_rate: expected a finite number, "
                               "got float nan"),
    ("sac.tau=0", "sac: tau must be > 0"),
])
def test_bad_algorithm_settings_are_refused_before_anything_is_built(ppo_main, tmp_path, capsys, override, message):
    out = tmp_path / "run"
    config = "sac" if override.startswith("sac") else "ppo"
    assert ppo_main(["--config", str(ROOT / f"train/configs/{config}.yaml"), "--out", str(out),
                     "--set", override]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"train.ppo: {message}" or message in err, err
    assert "\n" not in err and not out.exists()
    assert C.load(ROOT / "train/configs/ppo.yaml", ["ppo.learning_rate=2e-5"]).ppo.learning_rate == 2e-5


def _fake_run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    C.dump(C.load(ROOT / "train/configs/ppo.yaml"), run / "config.yaml")
    return run


def test_resume_with_only_damaged_checkpoints_refuses_and_changes_nothing(ppo_main, tmp_path, capsys):
    run = _fake_run(tmp_path)
    meta = json.dumps({"seed": 1, "resumed": []})
    (run / "meta.json").write_text(meta)
    (run / "checkpoints" / "model_1024.zip").write_bytes(b"PK\x03\x04 cut")
    (run / "checkpoints" / "vecnormalize_1024.pkl").write_bytes(b"\x80")
    before = sorted(p.name for p in run.rglob("*"))
    assert ppo_main(["--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"train.ppo: --resume {run}: no intact checkpoint (1 damaged: "
                                              "model_1024.zip: not a readable zip"), err
    assert (run / "meta.json").read_text() == meta  # a failed resume appends nothing
    assert sorted(p.name for p in run.rglob("*")) == before


def test_the_newest_intact_checkpoint_is_chosen(tmp_path):
    from train import checkpoints  # noqa: PLC0415 (SB3 loads torch: the other refusals run without it)

    d = tmp_path / "checkpoints"
    d.mkdir()
    with zipfile.ZipFile(d / "model_1024.zip", "w") as z:
        z.writestr("data", "{}")
    (d / "vecnormalize_1024.pkl").write_bytes(pickle.dumps({"obs_rms": None}))
    good = (d / "model_1024.zip").read_bytes()
    (d / "model_2048.zip").write_bytes(good[: len(good) // 2])  # cut short
    (d / "vecnormalize_2048.pkl").write_bytes(pickle.dumps({}))
    (d / "model_3072.zip").write_bytes(good)  # intact model, its statistics missing
    ckpt, notes = checkpoints.latest_intact(tmp_path)
    assert ckpt == d / "model_1024.zip"
    assert notes[0] == "vecnormalize_3072.pkl is missing" and notes[1].startswith("model_2048.zip: not a readable")
    assert checkpoints.latest_intact(tmp_path / "none") == (None, [])


@pytest.mark.parametrize("content", [None, b'{"seed": 1, "resu', b"[1, 2]"])
def test_a_lost_or_cut_meta_json_is_rebuilt_and_kept(tmp_path, content):
    pytest.importorskip("stable_baselines3")
    from train.ppo import _commit_resume, read_meta  # noqa: PLC0415 (SB3 loads torch: after the importorskip)

    run = _fake_run(tmp_path)
    if content is not None:
        (run / "meta.json").write_bytes(content)
    cfg = C.load_run(run)
    meta, note = read_meta(run, cfg)
    assert note is not None and "\n" not in note and "rebuilt from config.yaml" in note
    assert meta["seed"] == cfg.seed and "rebuilt" in meta
    meta["_broken"] = True
    _commit_resume(run, meta)
    assert json.loads((run / "meta.json").read_text())["seed"] == cfg.seed
    if content is not None:
        assert (run / "meta.json.broken").read_bytes() == content  # nothing lost


# ------------------------------------------------------------------------------------------------
# System identification (python -m sysid fit): the logs
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stand_log(tmp_path_factory) -> Path:
    """A real runtime log of the ``stand`` excitation run on the simulated robot (2.5 s)."""
    path = tmp_path_factory.mktemp("sysid") / "stand.csv"
    res, *_ = run_virtual(2.5, policy="excite:stand", seed=7, log_path=str(path))
    assert not res.fault
    return path


def _sysid(argv: list[str], capsys) -> tuple[int, str]:
    rc = sysid_main(argv)
    return rc, capsys.readouterr().err.strip()


def test_sysid_tolerates_a_cut_last_line_and_refuses_a_bad_earlier_one(stand_log, tmp_path):
    text = stand_log.read_text()
    whole = read_log(stand_log, "stand")
    assert whole.notes == []
    cut = tmp_path / "cut.csv"
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    cut.write_text(text.rstrip("\n")[: -len(last) // 2])  # killed while writing the last row
    log = read_log(cut, "stand")
    assert len(log.notes) == 1 and "\n" not in log.notes[0]
    assert log.notes[0].startswith(f"{cut}: its last line ({text.count(chr(10))}) is cut (")
    assert len(log.t_c) >= len(whole.t_c) - 5  # one row less, nothing else lost
    lines = text.splitlines()
    lines[len(lines) // 2] = lines[len(lines) // 2][:10]
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError) as exc:
        read_log(broken, "stand")
    assert one_line(exc) == (f"{broken}: line {len(lines) // 2 + 1} is not a log row "
                             f"({lines[len(lines) // 2].count(',') + 1} fields, the header has "
                             f"{lines[0].count(',') + 1})")


def test_sysid_refuses_a_run_that_faulted_and_fell(stand_log, tmp_path, capsys):
    cols = log_columns()
    lines = stand_log.read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for r in rows[-300:]:  # the last 0.3 s: a tilt fault latched (the robot fell)
        r[cols.index("state")], r[cols.index("fault")] = "3", "20"
    fell = tmp_path / "fell.csv"
    fell.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    rc, err = _sysid(["fit", "--log", f"stand={fell}", "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and "\n" not in err
    assert err.startswith(f"error: {fell}: the run faulted (tilt, code 20) ") and "fell or was stopped" in err
    assert not (tmp_path / "out").exists()


def test_sysid_refuses_a_log_in_the_wrong_role_and_the_same_log_twice(stand_log, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _sysid(["fit", "--log", f"x_moves={stand_log}", "--out", str(out)], capsys)
    assert rc == 2 and "\n" not in err
    assert re.fullmatch(rf"error: {re.escape(str(stand_log))}: not a x_moves log: it reproduces \d+% of the x_moves "
                        rf"schedule \(need 25%\); it looks like a stand run: give it as --log stand=.*", err), err
    rc, err = _sysid(["fit", "--log", f"wheels_off={stand_log}", "--out", str(out)], capsys)
    assert rc == 2 and "not a wheels_off log" in err
    twin = tmp_path / "twin.csv"
    twin.write_bytes(stand_log.read_bytes())
    for second in (f"d_moves={twin}", f"stand={stand_log}"):
        rc, err = _sysid(["fit", "--log", f"stand={stand_log}", "--log", second, "--out", str(out)], capsys)
        assert rc == 2 and err == (f"error: --log {second}: the same log as --log stand={stand_log} (identical "
                                   "content): each run once")
    assert not out.exists()


@pytest.mark.integration
def test_resume_falls_back_to_the_last_intact_checkpoint_and_rebuilds_meta(tmp_path):
    """A real tiny run; then its newest checkpoint is cut and its meta.json lost: the resume continues from the
    previous checkpoint, says so in one line each, and keeps what it replaced."""
    pytest.importorskip("stable_baselines3")
    env = dict(os.environ, MUJOCO_GL="osmesa", OMP_NUM_THREADS="1")
    tiny = ["n_envs=4", "ppo.n_steps=64", "ppo.batch_size=128", "ppo.n_epochs=1",
            "policy.hidden=[16,16]", "ppo.vf_hidden=[16,16]", "eval_every=0", "progress=false",
            "total_timesteps=1024", "checkpoint_every=512"]
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "train.ppo", "--config", str(ROOT / "train/configs/ppo.yaml"), "--out",
                        str(out), "--no-final-eval", "--set", *tiny], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    newest = out / "checkpoints" / "model_1024.zip"
    newest.write_bytes(newest.read_bytes()[:1000])
    (out / "meta.json").unlink()
    r = subprocess.run([sys.executable, "-m", "train.ppo", "--resume", str(out), "--no-final-eval"], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "train.ppo: skipping a damaged checkpoint: model_1024.zip: not a readable zip" in r.stderr
    assert "meta.json was missing: rebuilt from config.yaml" in r.stderr
    assert "from model_512.zip (512 steps" in r.stderr
    meta = json.loads((out / "meta.json").read_text())
    assert len(meta["resumed"]) == 1 and meta["timesteps"] >= 1024 and "rebuilt" in meta


# ------------------------------------------------------------------------------------------------
# Fuzz: random bytes for the YAML loaders, random actions for the env (no traceback but the refusal)
# ------------------------------------------------------------------------------------------------
def test_random_bytes_are_a_value_or_one_yaml_line(tmp_path):
    rng = np.random.default_rng(19)
    f = tmp_path / "f.yaml"
    samples = [rng.bytes(int(rng.integers(0, 200))) for _ in range(150)]
    # mostly-text ones too: printable characters with YAML's punctuation
    alphabet = np.frombuffer(b"ab:-[]{},&*!|>'\"%@` \n\t#0123456789.e", dtype=np.uint8)
    samples += [bytes(rng.choice(alphabet, int(rng.integers(1, 120))).tolist()) for _ in range(300)]
    for data in samples:
        f.write_bytes(data)
        try:
            load_file(f)
        except YamlError as exc:
            assert "\n" not in str(exc) and str(exc).startswith(f"YAML file {f}: ")
        for loader, error in ((RobotParams.from_yaml, InvalidParamsError), (EnvConfig.from_yaml, ConfigError)):
            try:
                loader(f)
            except error as exc:
                assert "\n" not in str(exc)


def test_random_actions_step_or_are_refused():
    env = _env()
    rng = np.random.default_rng(22)
    makers = [
        lambda: rng.normal(0, 3, 4), lambda: rng.normal(0, 1, int(rng.integers(0, 7))),
        lambda: rng.normal(0, 1, (2, 2)), lambda: np.array([np.nan, 0, 0, 0]), lambda: np.array([np.inf] * 4),
        lambda: rng.normal(0, 1, 4).astype(np.float32), lambda: rng.integers(-3, 3, 4), lambda: [0.1, "x", 0, 0],
        lambda: rng.normal(0, 1, 4) + 1j, lambda: None, lambda: {"a": 1}, lambda: [[0.1] * 4],
    ]
    for _ in range(200):
        a = makers[int(rng.integers(len(makers)))]()
        try:
            _, r, term, trunc, _ = env.step(a)
        except InvalidActionError as exc:
            assert "\n" not in str(exc)
            continue
        assert np.isfinite(r)
        if term:
            env.reset(seed=int(rng.integers(100)))


@pytest.mark.integration  # renders and encodes a video, ~3 s
def test_record_video_writes_one_frame_per_policy_step(tmp_path):
    pytest.importorskip("moviepy")
    env = RecordVideo(gym.make("ODD-v0", render_mode="rgb_array", width=64, height=48), str(tmp_path),
                      episode_trigger=lambda e: True)
    env.reset(seed=0)
    calls = 0
    inner = env.env.unwrapped
    original = inner.render

    def counting():
        nonlocal calls
        calls += 1
        return original()

    inner.render = counting
    for _ in range(5):
        env.step(np.zeros(4))
    env.close()
    assert calls == 5 and list(tmp_path.glob("*.mp4"))
    assert env.metadata["render_fps"] == 200
