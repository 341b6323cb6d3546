"""The eta-1 diagnosis: the head-swap chain is the planner's own chain at either end."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from navplan.policies.branches import make_branch
from tests.conftest import TINY_HEAD

torch.set_num_threads(1)


def test_the_head_swap_chain_is_the_planners_own_eta_one_chain_at_either_end(batch):
    """experiments.eta1_diagnosis reads its verdict off chains that swap heads mid-way: at switch 0
    (all `last`) and at the step count (all `first`) they must be each planner's own seeded plan,
    the learnt speed scale included, and in between differ from both."""
    from experiments.eta1_diagnosis import encodings, mixed_chain

    first = make_branch("fast")
    torch.manual_seed(1)
    last = make_branch("fast").with_speed_scale(decel_limit=2.0)
    with torch.no_grad():
        last.head.speed_log_scale.fill_(-0.2)
    steps = len(last.schedule.step_parameters(1.0))
    own_last, own_first = last.plan(batch, eta=1.0, seed=4), first.plan(batch, eta=1.0, seed=4)
    conds = encodings(first, last, batch)
    np.testing.assert_allclose(mixed_chain(first, last, conds, 0, seed=4), own_last, atol=1e-6)
    np.testing.assert_allclose(mixed_chain(first, last, conds, steps, seed=4), own_first, atol=1e-6)
    between = mixed_chain(first, last, conds, steps - 1, seed=4)
    assert not np.allclose(between, own_last, atol=1e-3) and not np.allclose(between, own_first, atol=1e-3)


def test_the_head_swap_diagnosis_of_a_planner_with_itself_changes_nothing(tmp_path):
    """The diagnosis' bookkeeping: swapping a planner's head for its own leaves every eta-1 row and
    the whole switch curve at its eta-1 PDMS, and the rows it reports are the curve's points."""
    from experiments.eta1_diagnosis import diagnose
    from navplan.rl.imitation import make_planner

    make_planner("fast", "cpu", TINY_HEAD, False).save(tmp_path / "p")
    result = diagnose(str(tmp_path / "p"), str(tmp_path / "p"), limit=4, samples=1, batch=2)
    rows, curve = result["rows"], result["switch_curve"]
    assert result["branch"] == "fast" and len(curve) == result["steps"] + 1
    for name in ("rl_eta1", "il_head_then_rl_last_step", "rl_head_then_il_last_step"):
        assert rows[name]["PDMS"] == pytest.approx(rows["il_eta1"]["PDMS"], abs=1e-9)
    assert all(point["PDMS"] == pytest.approx(rows["il_eta1"]["PDMS"], abs=1e-9) for point in curve)
    assert rows["il_eta0"]["PDMS"] == rows["rl_eta0"]["PDMS"] and rows["il_eta1"]["ade_from_eta0_m"] > 0
