"""The package as a user meets it: env ids, what ``import odd_gym`` loads, the project files, the installed data."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

import odd_gym
import policies
from odd_gym import RobotParams
from odd_gym.config import EnvConfig
from odd_gym.errors import PolicyMismatchError
from policies import learned

ROOT = Path(__file__).resolve().parent.parent
tomllib = pytest.importorskip("tomllib")  # Python >= 3.11


def test_env_ids_are_registered_with_their_contact_model():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mujoco")
    from odd_gym.model import solver_settings  # noqa: PLC0415 (MuJoCo: after the importorskip)

    v0 = EnvConfig.v0()
    assert odd_gym.ENV_IDS == {"ODD-v1": {}, "ODD-rollers-v1": {"contact": "rollers"},
                               "ODD-v0": {"solver": "v0", "config": v0},
                               "ODD-rollers-v0": {"contact": "rollers", "solver": "v0", "config": v0}}
    for env_id, contact in (("ODD-v1", "virtual"), ("ODD-rollers-v1", "rollers"), ("ODD-v0", "virtual"),
                            ("ODD-rollers-v0", "rollers")):
        env = gym.make(env_id)
        try:
            assert env.unwrapped.contact == contact
            assert env.unwrapped.solver == solver_settings(odd_gym.ENV_IDS[env_id].get("solver"), contact)
            assert env.unwrapped.task.config.reward_kind == ("kernels" if env_id.endswith("v0") else "measured")
            assert env.spec.max_episode_steps == 2000
            # the rollers model steps at 0.5 ms, the virtual one at 2.5 ms (README's env table)
            assert env.unwrapped.physics_dt == pytest.approx(0.0005 if contact == "rollers" else 0.0025)
            obs, _ = env.reset(seed=0)
            obs, *_ = env.step(env.action_space.sample() * 0)
            assert obs.shape == (22,)
        finally:
            env.close()
        venv = gym.make_vec(env_id, num_envs=2)
        try:
            assert venv.contact == contact and venv.num_envs == 2
            assert venv.solver == env.unwrapped.solver
        finally:
            venv.close()


def test_oddenv_is_importable_from_the_package_but_loads_mujoco_only_then():
    code = ("import sys, odd_gym\n"
            "assert 'mujoco' not in sys.modules, 'import odd_gym loaded MuJoCo'\n"
            "from odd_gym import OddEnv\n"
            "assert 'mujoco' in sys.modules and OddEnv.__name__ == 'OddEnv'\n"
            "assert 'OddEnv' in odd_gym.__all__\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_learned_policy_loads_on_robotparams_constructed_in_python():
    """Issue 13: the shipped policy was refused on an env built with ``params=RobotParams()``."""
    pol = policies.make("learned", SimpleNamespace(params=RobotParams(), dt=0.005))
    assert pol.dt == 0.005


def test_policy_files_of_0_1_0_still_load(tmp_path):
    """0.1.0 recorded the digest of the exact float text (RobotParams.legacy_digest): such a file loads on the
    robot it was made for and is refused on another."""
    meta = json.loads(learned.metadata_path(learned.SHIPPED_PATH).read_text())
    meta["params_digest"] = "1e41ba5ee318a7c4"  # what 0.1.0 wrote for the default robot
    shutil.copy(learned.SHIPPED_PATH, tmp_path / "old.onnx")
    (tmp_path / "old.json").write_text(json.dumps(meta))
    learned.load(tmp_path / "old.onnx", RobotParams.default(), 0.005)
    with pytest.raises(PolicyMismatchError, match="robot parameters"):
        learned.load(tmp_path / "old.onnx", RobotParams.default().replace(payload_mass=3.0), 0.005)


def test_one_version_number():
    """``odd_gym.__version__`` is the version: pyproject derives it (setuptools' ``attr``), CITATION.cff and the
    CHANGELOG's newest release repeat it."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"] and "version" in pyproject["project"]["dynamic"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "odd_gym.__version__"}
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\]", (ROOT / "CHANGELOG.md").read_text(), flags=re.MULTILINE)
    assert releases and releases[0] == odd_gym.__version__, releases
    assert yaml.safe_load((ROOT / "CITATION.cff").read_text())["version"] == odd_gym.__version__


def test_project_files():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lic = (ROOT / "LICENSE").read_text()
    assert meta["license"] == "MIT" and lic.startswith("MIT License") and "ODD Gym developers" in lic
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text()
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    for key in ("message", "title", "authors"):
        assert cff[key], key
    paper = cff["preferred-citation"]
    assert paper["title"].startswith("ODD: Omni Differential Drive")
    assert [a["family-names"] for a in paper["authors"]] == ["Zhao", "Xie", "Meng"]


def test_package_data_covers_every_data_file():
    """Every non-Python file a package reads at run time is in pyproject's package-data."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for pkg, files in {"odd_gym": ["data/robot_default.yaml"],
                       "policies": ["pid_gains.yaml", "shipped/learned.onnx", "shipped/learned.json",
                                    "shipped/residual.onnx", "shipped/residual.json"],
                       "deploy": ["odd.dbc"],
                       "train": ["configs/ppo.yaml", "configs/sac.yaml", "configs/e2e.yaml"]}.items():
        for f in files:
            assert (ROOT / pkg / f).is_file(), f"{pkg}/{f}"
            assert any(Path(f).match(g) for g in data.get(pkg, [])), f"{pkg}/{f} not in package-data"


@pytest.mark.slow
def test_wheel_contains_the_training_configs(tmp_path):
    """Build the wheel (no network: the installed setuptools) from a copy of the tree and look inside."""
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "mutants", "build", "out", "runs",
                                                             "*.egg-info", "__pycache__", ".hypothesis", "reports"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w",
                        str(tmp_path), str(src)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = tmp_path.glob("odd_gym-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("train/configs/ppo.yaml", "train/configs/sac.yaml", "train/configs/e2e.yaml",
              "odd_gym/data/robot_default.yaml", "policies/shipped/learned.onnx", "policies/shipped/residual.onnx",
              "policies/onnx_reader.py", "deploy/odd.dbc"):
        assert f in names, f
    assert any(n.endswith("licenses/LICENSE") for n in names)
