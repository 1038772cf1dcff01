"""The one-way flow, by the imports themselves: robot parameters -> model -> env -> policy -> eval; on the robot
odd_gym's plain modules -> policies -> deploy, and the simulation side (simrobot) on top of deploy.

Every import of a project package (at module level or inside a function) is read from the source with ``ast``, so a
lazy import that breaks the layering fails here too. No package cycle is allowed, with no exception.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("odd_gym", "policies", "train", "eval", "deploy", "simrobot", "sysid")

#: What each package may import of the project's packages (itself always).
ALLOWED = {
    "odd_gym": set(),
    "policies": {"odd_gym"},
    "train": {"odd_gym", "policies"},
    "deploy": {"odd_gym", "policies"},  # the robot side: odd_gym's plain modules only (PLAIN below)
    "simrobot": {"odd_gym", "policies", "deploy"},  # the simulated robot behind the runtime's bus, and what runs it
    "sysid": {"odd_gym", "policies", "deploy", "simrobot"},
    "eval": set(PACKAGES) - {"eval"},  # the end of the flow
}

#: odd_gym's plain modules: numpy, PyYAML and the standard library only -- no numba, MuJoCo, Gymnasium or torch.
#: The robot side (deploy/) imports nothing else of odd_gym (the package itself loads nothing heavy on import: the
#: subprocess test below), and nothing else of odd_gym reaches it through them.
PLAIN = {"odd_gym.errors", "odd_gym.yamlio", "odd_gym.loader", "odd_gym.params", "odd_gym.layout",
         "odd_gym.conventions", "odd_gym.kinematics", "odd_gym.drive", "odd_gym.measurement", "odd_gym.config"}
HEAVY = ("mujoco", "numba", "gymnasium", "torch")


def _import_nodes(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, node
            if node.module.split(".")[0] in PACKAGES:  # "from odd_gym import layout" imports odd_gym.layout
                for a in node.names:
                    yield f"{node.module}.{a.name}", node


def _imports(path: Path) -> set[str]:
    return {name.split(".")[0] for name, _ in _import_nodes(path)} & set(PACKAGES)


def _module_file(name: str) -> Path | None:
    base = ROOT.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_lower_layers(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for dep in _imports(path) - ALLOWED[package] - {package}:
            bad.append(f"{path.relative_to(ROOT)} imports {dep}")
    assert not bad, "layering broken:\n" + "\n".join(bad)


def test_no_package_cycle():
    """The allowed imports form no cycle (a package never imports, directly or not, one that imports it)."""

    def reach(p: str, seen: set[str]) -> set[str]:
        for q in ALLOWED[p] - seen:
            seen.add(q)
            reach(q, seen)
        return seen

    cycles = [p for p in ALLOWED if p in reach(p, set())]
    assert not cycles, f"package cycles through {cycles}"


def test_deploy_imports_only_odd_gyms_plain_modules():
    bad = []
    for path in sorted((ROOT / "deploy").rglob("*.py")):
        for name, _ in _import_nodes(path):
            if name.startswith("odd_gym.") and _module_file(name) is not None and name not in PLAIN:
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "the robot side imports more than odd_gym's plain modules:\n" + "\n".join(bad)


@pytest.mark.parametrize("module", sorted(PLAIN))
def test_the_plain_modules_stay_plain(module):
    """A plain module imports only plain modules of odd_gym and none of the heavy packages (at any depth of the
    source: a lazy import counts)."""
    path = _module_file(module)
    assert path is not None, module
    bad = []
    for name, _ in _import_nodes(path):
        top = name.split(".")[0]
        if top in HEAVY:
            bad.append(name)
        elif name.startswith("odd_gym.") and _module_file(name) is not None and name not in PLAIN:
            bad.append(name)
    assert not bad, f"{module} imports {bad}"


def test_the_robot_side_loads_no_simulation_stack():
    """``import deploy`` (runtime, protocol, supervisor) loads neither MuJoCo, numba, Gymnasium nor torch -- nor does
    the package ``odd_gym`` on its way (its env ids register once Gymnasium is imported, not before)."""
    code = ("import deploy.runtime, deploy.protocol, deploy.supervisor; import sys; "
            "print(any(m in sys.modules for m in ('mujoco','numba','gymnasium','torch')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr


def test_the_runtime_modules_never_import_mujoco_or_torch():
    """No module of deploy/ names MuJoCo, numba, Gymnasium or torch, even lazily."""
    bad = []
    for path in sorted((ROOT / "deploy").rglob("*.py")):
        bad += [f"{path.relative_to(ROOT)}: {n}" for n, _ in _import_nodes(path) if n.split(".")[0] in HEAVY]
    assert not bad, bad


@pytest.mark.parametrize("code", [
    "import odd_gym, sys; assert 'gymnasium' not in sys.modules; import gymnasium as gym",
    "import gymnasium as gym; import odd_gym",
])
def test_import_odd_gym_registers_the_env_ids_whichever_comes_first(code):
    code += "; assert 'ODD-v0' in gym.registry and 'ODD-rollers-v0' in gym.registry; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stdout + out.stderr
