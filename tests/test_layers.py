"""The one-way flow, by the imports themselves: robot parameters -> model -> env -> policy -> eval / deploy.

Every import of a project package (at module level or inside a function) is read from the source with ``ast``, so a
lazy import that breaks the layering fails here too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("odd_gym", "policies", "train", "eval", "deploy", "simrobot", "sysid")

#: What each package may import of the project's packages (itself always).
ALLOWED = {
    "odd_gym": set(),
    "policies": {"odd_gym"},
    "train": {"odd_gym", "policies"},
    "simrobot": {"odd_gym", "policies", "deploy"},  # the robot behind the runtime's bus, and the runtime to drive it
    "deploy": {"odd_gym", "policies", "simrobot"},  # simrobot only to start a simulated robot (--sim, fault suite)
    "sysid": {"odd_gym", "policies", "deploy", "simrobot"},
    "eval": set(PACKAGES),  # the end of the flow
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out & set(PACKAGES)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_lower_layers(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for dep in _imports(path) - ALLOWED[package] - {package}:
            bad.append(f"{path.relative_to(ROOT)} imports {dep}")
    assert not bad, "layering broken:\n" + "\n".join(bad)


def test_the_runtime_modules_never_import_mujoco_or_torch():
    """deploy/ starts a simulated robot through simrobot; none of its own modules imports MuJoCo or torch."""
    bad = []
    for path in sorted((ROOT / "deploy").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            bad += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in ("mujoco", "torch")]
    assert not bad, bad
