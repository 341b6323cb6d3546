"""The packages' dependencies point one way (core <- data <- scoring <- sources <- envs <- policies <-
selection; rl beside selection; evaluation on top of the library; the studies in experiments/ above
everything, imported by no library module), no module imports itself through others, and every project
import goes through the installed `navplan` namespace: a lower package that imports a higher one drags
training code into every user of the scorer, and a bare `import envs` picks up whatever `envs/` folder
the user's working directory holds."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("core", "data", "scoring", "sources", "envs", "policies")
PACKAGES = (*ORDER, "selection", "rl", "evaluation")
ALLOWED = {name: set(ORDER[: i + 1]) for i, name in enumerate(ORDER)}
ALLOWED |= {
    "selection": {*ORDER, "selection"},
    "rl": {*ORDER, "rl"},
    "evaluation": set(PACKAGES),
}


def project_imports(source: str, path: Path) -> tuple[set[str], set[str]]:
    """(the project packages a module imports, at top level or inside functions; the bare imports of
    a project package that bypass the `navplan` namespace)."""
    package_parts = path.relative_to(ROOT).parent.parts  # e.g. ("scoring", "traffic")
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
        "from navplan.sources.store import write_store",  # the scorer must not need the store
        "from navplan.envs.observation import ObservationConfig",
        "import navplan.selection.hybrid",
        "def f():\n    from navplan.evaluation import benchmark\n",
        "from ...envs import observation",  # scoring/traffic -> scoring -> navplan, then envs
        "from data.scene import Scene",
        "from experiments.demo import run_pipeline",
        "def f():\n    import experiments.bench\n",
        "import policies",
    ],
)
def test_a_planted_upward_or_bare_import_is_caught(planted):
    path = ROOT / "scoring" / "traffic" / "planted.py"
    assert list(violations("scoring", {path: planted})) == ["scoring/traffic/planted.py"], planted


@pytest.mark.parametrize(
    ("package", "allowed"),
    [
        ("core", "from navplan.core.atomic import atomic_path"),
        ("data", "from navplan.core.fingerprint import digest"),
        ("scoring", "from navplan.data.scene import Scene"),
        ("sources", "from navplan.scoring.scorer import score"),
        ("envs", "from navplan.sources.catalog import open_source"),
    ],
)
def test_each_room_may_import_the_rooms_below_it(package, allowed):
    assert not violations(package, {ROOT / package / "planted.py": allowed})


def test_relative_imports_within_a_package_are_allowed():
    path = ROOT / "policies" / "backbones" / "planted.py"
    assert not violations(
        "policies",
        {path: "from ..base import Policy\nfrom . import image\nfrom ...envs.scene_cache import SceneCache\n"},
    )


def library_modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            modules[".".join(("navplan", *(parts[:-1] if parts[-1] == "__init__" else parts)))] = path
    return modules


def module_imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The library modules a module imports anywhere in it (`from a import b` counts `a.b` where that
    is a module), relative imports resolved."""
    package = ("navplan", *path.relative_to(ROOT).parent.parts)
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join((*package[: len(package) - node.level + 1], *([base] if base else [])))
            names = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != "navplan":
                found.add(name)
    return found


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in graph[node]:
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while not group or group[-1] != node:
                group.append(stack.pop())
                on_stack.discard(group[-1])
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return groups


def test_no_library_module_imports_itself_through_others():
    modules = library_modules()
    graph = {name: module_imports(path, modules) - {name} for name, path in modules.items()}
    assert graph["navplan.scoring.scorer"] >= {"navplan.scoring.cache", "navplan.scoring.simulation.rollout"}
    assert not import_cycles(graph)


def test_a_cycle_is_found():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_studies_import_the_library_through_the_namespace():
    studies = sorted((ROOT / "experiments").glob("*.py"))
    assert len(studies) >= 10  # the studies, the benches and the demo live there
    for path in studies:
        found, bare = project_imports(path.read_text(), path)
        assert not bare, (path.name, bare)
