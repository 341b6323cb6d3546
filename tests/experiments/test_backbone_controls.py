"""The backbone controls: every planner paired, tag families."""

from __future__ import annotations

import torch

from tests.conftest import TINY_HEAD

torch.set_num_threads(1)


def test_oracle_controls_pair_every_planner_and_tag_families(tmp_path):
    from experiments.backbone_controls import run_controls
    from navplan.rl.imitation import make_planner

    tiny = TINY_HEAD
    folders = {}
    for backbone, branch in (("resnet", "fast"), ("vit", "fast"), ("vector_large", "slow")):
        make_planner(branch, "cpu", tiny, False, backbone=backbone).save(tmp_path / backbone)
        folders[backbone] = str(tmp_path / backbone)
    result = run_controls(folders, str(tmp_path / "controls.json"), limit=8)
    assert len(result["pairs"]) == 3 and set(result["mean_gain"]) == {"within", "across"}
    within = [p for p in result["pairs"] if p["within_family"]]
    assert [sorted(p["pair"]) for p in within] == [["resnet", "vit"]]
    assert all(p["gain_over_better"] >= -1e-12 for p in result["pairs"])
