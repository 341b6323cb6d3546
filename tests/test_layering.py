"""The packages' dependencies point one way (envs <- policies <- selection; rl and evaluation on
top; the studies in experiments/ above everything, imported by no library module), and every project import
goes through the installed `navplan` namespace: a lower package that
imports a higher one drags training code into every user of the env, and a bare `import envs` picks
up whatever `envs/` folder the user's working directory holds."""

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


def project_imports(source: str, path: Path) -> tuple[set[str], set[str]]:
    """(the project packages a module imports, at top level or inside functions; the bare imports of
    a project package that bypass the `navplan` namespace)."""
    package_parts = path.relative_to(ROOT).parent.parts  # e.g. ("envs", "data")
    found, bare = set(), set()
    for node in ast.walk(ast.parse(source, str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.ImportFrom):  # relative: resolve against the module's own package
            base = package_parts[: len(package_parts) - node.level + 1]
            names = [".".join(("navplan", *base, *([node.module] if node.module else [])))]
        for name in names:
            parts = name.split(".")
            if parts[0] == "navplan" and len(parts) > 1 and parts[1] in PACKAGES:
                found.add(parts[1])
            elif parts[0] in PACKAGES:
                bare.add(name)
            elif parts[0] == "experiments":  # the studies: on top of the library, imported by nothing in it
                found.add("experiments")
    return found, bare


def violations(package: str, files: dict[Path, str]) -> dict[str, list[str]]:
    wrong = {}
    for path, source in files.items():
        found, bare = project_imports(source, path)
        problems = [f"imports navplan.{p} (above it)" for p in sorted(found - ALLOWED[package])]
        problems += [f"bare import {name!r} (use navplan.{name})" for name in sorted(bare)]
        if problems:
            wrong[str(path.relative_to(ROOT))] = problems
    return wrong


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_the_packages_below_it_through_the_namespace(package):
    files = {path: path.read_text() for path in sorted((ROOT / package).rglob("*.py"))}
    assert files and not violations(package, files)


@pytest.mark.parametrize(
    "planted",
    [
        "from navplan.rl.refine import refine",
        "import navplan.selection.hybrid",
        "def f():\n    from navplan.evaluation import benchmark\n",
        "from ...rl import refine",  # envs/data -> envs -> navplan, then rl
        "from envs.scene import Scene",
        "from experiments.demo import run_pipeline",
        "def f():\n    import experiments.bench\n",
        "import policies",
    ],
)
def test_a_planted_upward_or_bare_import_is_caught(planted):
    path = ROOT / "envs" / "data" / "planted.py"
    assert list(violations("envs", {path: planted})) == ["envs/data/planted.py"], planted


def test_relative_imports_within_a_package_are_allowed():
    path = ROOT / "policies" / "backbones" / "planted.py"
    assert not violations(
        "policies", {path: "from ..base import Policy\nfrom . import image\nfrom ...envs.scene import Scene\n"}
    )


def test_the_studies_import_the_library_through_the_namespace():
    studies = sorted((ROOT / "experiments").glob("*.py"))
    assert len(studies) >= 10  # the studies, the benches and the demo live there
    for path in studies:
        found, bare = project_imports(path.read_text(), path)
        assert not bare, (path.name, bare)
