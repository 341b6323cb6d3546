"""The packages' dependencies point one way (envs <- policies <- selection; rl and evaluation on
top): a lower package that imports a higher one drags training code into every user of the env."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("envs", "policies", "selection", "rl", "evaluation")
ALLOWED = {
    "envs": {"envs"},
    "policies": {"envs", "policies"},
    "selection": {"envs", "policies", "selection"},
    "rl": {"envs", "policies", "rl"},
    "evaluation": set(PACKAGES),
}


def imported_packages(path: Path) -> set[str]:
    """The project packages a module imports, at top level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_the_packages_below_it(package):
    wrong = {str(path.relative_to(ROOT)): sorted(above) for path in sorted((ROOT / package).rglob("*.py"))
             if (above := imported_packages(path) - ALLOWED[package])}
    assert not wrong, f"{package} imports packages above it: {wrong}"
