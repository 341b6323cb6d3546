"""A researcher's own planner on their own data: every form of policy and scene source that
`evaluate` / `navplan benchmark` accept gives the same rows; `check-data`, `--version`, and the
README's example, run verbatim."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap

import numpy as np
import pyarrow.parquet as pq
import pytest

from navplan.core.object_spec import UserCodeError
from navplan.envs.observation import ObservationConfig
from navplan.evaluation.benchmark import evaluate
from navplan.evaluation.cli.main import main
from navplan.evaluation.policy_spec import resolve_policy
from navplan.policies.base import Policy
from tests.conftest import AV2_ROOT, REPO, TINY_HEAD

USER_MODULE = '''
import numpy as np
from navplan.data.scene_source import SyntheticScenes
from navplan.policies.base import Policy


def slow_plans(obs_batch, fraction=0.9):
    speed = np.hypot(obs_batch["ego_status"][:, 4], obs_batch["ego_status"][:, 5])
    plans = np.zeros((len(speed), 8, 3))
    plans[:, :, 0] = fraction * speed[:, None] * 0.5 * np.arange(1, 9)
    return plans


class SlowPlanner(Policy):
    name = "slow_planner"

    def __init__(self, fraction=0.9):
        self.fraction = fraction

    def plan(self, obs_batch, scenes=None):
        return slow_plans(obs_batch, self.fraction)


def make_planner():
    return SlowPlanner()


def counted_planner():
    """A factory that notes the process building it in the file USERPLANNERS_BUILDS names."""
    import os

    with open(os.environ["USERPLANNERS_BUILDS"], "a") as builds:
        builds.write(f"{os.getpid()}\\n")
    return SlowPlanner()


planner = SlowPlanner()


class BevReader(Policy):
    observation_config = None  # set below: this policy asks for the BEV raster

    def plan(self, obs_batch, scenes=None):
        assert "bev" in obs_batch, "the benchmark must hand this policy the BEV raster it asks for"
        return slow_plans(obs_batch)


class FailsOnScene3(Policy):
    def plan(self, obs_batch, scenes=None):
        if np.any(np.isclose(obs_batch["ego_status"][:, 4], FAILING_SPEED)):
            raise RuntimeError("cannot plan this scene")
        return slow_plans(obs_batch)


def mini_scenes():
    return SyntheticScenes("synthetic-mini", limit=6)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """`userplanners`, an importable module of the user's own (also in spawned workers)."""
    from navplan.envs.scene_cache import scene_cache

    folder = tmp_path / "user"
    folder.mkdir()
    speed = float(scene_cache("synthetic-mini", {}, 6).get(3).observation["ego_status"][4])
    (folder / "userplanners.py").write_text(
        USER_MODULE + f"\nFAILING_SPEED = {speed!r}\n"
        "from navplan.envs.observation import ObservationConfig\nBevReader.observation_config = "
        "ObservationConfig(bev=True)\n"
    )
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("PYTHONPATH", str(folder))
    sys.modules.pop("userplanners", None)
    import userplanners

    return userplanners


def _scores(table) -> np.ndarray:
    return np.stack([table.column(c).to_numpy() for c in ("PDMS_v1", "NC_v1", "EP_v1", "EPDMS_v2")])


def test_every_form_of_policy_gives_the_same_rows(tmp_path, user_module):
    forms = {
        "object": user_module.SlowPlanner(),
        "callable": user_module.slow_plans,
        "class spec": "userplanners:SlowPlanner",
        "factory spec": "userplanners:make_planner",
        "module policy": "userplanners:planner",
        "function spec": "userplanners:slow_plans",
    }
    tables = {
        name: evaluate(form, "synthetic-mini", tmp_path / f"{i}.parquet", limit=6, progress=False)
        for i, (name, form) in enumerate(forms.items())
    }
    reference = _scores(tables["object"])
    assert all(tables["object"].column("valid").to_pylist())
    for name, table in tables.items():
        np.testing.assert_array_equal(_scores(table), reference, err_msg=name)
    faster = evaluate(
        "userplanners:SlowPlanner",
        "synthetic-mini",
        tmp_path / "kw.parquet",
        limit=6,
        progress=False,
        policy_kwargs={"fraction": 1.0},
    )
    constant = evaluate("constant_velocity", "synthetic-mini", tmp_path / "cv.parquet", limit=6, progress=False)
    # kwargs reach the class: fraction 1 is constant velocity
    np.testing.assert_allclose(_scores(faster), _scores(constant), atol=1e-6)


def test_a_spec_is_rebuilt_in_each_worker_and_batches_do_not_change_rows(tmp_path, user_module):
    one = evaluate(
        "userplanners:SlowPlanner", "synthetic-mini", tmp_path / "a.parquet", limit=36, progress=False, batch_size=1
    )
    two = evaluate(
        "userplanners:SlowPlanner",
        "synthetic-mini",
        tmp_path / "b.parquet",
        limit=36,
        progress=False,
        workers=2,
        batch_size=7,
    )
    np.testing.assert_array_equal(_scores(one), _scores(two))
    latency = pq.read_table(tmp_path / "b.latency.parquet")
    assert (
        set(latency.column("batch_size").to_pylist()) <= {7, 4}
        and np.isfinite(latency.column("latency_ms").to_numpy()).all()
    )


def test_a_factory_is_built_once_per_worker_not_per_chunk(tmp_path, user_module, monkeypatch):
    import os

    import navplan.evaluation.benchmark as benchmark

    builds = tmp_path / "builds.txt"
    monkeypatch.setenv("USERPLANNERS_BUILDS", str(builds))
    monkeypatch.setattr(benchmark, "CHUNK", 4)  # 6 chunks for 2 workers
    table = evaluate(
        "userplanners:counted_planner",
        "synthetic-mini",
        tmp_path / "c.parquet",
        limit=24,
        progress=False,
        workers=2,
        batch_size=4,
    )
    assert len(table) == 24 and all(table.column("valid").to_pylist())
    in_workers = [
        pid for pid in builds.read_text().split() if pid != str(os.getpid())
    ]  # the parent builds it once for its fingerprint
    assert len(in_workers) == 2 == len(set(in_workers)), in_workers


def test_the_policy_gets_the_observation_it_asks_for_and_a_failing_scene_is_isolated(tmp_path, user_module):
    table = evaluate("userplanners:BevReader", "synthetic-mini", tmp_path / "bev.parquet", limit=4, progress=False)
    assert all(table.column("valid").to_pylist()), table.column("error").to_pylist()
    assert resolve_policy("userplanners:BevReader").observation_config == ObservationConfig(bev=True)
    table = evaluate(
        "userplanners:FailsOnScene3", "synthetic-mini", tmp_path / "f.parquet", limit=6, progress=False, batch_size=6
    )
    assert table.column("valid").to_pylist() == [
        True,
        True,
        True,
        False,
        True,
        True,
    ]  # the batch replanned scene by scene
    assert table.column("error").to_pylist()[3] == "policy 'policy': plan() raised RuntimeError: cannot plan this scene"


def test_a_policy_with_the_wrong_shape_is_recorded_by_name(tmp_path):
    table = evaluate(
        lambda obs: np.zeros((len(obs["ego_status"]), 5, 3)),
        "synthetic-mini",
        tmp_path / "x.parquet",
        limit=2,
        progress=False,
    )
    assert not any(table.column("valid").to_pylist())
    assert "returned plans of shape (1, 5, 3), expected (1, 8, 3)" in table.column("error").to_pylist()[0]


def test_the_users_own_scene_source_by_spec_and_the_cli(tmp_path, user_module, capsys):
    mine = evaluate("constant_velocity", "userplanners:mini_scenes", tmp_path / "mine.parquet", progress=False)
    split = evaluate("constant_velocity", "synthetic-mini", tmp_path / "split.parquet", limit=6, progress=False)
    assert mine.column("token").to_pylist() == split.column("token").to_pylist()
    np.testing.assert_array_equal(_scores(mine), _scores(split))
    out = tmp_path / "cli.parquet"
    assert (
        main(
            [
                "benchmark",
                "--policy",
                "userplanners:SlowPlanner",
                "--policy-kwargs",
                '{"fraction": 1.0}',
                "--scenes",
                "userplanners:mini_scenes",
                "--out",
                str(out),
                "--batch-size",
                "4",
            ]
        )
        == 0
    )
    np.testing.assert_allclose(_scores(pq.read_table(out)), _scores(split), atol=1e-6)
    saved = json.loads((tmp_path / "cli.json").read_text())
    assert saved["all"]["scenes"] == 6 and saved["fingerprint"]["inputs"]["batch_size"] == 4
    assert "6 scenes, 0 invalid" in capsys.readouterr().out


def test_a_saved_planner_folder_and_a_policy_object_score_alike(tmp_path):
    from navplan.policies.planner import DiffusionPlanner
    from navplan.rl.imitation import make_planner

    make_planner("fast", "cpu", TINY_HEAD, False).save(tmp_path / "planner")
    folder = evaluate(str(tmp_path / "planner"), "synthetic-mini", tmp_path / "a.parquet", limit=4, progress=False)
    loaded = evaluate(
        DiffusionPlanner.load(tmp_path / "planner"), "synthetic-mini", tmp_path / "b.parquet", limit=4, progress=False
    )
    np.testing.assert_array_equal(_scores(folder), _scores(loaded))


def test_check_data_reports_what_a_folder_holds_and_names_the_first_failure(tmp_path, capsys):
    assert main(["check-data", "--scenes", str(AV2_ROOT), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["kind"] == "av2" and report["scenes"] == 47 and report["failed"] == 0
    assert {item["kind"] for item in report["items"]} == {"sensor_log", "scenario"}
    assert all(item["map"] for item in report["items"]) and all(
        item["windows"] == item["scenes"] for item in report["items"]
    )
    broken = tmp_path / "broken"
    for log in (AV2_ROOT / "sensor_logs").iterdir():  # one log without its map
        target = broken / "sensor_logs" / log.name
        target.mkdir(parents=True)
        for name in ("annotations.feather", "city_SE3_egovehicle.feather"):
            (target / name).symlink_to(log / name)
        if log.name.startswith("adcf"):
            (target / "map").symlink_to(log / "map")
    assert main(["check-data", "--scenes", str(broken)]) == 1
    text = capsys.readouterr().out
    assert "19 scenes would load; 1 of 2 items failed" in text
    assert re.search(r"first failure: 7fab2350-\S+: Av2Error: .*no map/log_map_archive_\*\.json", text)
    (tmp_path / "empty").mkdir()
    assert main(["check-data", "--scenes", str(tmp_path / "empty")]) == 1
    assert f"first failure: {tmp_path / 'empty'}: no data navplan reads" in capsys.readouterr().out


def test_check_data_of_navsim_logs_counts_scenes_and_names_missing_maps(tmp_path, capsys, monkeypatch):
    from tests.nuplan_fixtures import fixture_frames, fixture_world, write_log, write_map_root

    logs = tmp_path / "navsim_logs" / "test"
    frames = fixture_frames()
    write_log(logs / "no-route.pkl", frames)  # its one window's current frame has no route: NAVSIM's filter drops it
    frames[3]["roadblock_ids"] = ["1", "3", "2"]
    write_log(logs / "2021.05.12.22.00.38_veh-35_01008_01518.pkl", frames)
    maps = write_map_root(tmp_path / "maps", fixture_world())
    monkeypatch.delenv("NUPLAN_MAPS_ROOT", raising=False)
    assert main(["check-data", "--scenes", str(logs), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert (
        report["kind"] == "navsim"
        and [item["frames"] for item in report["items"]] == [16, 16]
        and report["scenes"] == 0
    )
    assert report["maps"]["missing"] and "NUPLAN_MAPS_ROOT" in report["first_failure"]
    assert main(["check-data", "--scenes", str(logs), "--maps", str(maps), "--json"]) == 0
    routed, unrouted = json.loads(capsys.readouterr().out)["items"]
    assert (routed["scenes"], routed["windows_without_route"]) == (1, 0) and (
        unrouted["scenes"],
        unrouted["windows_without_route"],
    ) == (0, 1)


def test_version_names_the_package_and_the_commit(capsys):
    assert main(["--version"]) == 0
    assert re.fullmatch(
        r"navplan \d+\.\d+\.\d+ \(commit ([0-9a-f]{40}(\+dirty\.[0-9a-f]{12})?|unknown)\)\n", capsys.readouterr().out
    )


def test_the_readme_score_your_planner_example_runs_verbatim(tmp_path):
    text = (REPO / "README.md").read_text()
    block = text.split("<!-- own-policy:start -->", 1)[1].split("<!-- own-policy:end -->", 1)[0]
    code = textwrap.dedent(block.split("```python", 1)[1].split("```", 1)[0])
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert re.fullmatch(r"PDMS 0\.\d{3} over 12 scenes\n", run.stdout)
    assert (tmp_path / "results" / "cautious.parquet").exists()


def test_policy_specs_are_refused_by_name(tmp_path, monkeypatch):
    from navplan.core.object_spec import ObjectSpecError, SpecError

    class Fine(Policy):
        def plan(self, obs_batch, scenes=None):
            return np.zeros((len(obs_batch["ego_status"]), 8, 3))

    with pytest.raises(SpecError, match="unknown policy 'nosuch'"):
        resolve_policy("nosuch")
    with pytest.raises(ObjectSpecError, match="cannot import module 'no_such_module'"):
        resolve_policy("no_such_module:Planner")
    with pytest.raises(ObjectSpecError, match="has no attribute 'Nope'"):
        resolve_policy("numpy:Nope")
    with pytest.raises(SpecError, match="takes none"):
        resolve_policy(Fine(), {"speed": 1})
    with pytest.raises(SpecError, match="could not be built with kwargs"):
        resolve_policy("navplan.policies.rule_based:ConstantVelocityPolicy", {"speed": 1})
    assert isinstance(resolve_policy(Fine), Fine)
    (tmp_path / "userspecs.py").write_text(
        textwrap.dedent("""
        import numpy as np

        def plans_of(*batches):  # takes the batch: a plan function, not a factory
            return np.zeros((len(batches[0]["ego_status"]), 8, 3))

        def broken_factory():
            raise TypeError("a bug inside the user's factory")
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert resolve_policy("userspecs:plans_of").plan({"ego_status": np.zeros((2, 8))}).shape == (2, 8, 3)
    with pytest.raises(UserCodeError, match="building it raised TypeError: a bug inside"):  # not blamed on kwargs
        resolve_policy("userspecs:broken_factory")


@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: `ray stop` ends them all
def test_the_benchmark_runs_its_chunks_as_ray_tasks(tmp_path, user_module):
    ray = pytest.importorskip("ray", reason="ray is part of the test extras")
    local = evaluate("userplanners:SlowPlanner", "synthetic-mini", tmp_path / "local.parquet", limit=36, progress=False)
    try:
        remote = evaluate(
            "userplanners:SlowPlanner",
            "synthetic-mini",
            tmp_path / "ray.parquet",
            limit=36,
            progress=False,
            ray_address="local",
        )
    finally:
        ray.shutdown()
    np.testing.assert_array_equal(_scores(remote), _scores(local))


def test_the_command_line_loads_torch_only_for_the_commands_that_need_it():
    """`navplan score`, `benchmark` of a rule-based policy, `check-data` work on an install without
    the torch extra: the parser builds only the chosen command's options."""
    code = (
        "import sys; from navplan.evaluation.cli.main import main; "
        "assert main(['score', '--help']) == 0 and main(['--help']) == 0; "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_train_scorer_learns_from_the_plans_of_any_two_policies_and_saves_a_loadable_scorer(tmp_path, capsys):
    from navplan.selection.scorer import TrajectoryScorer

    out = tmp_path / "scorer"
    arguments = ["train-scorer", "constant_velocity", "human", "--scenes", "synthetic-mini", "--eval-scenes"]
    arguments += ["synthetic-mini", "--limit", "6", "--epochs", "1", "--out", str(out)]
    assert main(arguments) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["train_scenes"] == 6 and report["out"] == str(out) and "meta_spearman" in report
    assert TrajectoryScorer.load(out).requires_scene  # with the forecast features, it reads the scenes
