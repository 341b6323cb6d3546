"""`synthetic-hard`, the embedded two-stage split: its groups are laid out as navhard's, its frames cut
from one world, and `benchmark --two-stage` / the `v2-two-stage` env score them as NAVSIM does."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest
from gymnasium.utils.env_checker import check_env

import navplan.envs  # noqa: F401
from navplan.data.geometry import relative_to_absolute
from navplan.data.synthetic_hard import FRAMES_PER_GROUP, SyntheticHardScenes, group_tokens, two_stage_mapping
from navplan.evaluation.benchmark import evaluate
from navplan.evaluation.two_stage_benchmark import score_rows, two_stage_summary
from navplan.scoring.cache import ScoringCache
from navplan.scoring.scorer import score
from navplan.scoring.two_stage import follow_up_weights
from navplan.sources.catalog import open_source
from tests.conftest import REPO

GROUPS = 4


@pytest.fixture(scope="module")
def source():
    return SyntheticHardScenes(GROUPS)


def test_groups_are_laid_out_as_navhards(source):
    mapping = two_stage_mapping(GROUPS)
    assert len(source) == GROUPS * FRAMES_PER_GROUP == len({t for g in range(GROUPS) for t in group_tokens(g)})
    for group, (now, prev, pairs) in enumerate(mapping):
        assert len(now) == len(prev) == 16 and all(len(t) == 17 for pair in pairs for t in pair)
        scenes = [source.scene(source.index_of(t)) for t in (now, prev, *[t for pair in pairs for t in pair])]
        assert {s.log_name for s in scenes} == {f"synthetic-hard-log{group:05d}"}
        assert [s.frame_type for s in scenes] == ["original"] * 2 + ["synthetic"] * (len(scenes) - 2)
        times = [s.timestamp_us for s in scenes]
        assert times[0] - times[1] == 500_000 and all(
            a - b == 500_000 for a, b in zip(times[2::2], times[3::2], strict=True)
        )
        assert times[2] - times[0] == 4_000_000
        assert scenes[0].previous_token == prev and all(
            s.previous_token == p for s, (_, p) in zip(scenes[2::2], pairs, strict=True)
        )
    assert open_source("synthetic-hard", limit=15).two_stage_mapping() == two_stage_mapping(2)  # whole groups


def test_the_frames_are_cut_from_one_world(source):
    now, prev, follow = (source.scene(i) for i in (0, 1, 2))
    np.testing.assert_allclose(prev.agent_poses[:, 1], now.agent_poses[:, 0], atol=1e-9)  # 0.5 s apart
    np.testing.assert_allclose(follow.agent_poses[:, 0], now.agent_poses[:, 8], atol=1e-9)  # 4 s later
    np.testing.assert_allclose(follow.agent_history_poses[:, -1], now.agent_poses[:, 7], atol=1e-9)
    # the first follow-up starts where the logged human's 4 s plan ended, the prev frame 0.5 s behind it
    end = relative_to_absolute(now.ego[:3], now.human_future[7:8])[0]
    np.testing.assert_allclose(follow.ego[:2], end[:2], atol=1e-6)
    follow_prev = source.scene(3)  # the pair's earlier frame: the follow-up's own state 0.5 s before
    np.testing.assert_allclose(follow_prev.ego[:5], follow.ego_states[2, :5], atol=1e-9)
    np.testing.assert_allclose(follow.previous_ego[:5], follow_prev.ego[:5], atol=1e-9)
    # the prev frame's log runs through the frame now
    np.testing.assert_allclose(relative_to_absolute(prev.ego[:3], prev.human_future[:1])[0], now.ego[:3], atol=1e-6)


def test_follow_ups_start_beside_and_behind_the_humans_endpoint(source):
    now = source.scene(0)
    starts = [source.scene(i).ego for i in range(2, FRAMES_PER_GROUP, 2)]
    human, left, right, behind = starts
    normal = np.array([-np.sin(human[2]), np.cos(human[2])])
    assert (left[:2] - human[:2]) @ normal > 0.2 and (right[:2] - human[:2]) @ normal < -0.2
    assert behind[3] == pytest.approx(0.8 * human[3]) and np.hypot(*(behind[:2] - now.ego[:2])) < np.hypot(
        *(human[:2] - now.ego[:2])
    )


@pytest.fixture(scope="module")
def human_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hard") / "human.parquet"
    # the split's own consistency: the logged human among the logged traffic (reactive is two-stage's default)
    table = evaluate(
        "human",
        "synthetic-hard",
        out,
        limit=GROUPS * FRAMES_PER_GROUP,
        progress=False,
        two_stage=True,
        traffic_agents="non_reactive",
    )
    return out, table


def test_the_logged_human_scores_high_on_both_stages(human_run):
    _, table = human_run
    result = two_stage_summary(table, two_stage_mapping(GROUPS))
    assert result["all"]["groups"] == GROUPS
    assert result["all"]["stage_one"] > 0.85 and result["all"]["stage_two"] > 0.8
    assert result["all"]["combined"] <= min(result["all"]["stage_one"], 1.0)
    for tag, row in result["by_tag"].items():
        assert 1 <= row["groups"] <= GROUPS, tag


def test_two_stage_comfort_of_a_frame_pair_is_the_one_stage_ec(human_run):
    """The benchmark's one-stage EC plans the previous frame again; the aggregation compares the two
    frames' stored rollouts: on a (now, prev) pair of the mapping they are the same number."""
    _, table = human_run
    rows = {r["token"]: r for r in table.to_pylist()}
    from navplan.scoring.two_stage import two_frame_comfort

    staged = {r["token"]: r for r in score_rows(table)}
    for now, prev, pairs in two_stage_mapping(GROUPS):
        for a, b in [(now, prev), *pairs]:
            assert two_frame_comfort(staged[a], staged[b]) == rows[a]["EC_v2"], a


def test_benchmark_two_stage_prints_the_stages_per_tag(tmp_path):
    out = tmp_path / "cv.parquet"
    command = [sys.executable, "-m", "navplan.evaluation.cli", "benchmark", "--policy", "constant_velocity"]
    command += ["--scenes", "synthetic-hard", "--limit", "20", "--two-stage", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert "two-stage EPDMS" in done.stdout and "| all | 2 |" in done.stdout
    written = json.loads(out.with_suffix("").with_name("cv.two_stage.json").read_text())
    assert written["all"]["groups"] == 2 and set(written["all"]["columns"]) == {"stage_one", "stage_two", "combined"}
    assert "states_v2" in pq.read_schema(out).names
    plain = subprocess.run(
        [*command[:6], "--scenes", "synthetic-mini", "--two-stage"], capture_output=True, text=True, cwd=REPO
    )
    assert plain.returncode == 2 and "carries no two-stage mapping" in plain.stderr


def test_the_two_stage_env_rewards_s1_times_s2(source):
    env = gym.make("NavsimPlan-v0", config={"version": "v2-two-stage", "scenes": "synthetic-hard", "scene_limit": 20})
    check_env(env.unwrapped, skip_render_check=True)
    first = source.scene(0)
    obs, info = env.reset(seed=0, options={"scene_token": first.token})
    plan = first.human_future[:8]
    _, reward, terminated, _, info = env.step(plan.astype(np.float32))
    s1 = float(score(ScoringCache(first), plan[None], "v2").EPDMS[0])
    assert not terminated and reward == 0.0 and info["stage"] == 1 and info["stage_one_EPDMS"] == pytest.approx(s1)
    keys = set(info)
    assert np.isnan(info["two_stage_EPDMS"])  # defined once the episode ends
    follow = source.scene(source.index_of(info["follow_up_token"]))
    end = relative_to_absolute(first.ego[:3], plan[-1:])[0, :2]
    starts = [source.scene(i).ego[:2] for i in range(2, FRAMES_PER_GROUP, 2)]
    weights = follow_up_weights(end, starts)  # NAVSIM's: the human's own endpoint weighs most
    assert np.argmax(weights) == 0 and weights.max() > 0.5
    drawn = [source.token(i) for i in range(2, FRAMES_PER_GROUP, 2)].index(info["follow_up_token"])
    assert info["follow_up_weight"] == pytest.approx(weights[drawn])
    plan2 = follow.human_future[:8]
    _, reward, terminated, _, info = env.step(plan2.astype(np.float32))
    s2 = float(score(ScoringCache(follow), plan2[None], "v2").EPDMS[0])
    assert terminated and info["stage"] == 2 and reward == pytest.approx(s1 * s2)
    assert set(info) == keys and info["follow_up_token"] == follow.token  # one layout for both steps
    with pytest.raises(ValueError, match="not the first stage"):
        env.reset(options={"scene_token": source.token(2)})
    with pytest.raises(ValueError, match="scene_index 2 is not the first stage"):
        env.reset(options={"scene_index": 2})


def test_ec_paired_by_log_and_time_is_the_ec_of_the_named_previous_frame(human_run):
    """Metric caches do not name their previous frame: the benchmark pairs frames by log and start
    time, as NAVSIM's one-stage run does. Where a scene does name it, both ways give one EC."""
    from navplan.evaluation.frame_pairs import adjacent_frames, with_paired_ec

    _, table = human_run
    rows = table.to_pylist()
    firsts = {now for now, _, _ in two_stage_mapping(GROUPS)}
    pairs = adjacent_frames(rows)
    paired_now = {rows[now]["token"] for now in pairs}
    assert firsts <= paired_now  # each group's first stage finds its previous frame in the log
    assert all(np.isfinite(row["EC_v2"]) for row in rows if row["token"] in firsts)  # what is to be restored
    blank = [
        {**row, "EC_v2": float("nan"), "EPDMS_v2": float("nan")} if row["token"] in firsts else row for row in rows
    ]
    restored = with_paired_ec(type(table).from_pylist(blank, schema=table.schema)).to_pylist()
    for before, after in zip(rows, restored, strict=True):
        np.testing.assert_array_equal(after["EC_v2"], before["EC_v2"], err_msg=before["token"])  # NaN stays NaN
        np.testing.assert_allclose(after["EPDMS_v2"], before["EPDMS_v2"], atol=1e-12, rtol=0, err_msg=before["token"])
