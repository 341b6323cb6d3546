"""Resumable outputs never mix runs: benchmark parts, scene-store parts and training runs carry the
fingerprint of what made them; another run is refused by name (or starts over with overwrite); an
output is locked while written; workers die with their parent; HighwayPlan-v0 needs no main guard."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from navplan.core.fingerprint import FingerprintMismatch, output_lock
from navplan.evaluation import benchmark
from navplan.evaluation.benchmark import evaluate, recorded_fingerprint, summary
from navplan.evaluation.build_store import build_store
from navplan.evaluation.cli.main import main
from navplan.sources.store import StoreError, load_store, store_metadata
from tests.conftest import tiny_il_config


def _interrupt_after_first_chunk(monkeypatch, module, name: str):
    """Make `module.name` raise KeyboardInterrupt on its second call (a kill mid-run)."""
    original, calls = getattr(module, name), []

    def first_only(*args, **kwargs):
        if calls:
            raise KeyboardInterrupt
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, first_only)
    return original


def test_a_killed_benchmark_rerun_with_another_policy_is_refused_by_name(tmp_path, monkeypatch):
    out = tmp_path / "run.parquet"
    original = _interrupt_after_first_chunk(monkeypatch, benchmark, "write_part")
    with pytest.raises(KeyboardInterrupt):
        evaluate("human", "synthetic-mini", out, progress=False)
    monkeypatch.setattr(benchmark, "write_part", original)
    with pytest.raises(
        FingerprintMismatch,
        match=r"unfinished work of another run:\n.*inputs\.policy\.class: .*LogReplayPolicy.*ConstantVelocityPolicy",
    ):
        evaluate("constant_velocity", "synthetic-mini", out, progress=False)
    with pytest.raises(FingerprintMismatch, match=r"inputs\.limit: null \(there\) != 12"):
        evaluate("human", "synthetic-mini", out, progress=False, limit=12)
    started_over = evaluate("constant_velocity", "synthetic-mini", out, progress=False, overwrite=True)
    alone = evaluate("constant_velocity", "synthetic-mini", tmp_path / "alone.parquet", progress=False)
    assert summary(started_over)["all"]["PDMS_v1"] == summary(alone)["all"]["PDMS_v1"]
    assert out.read_bytes() == (tmp_path / "alone.parquet").read_bytes()


def test_a_finished_benchmark_is_reused_for_its_own_arguments_and_refuses_others(tmp_path, monkeypatch):
    out = tmp_path / "cv.parquet"
    first = evaluate("constant_velocity", "synthetic-mini", out, limit=8, progress=False)
    written = out.read_bytes()
    fingerprint = recorded_fingerprint(out)
    assert fingerprint["inputs"]["scenes"]["split"] == "synthetic-mini" and fingerprint["code"]["navplan"]
    monkeypatch.setattr(benchmark, "write_part", lambda *a: pytest.fail("a finished run was recomputed"))
    again = evaluate("constant_velocity", "synthetic-mini", out, limit=8, progress=False)
    assert out.read_bytes() == written and again.column("PDMS_v1").to_pylist() == first.column("PDMS_v1").to_pylist()
    with pytest.raises(FingerprintMismatch, match="holds finished work of another run"):
        evaluate("constant_velocity", "synthetic-val", out, limit=8, progress=False)


def test_two_benchmarks_cannot_write_one_output_at_once(tmp_path, capsys):
    out = tmp_path / "busy.parquet"
    with output_lock(out):  # another run holds it: an OS-level lock, released by the kernel if that run dies
        code = subprocess.run(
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
                str(out),
            ],
            capture_output=True,
            text=True,
        )
    assert code.returncode == 1 and "another run is writing it" in code.stderr and "Traceback" not in code.stderr
    assert not out.exists()
    assert (
        main(
            [
                "benchmark",
                "--policy",
                "constant_velocity",
                "--scenes",
                "synthetic-mini",
                "--limit",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )


def test_a_killed_lock_holder_never_blocks_the_next_run(tmp_path):
    out = tmp_path / "held.parquet"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
        import time
        from navplan.core.fingerprint import output_lock
        with output_lock({str(out)!r}):
            print("locked", flush=True)
            time.sleep(600)
    """),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(Exception, match="another run is writing it"):
        with output_lock(out):
            pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with output_lock(out):
        pass


def test_a_store_killed_then_built_for_another_split_is_refused(tmp_path, monkeypatch):
    from navplan.evaluation import build_store as module

    out = tmp_path / "store.npz"
    original = _interrupt_after_first_chunk(monkeypatch, module, "_build_part")
    with pytest.raises(KeyboardInterrupt):
        build_store("synthetic-val", out, limit=120, workers=1, progress=False)
    monkeypatch.setattr(module, "_build_part", original)
    with pytest.raises(
        FingerprintMismatch, match=r"inputs\.scenes\.split: \"synthetic-val\" \(there\) != \"synthetic-test\""
    ):
        build_store("synthetic-test", out, limit=120, workers=1, progress=False)
    build_store("synthetic-test", out, limit=120, workers=1, progress=False, overwrite=True)
    assert {s.token.rsplit("-", 1)[0] for s in load_store(out)} == {"synthetic-test"}
    assert store_metadata(out)["fingerprint"]["inputs"]["limit"] == 120
    with pytest.raises(FingerprintMismatch, match="finished work of another run"):
        build_store("synthetic-val", out, limit=120, workers=1, progress=False)


def test_a_finished_store_of_other_code_is_refused_unless_its_inputs_are_enough(tmp_path, monkeypatch):
    """A store built by another commit is rebuilt by default; with same_code=False (bench-rl's
    stores, which its finished runs' fingerprints name) it is kept as it is, byte for byte."""
    from navplan.core import fingerprint as fingerprints

    out = build_store("synthetic-mini", tmp_path / "mini.npz", limit=2, workers=1, progress=False, versions=("v1",))
    before = out.read_bytes()
    monkeypatch.setattr(fingerprints, "code_identity", lambda: {"navplan": "0", "commit": "another"})
    with pytest.raises(FingerprintMismatch, match="code.commit"):
        build_store("synthetic-mini", out, limit=2, workers=1, progress=False, versions=("v1",))
    build_store("synthetic-mini", out, limit=2, workers=1, progress=False, versions=("v1",), same_code=False)
    assert out.read_bytes() == before
    with pytest.raises(FingerprintMismatch, match="inputs.limit"):  # other inputs are refused all the same
        build_store("synthetic-mini", out, limit=1, workers=1, progress=False, versions=("v1",), same_code=False)


def test_an_edited_store_manifest_is_refused_not_loaded_with_a_stale_pdm_closed(tmp_path):
    import zipfile

    out = build_store("synthetic-mini", tmp_path / "mini.npz", limit=2, workers=1, progress=False)
    with zipfile.ZipFile(out) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    manifest = members["manifest.npy"]
    # a speed limit edited in place, same length
    edited = manifest.replace(b'"speed_limit_mps": 1', b'"speed_limit_mps": 2', 1)
    assert edited != manifest
    with zipfile.ZipFile(tmp_path / "edited.npz", "w") as archive:
        for name, data in members.items():
            archive.writestr(name, edited if name == "manifest.npy" else data)
    with pytest.raises(StoreError, match="manifest fails its checksum"):
        load_store(tmp_path / "edited.npz")


def test_training_with_another_config_on_an_existing_run_is_refused(tmp_path, capsys):
    from navplan.rl.imitation import train_il

    config = dataclasses.replace(
        tiny_il_config(tmp_path / "il"), train_limit=16, val_limit=4, steps=2, batch_size=4, eval_every=2
    )
    first = train_il(config)
    assert train_il(config) == first  # the same run: its summary, nothing retrained
    args = [
        "train-il",
        "--branch",
        "fast",
        "--head-overrides",
        json.dumps(config.head_overrides),
        "--train-limit",
        "16",
        "--val-limit",
        "4",
        "--steps",
        "2",
        "--batch-size",
        "4",
        "--eval-every",
        "2",
        "--threads",
        "1",
        "--progress",
        "false",
        "--out",
        str(tmp_path / "il"),
    ]
    assert main(args + ["--lr", "0.01"]) == 1
    assert re.search(r"inputs\.config\.lr: 0\.001 \(there\) != 0\.01 \(this run\)", capsys.readouterr().err)
    assert main(args + ["--lr", "0.01", "--overwrite"]) == 0
    assert json.loads((tmp_path / "il" / "fingerprint.json").read_text())["inputs"]["config"]["lr"] == 0.01


@pytest.mark.parametrize(
    "command",
    [
        ["build-store", "synthetic-train", "--limit", "400", "--workers", "2", "--out", "train.npz"],
        [
            "benchmark",
            "--policy",
            "pdm_closed",
            "--scenes",
            "synthetic-train",
            "--limit",
            "400",
            "--workers",
            "2",
            "--out",
            "pdm.parquet",
        ],
    ],
    ids=["build-store", "benchmark"],
)
def test_workers_die_with_their_killed_parent(tmp_path, command):
    parent = subprocess.Popen(
        [sys.executable, "-m", "navplan.evaluation.cli", *command],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    workers: list[int] = []
    while time.time() < deadline and len(workers) < 2:
        workers = [pid for pid in _children(parent.pid) if "spawn_main" in _cmdline(pid)]
        time.sleep(0.2)
    assert len(workers) == 2, "the pool's workers did not start"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers), "a worker outlived its killed parent"


def test_a_functions_fingerprint_is_the_same_in_every_process_and_follows_its_code_and_closure(tmp_path):
    """Nested code objects (comprehensions, lambdas) are hashed by content, not by their address."""
    module = tmp_path / "userplans.py"
    source = textwrap.dedent("""
        import functools
        import numpy as np

        def make(scale):
            def plans(obs):
                speeds = [float(v) for v in obs["ego_status"][:, 4]]
                return np.array([[[scale * s * 0.5 * (i + 1), 0.0, 0.0] for i in range(8)] for s in speeds])
            return plans

        slow, fast = make(0.9), make(1.0)
        partial = functools.partial(lambda obs, k: k, k=2)
    """)
    module.write_text(source)
    show = (
        "import sys; sys.path.insert(0, sys.argv[1]); import userplans; from navplan.core.fingerprint import "
        "digest, object_fingerprint; "
        "print(*(digest(object_fingerprint(getattr(userplans, n))) for n in ('slow', 'fast', 'partial')))"
    )
    first, second = (
        subprocess.run(
            [sys.executable, "-c", show, str(tmp_path)], capture_output=True, text=True, check=True
        ).stdout.split()
        for _ in range(2)
    )
    assert first == second  # the same in another process
    assert first[0] != first[1]  # the closure's scale tells the two planners apart
    module.write_text(source.replace("0.5 * (i + 1)", "0.5 * (i + 2)"))
    edited = subprocess.run(
        [sys.executable, "-c", show, str(tmp_path)], capture_output=True, text=True, check=True
    ).stdout.split()
    # an edited function is another planner; the rest is unchanged
    assert edited[0] != first[0] and edited[2] == first[2]


def test_a_policys_fingerprint_follows_its_class_attributes_kwargs_and_own_fingerprint(tmp_path, monkeypatch):
    from navplan.core.fingerprint import object_fingerprint
    from navplan.envs.observation import ObservationConfig
    from navplan.policies.base import CallablePolicy
    from navplan.policies.rule_based import ConstantVelocityPolicy

    def planner_class(fraction: float) -> type:
        return type("Tuned", (ConstantVelocityPolicy,), {"__module__": "userplans", "fraction": fraction})

    fingerprints = [object_fingerprint(planner_class(f)()) for f in (0.9, 0.9, 0.8)]
    assert fingerprints[0] == fingerprints[1] != fingerprints[2]  # `fraction = 0.8` in the class is another policy

    class Remote:
        observation_config = ObservationConfig(bev=True)

        def __init__(self, version):
            self.version = version

        def __call__(self, obs):
            return np.zeros((len(obs["ego_status"]), 8, 3))

        def fingerprint(self):
            return {"model": self.version}

    wrapped = CallablePolicy(Remote("v7"))
    assert wrapped.fingerprint() == {"callable": {"model": "v7"}} and wrapped.observation_config == ObservationConfig(
        bev=True
    )
    (tmp_path / "userfactory.py").write_text(
        "from navplan.policies.rule_based import ConstantVelocityPolicy\n"
        "def make(**settings):  # settings it reads elsewhere: not in the policy's state\n"
        "    return ConstantVelocityPolicy()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert (
        len(
            evaluate(
                "userfactory:make",
                "synthetic-mini",
                tmp_path / "cv.parquet",
                limit=2,
                progress=False,
                policy_kwargs={"k": 1},
            )
        )
        == 2
    )
    with pytest.raises(FingerprintMismatch, match="policy_kwargs"):
        evaluate(
            "userfactory:make",
            "synthetic-mini",
            tmp_path / "cv.parquet",
            limit=2,
            progress=False,
            policy_kwargs={"k": 2},
        )

    class NoScenes:  # a user's source that found nothing: refused, not a run over 0 scenes with rc 0
        name = "no_scenes"

        def __len__(self):
            return 0

        def token(self, index):
            raise IndexError(index)

        scene = token

        def index_of(self, token):
            raise KeyError(token)

    with pytest.raises(ValueError, match="'no_scenes': the source holds no scenes"):
        evaluate("constant_velocity", NoScenes(), tmp_path / "none.parquet", progress=False)


def test_a_user_source_without_a_fingerprint_is_known_by_its_code_and_tokens():
    from navplan.data.scene_source import SyntheticScenes, source_fingerprint

    def reader(condition: str):
        namespace = {}
        exec(
            textwrap.dedent(f"""
            class Mine:
                name = "mine"

                def __init__(self, base):
                    self.base = base

                def __len__(self):
                    return len(self.base)

                def token(self, index):
                    return self.base.token(index)

                def scene(self, index):
                    return self.base.scene(index) if {condition} else None

                def index_of(self, token):
                    return self.base.index_of(token)
        """),
            {"__name__": "userreader"},
            namespace,
        )
        return namespace["Mine"](SyntheticScenes("synthetic-mini", limit=2))

    same, edited = source_fingerprint(reader("True")), source_fingerprint(reader("index >= 0"))
    assert same == source_fingerprint(reader("True")) and same["tokens_sha256"] == edited["tokens_sha256"]
    assert same["code_sha256"] != edited["code_sha256"]  # an edited reader is another source


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_highway_plan_runs_from_a_plain_script_without_a_main_guard(tmp_path):
    # the default scenes come from the shipped set; episode 1000 on is made in the calling process
    script = tmp_path / "train.py"
    script.write_text(
        textwrap.dedent("""
        import gymnasium as gym
        import navplan.envs
        from navplan.sources.highway import HighwayScenes

        env = gym.make("HighwayPlan-v0", config={"scenes": "highway-50"})
        obs, info = env.reset(seed=0)
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            obs, info = env.reset()
        print("episodes ran", info["scene_token"], HighwayScenes(1002).scene(1001).token)
    """)
    )
    env = {**os.environ, "NAVPLAN_CACHE_DIR": str(tmp_path / "cache")}
    run = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("episodes ran highway-") and run.stdout.split()[-1] == "highway-001001"
    cached = sorted((tmp_path / "cache").rglob("*.npz"))
    assert [path.name for path in cached] == ["001001.npz"]  # only the scene made, none of the shipped ones


def test_summaries_are_strict_json_with_the_fingerprint(tmp_path):
    out = tmp_path / "cv.parquet"
    assert (
        main(
            [
                "benchmark",
                "--policy",
                "constant_velocity",
                "--scenes",
                "synthetic-mini",
                "--limit",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = (tmp_path / "cv.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    saved = json.loads(text)
    assert saved["all"]["EC_v2"] is None and saved["fingerprint"] == recorded_fingerprint(out)
    assert pq.read_metadata(tmp_path / "cv.latency.parquet").num_rows == 3
