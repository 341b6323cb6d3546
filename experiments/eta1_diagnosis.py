"""Why the `evaluated-plan` RL recipe wrecks the stochastic (eta = 1) planner while it improves the
deterministic one (`make bench-rl`, docs/experiments.md).

The recipe explores around the noise-free chain and only at its last DDIM step, so the head is
updated on the inputs that chain visits. An eta = 1 chain starts from noise and visits other inputs
at every step, where nothing constrains the updated head. The test is a head swap: the same eta = 1
chain (same noise, same seeds) with IL's head for the steps before `switch` and RL's from `switch`
on (`mixed_chain`). If the damage lies in the early, high-noise steps, running them with IL's head
and only the last steps with RL's restores the PDMS; if it lies in the last step (or the learnt
speed scale), it does not. Each variant also gets its sub-scores and how far its plans stray from
the same planner's eta = 0 plan.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np
import torch

from navplan.core.atomic import write_json
from navplan.envs.scene_cache import scene_cache
from navplan.evaluation.cli.commands import Command, pairs, positive_int, print_json, run_command
from navplan.evaluation.paired import seed_spread
from navplan.policies.base import stack_observations
from navplan.policies.branches import OBSERVATION
from navplan.policies.diffusion import ddim_mean, denormalize_trajectory
from navplan.policies.planner import DiffusionPlanner
from navplan.rl.data import mean_scores

SUBSCORES = ("NC", "DAC", "TTC", "EP", "C", "PDMS")


@torch.no_grad()
def encodings(first: DiffusionPlanner, last: DiffusionPlanner, obs: dict) -> tuple[dict, dict]:
    """Each planner's conditioning of `obs`, computed once for every chain over it."""
    first.eval(), last.eval()
    return first.encode(first.tensors(obs)), last.encode(last.tensors(obs))


@torch.no_grad()
def mixed_chain(
    first: DiffusionPlanner, last: DiffusionPlanner, conds: tuple[dict, dict], switch: int, seed: int, eta: float = 1.0
) -> np.ndarray:
    """[B, 8, 3] plans of one DDIM chain (`DiffusionPlanner.sample`'s defaults: std floor 1e-4, noise
    clip 1) whose steps k < `switch` run `first`'s head and the rest `last`'s, the last step's speed
    scale included; `conds` from `encodings`. The same noise as `plan(eta=eta, seed=seed)`, which
    `switch` 0 reproduces for `last` and `switch` = the step count for `first`."""
    generator = torch.Generator().manual_seed(seed)
    b = conds[0]["status"].shape[0]
    dtype = conds[0]["status"].dtype
    x = torch.randn((b, 8, 3), generator=generator, dtype=dtype)
    parameters = last.schedule.step_parameters(eta)
    for k, (t, a, a_prev, sigma) in enumerate(parameters):
        planner, cond = (first, conds[0]) if k < switch else (last, conds[1])
        eps, _ = planner.head(x, torch.full((b,), float(t), dtype=dtype), cond)
        mean, _ = ddim_mean(x, eps, a, a_prev, sigma)
        if k == len(parameters) - 1:
            mean = planner.head.scale_speed(mean, cond)
        noise = torch.randn((b, 8, 3), generator=generator, dtype=dtype).clamp(-1.0, 1.0)
        x = mean + max(sigma, 1e-4) * noise
    return denormalize_trajectory(x.clamp(-1.0, 1.0)).double().numpy()


def diagnose(il_dir: str, rl_dir: str, limit: int = 300, samples: int = 2, batch: int = 100) -> dict:
    """One IL / RL pair on the first `limit` test scenes: eta-0 and eta-1 scores of each, and the
    eta-1 head-swap curve (PDMS against the step from which RL's head runs; its displacements all
    from RL's eta-0 plan)."""
    il, rl = DiffusionPlanner.load(il_dir), DiffusionPlanner.load(rl_dir)
    cache = scene_cache("synthetic-test", OBSERVATION, limit)
    entries = [cache.get(i) for i in range(len(cache))]
    obs = stack_observations([e.observation for e in entries])
    chunks = [{k: v[i : i + batch] for k, v in obs.items()} for i in range(0, len(entries), batch)]
    steps = len(rl.schedule.step_parameters(1.0))
    conds = {(a, b): [encodings(a, b, c) for c in chunks] for a, b in ((il, il), (rl, rl), (il, rl), (rl, il))}

    def eta1(first, last, switch):
        pair = conds[(first, last)]
        runs = [
            np.concatenate([mixed_chain(first, last, pair[i], switch, seed=1000 * s + i) for i in range(len(chunks))])
            for s in range(samples)
        ]
        return np.stack(runs)  # [samples, N, 8, 3]

    def summary(plans_by_sample: np.ndarray, reference: np.ndarray | None = None) -> dict:
        scored = [mean_scores(cache, plans) for plans in plans_by_sample]
        row = {name: float(np.mean([s[name] for s in scored])) for name in SUBSCORES}
        if reference is not None:  # mean displacement of the poses from the eta-0 plan, metres
            row["ade_from_eta0_m"] = float(
                np.linalg.norm(plans_by_sample[..., :2] - reference[..., :2], axis=-1).mean()
            )
        return row

    eta0 = {name: p.plan_in_batches(obs) for name, p in (("il", il), ("rl", rl))}
    rows = {f"{name}_eta0": summary(plans[None]) for name, plans in eta0.items()}
    rows["il_eta1"] = summary(eta1(il, il, 0), eta0["il"])
    rows["rl_eta1"] = summary(eta1(rl, rl, 0), eta0["rl"])
    curve = [{"rl_from_step": 0, **rows["rl_eta1"]}]  # IL's head before the step, RL's from it on
    curve += [{"rl_from_step": s, **summary(eta1(il, rl, s), eta0["rl"])} for s in range(1, steps + 1)]
    rows["il_head_then_rl_last_step"] = {k: v for k, v in curve[steps - 1].items() if k != "rl_from_step"}
    rows["rl_head_then_il_last_step"] = summary(eta1(rl, il, steps - 1), eta0["il"])
    return {"il_dir": il_dir, "rl_dir": rl_dir, "branch": il.config.name, "scenes": len(entries)} | {
        "samples": samples,
        "steps": steps,
        "rows": rows,
        "switch_curve": curve,
        "speed_scale": None if rl.head.speed_log_scale is None else rl.head.speed_log_scale.exp().item(),
    }


def mean_rows(runs: Sequence[dict]) -> dict:
    """Each row's scores averaged over `runs`, with the PDMS spread over them (sample std: over seeds
    where the runs are one branch's seeds)."""
    return {
        name: {key: float(np.mean([r["rows"][name][key] for r in runs])) for key in row}
        | {"PDMS_spread": seed_spread(np.array([r["rows"][name]["PDMS"] for r in runs]))}
        for name, row in runs[0]["rows"].items()
    }


def run(pairs_: Sequence[tuple[str, str]], out: str, limit: int, samples: int, threads: int = 2) -> dict:
    torch.set_num_threads(threads)
    runs = [diagnose(il_dir, rl_dir, limit, samples) for il_dir, rl_dir in pairs_]
    branches = {r["branch"]: [x for x in runs if x["branch"] == r["branch"]] for r in runs}
    result = {"runs": runs, "mean": mean_rows(runs), "by_branch": {b: mean_rows(rs) for b, rs in branches.items()}}
    write_json(out, result)
    return result


def _arguments(parser) -> None:
    parser.add_argument("planners", nargs="+", help="IL RL [IL RL ...]: saved folders, one IL / RL pair per run")
    parser.add_argument("--out", default="results/eta1_diagnosis.json")
    parser.add_argument("--limit", type=positive_int, default=300, help="test scenes")
    parser.add_argument("--samples", type=positive_int, default=2, help="eta-1 chains per scene")


def _run(args) -> int:
    result = run(pairs(args.planners, "eta1_diagnosis"), args.out, args.limit, args.samples)
    print_json(
        {name: {"PDMS": row["PDMS"], "DAC": row["DAC"], "EP": row["EP"]} for name, row in result["mean"].items()}
    )
    return 0


COMMAND = Command("why RL's evaluated-plan recipe wrecks eta-1 sampling: a head swap along the chain", _arguments, _run)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m experiments.eta1_diagnosis")


if __name__ == "__main__":
    sys.exit(main())
