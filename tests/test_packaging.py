"""navplan installs as one `navplan` namespace: a non-editable wheel holds only `navplan.*` (no tests,
no data, no top-level `envs`), runs from any folder, and a user's project with its own `envs/` and
`rl/` folders still gets navplan's."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "data", "scoring", "sources", "envs", "policies", "rl", "selection", "evaluation")
SHADOWING = "raise ImportError('the user project\\'s own {name}/ was imported instead of navplan.{name}')\n"


def _user_project(folder: Path) -> Path:
    """A project folder with its own `envs/`, `rl/` and `data/` packages that fail loudly if imported."""
    for name in ("envs", "rl", "data"):
        (folder / name).mkdir(parents=True)
        (folder / name / "__init__.py").write_text(SHADOWING.format(name=name))
    return folder


MAKE_ENV = (
    "import gymnasium as gym, navplan.envs; env = gym.make('NavsimPlan-v0', config={'scene_limit': 2}); "
    "obs, info = env.reset(seed=0); print(navplan.envs.__file__); print(info['scene_token'])"
)


def test_the_wheel_holds_only_navplan_and_runs_from_another_folder(tmp_path):
    source = tmp_path / "source"  # the package's files only: the build never writes into the repository
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    for name in PACKAGES:
        shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--wheel-dir",
            str(wheels),
            str(source),
        ],
        check=True,
        capture_output=True,
    )
    wheel = next(wheels.glob("navplan-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names}
    assert tops == {"navplan", wheel.name.split("-py")[0] + ".dist-info"}, tops
    rooms = {f"navplan/{name}/__init__.py" for name in PACKAGES}
    rooms |= {
        f"navplan/{sub}/__init__.py"
        for sub in ("scoring/traffic", "scoring/simulation", "scoring/planning", "policies/backbones", "evaluation/cli")
    }
    assert rooms <= set(names), sorted(rooms - set(names))  # every room and its sub-packages install
    assert "navplan/sources/highway-1000.npz" in names  # HighwayPlan-v0's scenes ship with it

    venv = tmp_path / "venv"  # a new environment: navplan from the wheel, its dependencies from this one
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    # a path only: the editable finder there is not run
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--quiet",
            "--no-deps",
            "--no-index",
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    project = _user_project(tmp_path / "project")
    run = subprocess.run([str(python), "-c", MAKE_ENV], cwd=project, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    location, token = run.stdout.split()
    assert Path(location).is_relative_to(site) and token.startswith("synthetic-train-")


def test_a_project_with_its_own_envs_and_rl_folders_gets_navplans(tmp_path):
    project = _user_project(tmp_path)
    run = subprocess.run([sys.executable, "-c", MAKE_ENV], cwd=project, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    # -m puts the project folder first on sys.path, where a bare `import envs` or `import rl` would find the user's
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "navplan.evaluation.cli",
            "benchmark",
            "--policy",
            "constant_velocity",
            "--scenes",
            "synthetic-mini",
            "--limit",
            "2",
            "--out",
            "cv.parquet",
        ],
        cwd=project,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert (project / "cv.parquet").exists() and "2 scenes, 0 invalid" in run.stdout
