"""The fair-branch training pieces: the observation's agent history, backbone pretraining on the same
budget for both branches, IL from it, ratio clipping that acts, combined scene sources and the
bench's arm summary."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

from navplan.data.geometry import absolute_to_relative
from navplan.data.synthetic import generate_scene
from navplan.envs.bev_raster import CHANNELS, HISTORY_CHANNELS
from navplan.envs.observation import ObservationConfig, build_observation, observed_agents
from navplan.rl.imitation import train_il
from navplan.rl.pretrain import PretrainConfig, forecast_targets, load_pretrained, pretrain_backbone
from navplan.rl.refine import RLConfig, refine
from navplan.scoring.cache import ScoringCache
from tests.conftest import TINY_HEAD, tiny_rl_config


def test_the_observation_carries_each_shown_agents_history_in_vectors_and_bev_channels():
    scene = generate_scene("synthetic-mini", 2)
    obs = build_observation(ScoringCache(scene), ObservationConfig(bev=True))
    chosen = observed_agents(scene, ObservationConfig())
    assert len(chosen) and obs["agents_history_mask"][: len(chosen)].all()
    assert not obs["agents_history_mask"][len(chosen) :].any()
    expected = absolute_to_relative(scene.ego[:3], scene.agent_history_poses[chosen[0], 0])  # -2.0 s
    np.testing.assert_allclose(obs["agents_history"][0, 0, :2], expected[:2], atol=1e-4)
    np.testing.assert_allclose(obs["agents_history"][0, 0, 2:], [np.cos(expected[2]), np.sin(expected[2])], atol=1e-5)
    assert obs["bev"].shape[0] == len(CHANNELS)
    history = obs["bev"][[CHANNELS.index(c) for c in HISTORY_CHANNELS]]
    assert (history.sum(axis=(1, 2)) > 0).all()  # moving agents drawn at every past keyframe
    assert not np.array_equal(history[0], history[-1])  # and they moved


def test_forecast_targets_are_the_shown_agents_displacements():
    scene = generate_scene("synthetic-mini", 3)
    config = ObservationConfig()
    targets, mask = forecast_targets(scene, config)
    chosen = observed_agents(scene, config)
    now = absolute_to_relative(scene.ego[:3], scene.agent_poses[chosen[0], 0])
    later = absolute_to_relative(scene.ego[:3], scene.agent_poses[chosen[0], 4])  # 2 s
    np.testing.assert_allclose(targets[0, 1], later[:2] - now[:2], atol=1e-9)
    assert mask[: len(chosen)].all() and not mask[len(chosen) :].any()


@pytest.mark.parametrize("branch", ["fast", "slow"])
def test_pretraining_lowers_the_forecast_loss_and_il_starts_from_it(branch, tmp_path):
    from navplan.rl.imitation import ILConfig, make_planner

    out = tmp_path / "pretrain"
    config = PretrainConfig(
        branch=branch, scenes="synthetic-mini", steps=6, batch_size=8, lr=3e-3, warmup_steps=1, out=str(out),
        threads=1, progress=False,
    )  # fmt: skip
    summary = pretrain_backbone(config)
    assert summary["final_loss"] < summary["first_loss"]
    assert pretrain_backbone(config) == summary  # finished: returned, not retrained
    il = train_il(
        ILConfig(
            branch=branch,
            head_overrides=TINY_HEAD,
            scenes="synthetic-mini",
            val_scenes="synthetic-mini",
            val_limit=4,
            steps=1,
            batch_size=8,
            eval_every=1,
            backbone_init=str(out),
            freeze_backbone=True,
            out=str(tmp_path / "il"),
            threads=1,
            progress=False,
        )  # fmt: skip
    )
    from navplan.policies.planner import DiffusionPlanner

    planner = DiffusionPlanner.load(tmp_path / "il" / "best")
    from safetensors.torch import load_file

    pretrained = load_file(str(out / "backbone.safetensors"))
    for key, value in planner.backbone.state_dict().items():  # frozen in IL: still the pretrained weights
        torch.testing.assert_close(value, pretrained[key])
    assert il["steps"] == 1
    other = make_planner("slow" if branch == "fast" else "fast", "cpu", TINY_HEAD, False)
    with pytest.raises(ValueError, match="pretrained backbone"):
        load_pretrained(other.backbone, out, other.config.backbone, other.config.backbone_kwargs)


def test_a_control_backbone_pretrains_under_its_own_name_and_branch_runs_keep_their_fingerprint(tmp_path):
    """The ViT control is pretrained like a branch (`PretrainConfig.backbone`): its weights say "vit",
    so only a ViT planner loads them; a branch's own run fingerprints as before the override existed,
    so finished branch runs are not refused."""
    from navplan.core.fingerprint import read_fingerprint
    from navplan.rl.imitation import make_planner
    from navplan.rl.pretrain import pretrain_fingerprint

    out = tmp_path / "vit"
    config = PretrainConfig(
        branch="fast", backbone="vit", scenes="synthetic-mini", steps=2, batch_size=8, warmup_steps=1,
        out=str(out), threads=1, progress=False,
    )  # fmt: skip
    assert pretrain_backbone(config)["backbone"] == "vit"
    assert read_fingerprint(out)["inputs"]["config"]["backbone"] == "vit"
    vit = make_planner("fast", "cpu", TINY_HEAD, False, backbone="vit")
    load_pretrained(vit.backbone, out, "vit", {})
    resnet = make_planner("fast", "cpu", TINY_HEAD, False)
    with pytest.raises(ValueError, match="pretrained backbone 'vit'"):
        load_pretrained(resnet.backbone, out, resnet.config.backbone, resnet.config.backbone_kwargs)
    own = pretrain_fingerprint(dataclasses.replace(config, backbone=None))["inputs"]["config"]
    assert "backbone" not in own and "backbone_kwargs" not in own and own["branch"] == "fast"
    with pytest.raises(ValueError, match="backbone_kwargs needs PretrainConfig.backbone"):
        dataclasses.replace(config, backbone=None, backbone_kwargs={"depth": 2})
    with pytest.raises(ValueError, match="PretrainConfig.backbone must be one of"):
        dataclasses.replace(config, backbone="vitt")


def test_ratio_clipping_acts_from_the_second_update_epoch(il_planner, tmp_path):
    """With one update per batch the ratio is 1 and clipping cannot act, so that is refused; over
    three epochs ratios leave the band and the clipped update differs from the unclipped one."""
    with pytest.raises(ValueError, match="update_epochs >= 2"):
        RLConfig(init=str(il_planner), clip_epsilon=1e-3)

    def run(clip: float | None, name: str) -> tuple[list[float], dict]:
        refine(
            tiny_rl_config(il_planner, tmp_path / name, lr=3e-2, clip_epsilon=clip, update_epochs=3)  # fmt: skip
        )
        rows = list(csv.DictReader((tmp_path / name / "log.csv").open()))
        state = torch.load(tmp_path / name / "checkpoint.pt", weights_only=False)["model"]
        return [float(r["clip_fraction_max"]) for r in rows if r.get("clip_fraction_max")], state

    fractions, clipped = run(1e-3, "clipped")
    _, free = run(None, "free")
    assert max(fractions) > 0.0
    assert any(not torch.equal(v, free[k]) for k, v in clipped.items() if k.startswith("head."))


def test_a_concatenated_source_reads_its_parts_in_order():
    from navplan.data.scene_source import source_fingerprint
    from navplan.sources.catalog import open_source

    source = open_source("synthetic-mini+synthetic-val", limit=40)
    assert (
        len(source) == 40 and source.token(35) == "synthetic-mini-00035" and source.token(36) == "synthetic-val-00000"
    )
    assert source.index_of("synthetic-val-00003") == 39
    assert source.scene(36).token == "synthetic-val-00000"
    fingerprint = json.dumps(source_fingerprint(open_source("synthetic-mini+synthetic-val")))
    assert "synthetic-mini" in fingerprint and "synthetic-val" in fingerprint


def test_bench_rl_chooses_arms_on_val_and_pairs_the_gain_by_seed():
    from navplan.evaluation.rl_tables import summarise_arms

    def row(arm, seed, val, test):
        return {"arm": arm, "seed": seed, "val_pdms": val, "pdms": test, "pdms_eta1": test - 0.01}

    rows = [
        *(row("recogdrive", s, 0.80, 0.80 + 0.01 * s) for s in range(3)),
        *(row("evaluated-plan", s, 0.85, 0.84 + 0.01 * s + 0.001 * s * s) for s in range(3)),
        *(row("control_speed_scale", s, 0.83, 0.82 + 0.01 * s) for s in range(3)),
        *(row("control_more_il", s, 0.81, 0.90) for s in range(3)),  # best on test, not on val
    ]
    summary = summarise_arms("fast", rows)
    assert summary["best_rl_arm"] == "evaluated-plan" and summary["best_control_arm"] == "control_speed_scale"
    gains = np.array([0.02 + 0.001 * s * s for s in range(3)])
    assert summary["gain_over_control"] == pytest.approx(gains.mean())
    assert summary["gain_spread"] == pytest.approx(gains.std(ddof=1))
    assert summary["holds"]  # 2.2 points, spread 0.2
    assert summary["per_seed_gains"] == pytest.approx(gains.tolist())
    assert summary["arms"]["control_more_il"]["pdms_spread"] == 0.0 and "epdms" not in summary["arms"]["recogdrive"]


def test_bench_rl_reads_split_names_from_their_stores():
    from navplan.rl.branch_training import stored, training_configs

    stores = {"synthetic-train": "s/train.npz", "synthetic-rl": "s/rl.npz", "synthetic-val": "s/val.npz"}
    assert stored("synthetic-train+synthetic-rl", stores) == "s/train.npz+s/rl.npz"
    assert stored("my/scenes.npz", stores) == "my/scenes.npz"
    pretrain, il = training_configs("out", "fast", 0, 10, 20, stores=stores)
    assert (pretrain.scenes, il.scenes, il.val_scenes) == ("s/train.npz", "s/train.npz", "s/val.npz")
    pretrain, il = training_configs("out", "fast", 0, 10, 20)  # the controls' (backbone_controls): the splits
    assert (pretrain.scenes, il.scenes, il.val_scenes) == ("synthetic-train", "synthetic-train", "synthetic-val")


def test_a_command_keeps_library_log_lines_off_its_stdout(capfd):
    """TorchRL logs INFO to stdout; inside a navplan command they go to stderr, so stdout holds the
    command's JSON lines alone."""
    import logging

    import torchrl  # noqa: F401  (its logger and handler exist once imported)

    from navplan.evaluation.cli.commands import Command, run_command

    def run(args):
        logging.getLogger("torchrl").info("Initialized LazyTensorStorage")
        print('{"bench": "x"}')
        return 0

    assert run_command(Command("a command", lambda parser: None, run), []) == 0
    out, err = capfd.readouterr()
    assert out == '{"bench": "x"}\n' and "LazyTensorStorage" in err
