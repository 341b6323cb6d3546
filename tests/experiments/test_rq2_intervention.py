"""The RQ2 intervention study: which latent groups the conditioning keeps, and the study on its own."""

from __future__ import annotations

import numpy as np

from tests.conftest import TINY_HEAD


def test_intervention_conditioning_keeps_only_the_chosen_latent_groups():

    from experiments.rq2_intervention import VARIANTS, conditioning

    table = {"shared": np.ones((5, 3)), "fast_unique": 2 * np.ones((5, 4)), "slow_unique": 3 * np.ones((5, 4))}
    shapes = {conditioning(table, *flags).shape for flags in VARIANTS.values()}
    assert shapes == {(5, 1, 11)}  # the same width for every variant: the same head
    only = conditioning(table, False, False)[:, 0]
    assert np.all(only[:, :3] == 1) and np.all(only[:, 3:] == 0)
    slow = conditioning(table, False, True)[:, 0]
    assert np.all(slow[:, 3:7] == 0) and np.all(slow[:, 7:] == 3)


def test_the_intervention_study_runs_on_its_own_and_writes_its_table(tmp_path):
    from experiments.rq2_intervention import VARIANTS, run_intervention
    from navplan.evaluation.sae import SAEConfig
    from navplan.rl.imitation import make_planner

    tiny = TINY_HEAD
    for name in ("fast", "slow"):
        make_planner(name, "cpu", tiny, False).save(tmp_path / name)
    result = run_intervention(
        str(tmp_path / "fast"),
        str(tmp_path / "slow"),
        str(tmp_path / "out"),
        train="synthetic-mini",
        val="synthetic-mini",
        test="synthetic-mini",
        limits=(24, 8, 12),
        il_steps=2,
        head_overrides=tiny,
        sae=SAEConfig(epochs=3, hidden=16),
        workers=1,
    )
    assert {row["variant"] for row in result["rows"]} == set(VARIANTS) and result["test_scenes"] == 12
    assert all(0 <= row["PDMS"] <= 1 for row in result["rows"]) and (tmp_path / "out" / "intervention.json").exists()
