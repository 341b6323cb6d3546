"""The two demo branches, mirroring the paper's pair with the same DiT head and
schedule, differing only in the backbone (the paper's fairness control):

- `fast`: a ResNet-style CNN on the BEV raster (the vision-only branch);
- `slow`: the large scene-vector transformer, whose token sequence stands in for a VLM's hidden
  states (the VLM branch).

Both need the env's observation with the BEV raster: `OBSERVATION = {"bev": True}`.
"""

from __future__ import annotations

import dataclasses

from navplan.policies.planner import DiffusionPlanner, PlannerConfig

OBSERVATION = {"bev": True}
BRANCHES = {
    "fast": PlannerConfig(backbone="resnet", head="cpu", name="fast"),
    "slow": PlannerConfig(backbone="vector_large", head="cpu", name="slow"),
}


def make_branch(name: str, head: str = "cpu", freeze_backbone: bool = False) -> DiffusionPlanner:
    if name not in BRANCHES:
        raise ValueError(f"unknown branch {name!r}; known: {sorted(BRANCHES)}")
    return DiffusionPlanner(dataclasses.replace(BRANCHES[name], head=head, freeze_backbone=freeze_backbone))
