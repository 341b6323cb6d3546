"""The paper's gating table: representation-only gates that pick one branch per scene, against the
single branches and the oracle best-of-two, on synthetic-test (gates fitted on synthetic-train,
thresholds chosen on synthetic-val).

- Rule-based gates on the Shared--Unique SAE energies of both branches' decision features (SAE
  fitted on train): more-unique wins; shared-dominant conditional and its smoothed version (tau
  chosen on val from the paper's sweep {0.5, ..., 0.9}, the sweep reported); the fast-prior
  fallback (tau_strong chosen on val from the quantiles of d-bar, reported).
- Learned gates on [x; y; x - y] of both branches' decision features, each reduced to 64 PCA
  dimensions fitted on train (4,096 raw dimensions for 1,200 scenes would only be memorised):
  random forest, gradient boosting, MLP; the token-aware attention gate over the slow branch's
  backbone tokens with the fast branch's pooled feature as the query. Labels: slow better than
  fast on train, ties dropped.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from navplan.core.atomic import write_json
from navplan.core.object_spec import SpecError
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.analyze import extract
from navplan.evaluation.cli.commands import Command, run_command
from navplan.evaluation.sae import SAEConfig, energies, train_sae
from navplan.evaluation.selection_tables import aggregate_gating
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.planner import DiffusionPlanner
from navplan.scoring.scorer import score_many
from navplan.selection import gates

PCA_DIMS = 64


def _branch_data(split: str, limit, fast: DiffusionPlanner, slow: DiffusionPlanner) -> dict:
    cache = scene_cache(split, OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    data = {"fast": extract(fast, obs), "slow": extract(slow, obs)}
    for name in ("fast", "slow"):
        results = score_many([(e.cache, p[None]) for e, p in zip(entries, data[name]["plans"], strict=False)], "v1")
        data[name]["pdms"] = np.array([r.PDMS[0] for r in results])
    tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}
    with torch.no_grad():
        data["slow_tokens"] = slow.backbone_tokens(tensors).numpy()
    return data


def _indicators(model, sx, sy, data) -> tuple[dict, dict]:
    e = energies(model, sx, sy, data["slow"]["decision"], data["fast"]["decision"])
    return gates.indicators(e["x_s"], e["x_u"]), gates.indicators(e["y_s"], e["y_u"])


def gated_pdms(data: dict, choose_slow: np.ndarray) -> float:
    """The mean PDMS of driving the slow branch's plan where `choose_slow`, the fast one's elsewhere."""
    return float(np.where(choose_slow, data["slow"]["pdms"], data["fast"]["pdms"]).mean())


def rule_rows(val: dict, test: dict, ind: dict) -> tuple[list[dict], dict]:
    """The branches, their oracle and the SAE-energy rules of the paper, each threshold chosen on val;
    and each threshold rule's sweep over its thresholds."""
    n = len(test["fast"]["pdms"])
    rows = [
        {"method": "fast", "PDMS": gated_pdms(test, np.zeros(n, bool))},
        {"method": "slow", "PDMS": gated_pdms(test, np.ones(n, bool))},
        {"method": "oracle_best_of_2", "PDMS": float(np.maximum(test["fast"]["pdms"], test["slow"]["pdms"]).mean())},
        {"method": "rule_more_unique_wins", "PDMS": gated_pdms(test, gates.more_unique_wins(*ind["test"]))},
    ]
    sweeps = {}
    for name, rule in (
        ("rule_shared_dominant", gates.shared_dominant),
        ("rule_smoothed_shared_dominance", gates.smoothed_shared_dominant),
    ):
        sweeps[name] = [
            {
                "tau": tau,
                "val_PDMS": gated_pdms(val, rule(*ind["val"], tau)),
                "test_PDMS": gated_pdms(test, rule(*ind["test"], tau)),
            }
            for tau in gates.TAUS
        ]
        chosen = max(sweeps[name], key=lambda r: r["val_PDMS"])
        rows.append({"method": name, "PDMS": chosen["test_PDMS"], "tau": chosen["tau"]})
    tau = next(r["tau"] for r in rows if r["method"] == "rule_smoothed_shared_dominance")
    d_bar_val = (ind["val"][0]["d"] + ind["val"][1]["d"]) / 2
    strong = [
        (gated_pdms(val, gates.fast_prior_fallback(*ind["val"], tau, float(t))), float(t))
        for t in np.quantile(d_bar_val, np.linspace(0.5, 0.95, 10))
    ]
    tau_strong = max(strong)[1]
    rows.append(
        {
            "method": "rule_fast_prior_fallback",
            "PDMS": gated_pdms(test, gates.fast_prior_fallback(*ind["test"], tau, tau_strong)),
            "tau": tau,
            "tau_strong": tau_strong,
        }
    )
    return rows, sweeps


def learned_gate_rows(train: dict, test: dict, seed: int) -> list[dict]:
    """Gates trained on the train scenes where one branch beats the other (PCA of each branch's decision
    features, then a forest, boosting or an MLP; an attention gate over the tokens): none where a class
    has fewer than two scenes (the MLP's early stopping holds out a stratified tenth)."""
    from sklearn.decomposition import PCA

    label = train["slow"]["pdms"] > train["fast"]["pdms"]
    decided = train["slow"]["pdms"] != train["fast"]["pdms"]
    if np.bincount(label[decided].astype(int), minlength=2).min() < 2:
        return []
    pca = {
        name: PCA(min(PCA_DIMS, decided.sum() - 1, train[name]["decision"].shape[1]), random_state=seed).fit(
            train[name]["decision"]
        )
        for name in ("fast", "slow")
    }

    def pair(data):
        return gates.pair_features(
            pca["slow"].transform(data["slow"]["decision"]), pca["fast"].transform(data["fast"]["decision"])
        )

    rows = []
    for kind in ("random_forest", "gradient_boosting", "mlp"):
        gate = gates.learned_gate(kind, seed).fit(pair(train)[decided], label[decided])
        rows.append({"method": f"gate_{kind}", "PDMS": gated_pdms(test, gate.predict(pair(test)).astype(bool))})
    attention = gates.AttentionGate(seed=seed).fit(
        (train["slow_tokens"][decided], train["fast"]["backbone"][decided]), label[decided]
    )
    prediction = attention.predict((test["slow_tokens"], test["fast"]["backbone"]))
    rows.append({"method": "gate_attention", "PDMS": gated_pdms(test, prediction)})
    return rows


def run_gating(
    fast_dir: str,
    slow_dir: str,
    out: str = "results/gating.json",
    seed: int = 0,
    train_limit: int | None = None,
    eval_limit: int | None = None,
    sae: SAEConfig = SAEConfig(),
    threads: int = 2,
) -> dict:
    """One seed of the gating table: an SAE on the train split's decision features, then the rules read
    from its energies and the learned gates, on test."""
    torch.set_num_threads(threads)
    fast, slow = DiffusionPlanner.load(fast_dir), DiffusionPlanner.load(slow_dir)
    train, val, test = (
        _branch_data(f"synthetic-{s}", train_limit if s == "train" else eval_limit, fast, slow)
        for s in ("train", "val", "test")
    )
    dim = train["fast"]["decision"].shape[1]
    model, sx, sy = train_sae(
        train["slow"]["decision"],
        train["fast"]["decision"],
        replace(sae, seed=seed, shared_dim=min(sae.shared_dim, dim), unique_dim=min(sae.unique_dim, dim)),
    )
    ind = {name: _indicators(model, sx, sy, data) for name, data in (("val", val), ("test", test))}
    rows, sweeps = rule_rows(val, test, ind)
    rows += learned_gate_rows(train, test, seed)
    label = train["slow"]["pdms"] > train["fast"]["pdms"]
    decided = train["slow"]["pdms"] != train["fast"]["pdms"]
    result = {
        "rows": rows,
        "tau_sweeps": sweeps,
        "seed": seed,
        "scenes": len(test["fast"]["pdms"]),
        "train_labels": {
            "slow_better": int(label[decided].sum()),
            "fast_better": int((~label & decided).sum()),
            "ties": int((~decided).sum()),
        },
    }
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("fast", nargs="?")
    parser.add_argument("slow", nargs="?")
    parser.add_argument("--out", default="results/gating.json")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--aggregate",
        nargs="+",
        default=None,
        metavar="FILE",
        help="instead: the table over seeds (mean +- spread) from finished gating files, written to --out",
    )


def _run(args) -> int:
    if args.aggregate:
        for row in aggregate_gating(args.aggregate, args.out)["rows"]:
            per_seed = " / ".join(f"{100 * v:.1f}" for v in row["per_seed"])
            print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f} +- {100 * row['spread']:.1f}  ({per_seed})")
        return 0
    if args.fast is None or args.slow is None:
        raise SpecError("rq3_gating needs FAST SLOW planner folders (or --aggregate FILE ...)")
    for row in run_gating(args.fast, args.slow, args.out, args.seed)["rows"]:
        print(f"{row['method']:>32}  PDMS {100 * row['PDMS']:.1f}")
    return 0


COMMAND = Command("the gating table: SAE-energy rules and learned gates against the oracle", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.rq3_gating")


if __name__ == "__main__":
    sys.exit(main())
