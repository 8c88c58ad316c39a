"""How far the admissible bound (`layered.actions_to_go`, the tabulated cost-to-go included) falls below the truth
along optimal plans: for every proven plan of random scenarios, at each of its nodes, the actions still to go minus
the bound there, counted by the actions still to go.  The gap is what lets a layered search keep nodes that lead to
no plan as short as the optimum.

    python experiments/bound_gap.py [--n 1000] [--seed 5] [--actions paper]

Writes experiments/results/bound_gap/<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig
from nao_plan.layered import actions_to_go

OUT = Path(__file__).parent / "results" / "bound_gap"
GAPS = 4  # columns 0 ... GAPS - 1, the last counting every larger gap too


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--actions", default="paper", choices=tuple(nao_plan.ACTION_SETS))
    args = ap.parse_args()
    planner = nao_plan.Planner("nao", PlannerConfig(actions=args.actions))
    scenarios = planner.check(nao_plan.random_scenarios(jax.random.key(args.seed), args.n))
    plans = planner.plan_batch(scenarios)
    proven = np.flatnonzero(plans.status == plans.PLANNED)
    bound, options = planner.model.rules.bound, planner.options
    row_of_action = np.asarray(bound.cost.row_of_action) if bound.cost is not None else None
    counts = {}  # actions still to go -> [GAPS] nodes by gap
    for k in range(planner.config.depth):
        at = proven[plans.depth[proven] > k]
        if not at.size:
            break
        pose, ball, props = plans.poses[at, k], plans.ball[at, k], plans.props[at, k]
        to_target = scenarios.target[at] - ball
        unit = to_target / np.linalg.norm(to_target, axis=1, keepdims=True)
        # The node's row of the tabulated bound: the action that led to it (the start: standing).
        row = None if k == 0 or row_of_action is None else row_of_action[plans.actions[at, k - 1]]
        bounds = np.asarray(jax.vmap(lambda *a: actions_to_go(bound, options, *a), (0,) * 11 + (
            None if row is None else 0,))(pose[:, 0], pose[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2]), ball[:, 0],
                                           ball[:, 1], unit[:, 0], unit[:, 1], props[:, 0], props[:, 1], props[:, 2],
                                           row))
        to_go = plans.depth[at] - k
        if (bounds > to_go).any():
            raise AssertionError("the bound exceeds the actions to go: not admissible")
        for r, gap in zip(to_go, to_go - bounds):
            counts.setdefault(int(r), np.zeros(GAPS, int))[min(int(gap), GAPS - 1)] += 1
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "jax": jax.__version__,
            "date": time.strftime("%Y-%m-%d"), "n": args.n, "seed": args.seed, "actions": args.actions,
            "proven_plans": int(proven.size)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{args.actions}.json").write_text(json.dumps(
        {"meta": meta, "nodes_by_gap": {r: c.tolist() for r, c in sorted(counts.items())}}, indent=1) + "\n")
    lines = [f"# The bound's gap along optimal plans ({meta['date']}, {meta['machine']}, jax {meta['jax']})", "",
             f"`python experiments/bound_gap.py --n {args.n} --seed {args.seed} --actions {args.actions}`: the "
             f"{proven.size} plans proven `planned` of {args.n} random scenarios (the `nao` table, `PlannerConfig` "
             "defaults but the action set); each of their nodes counted by the actions still to go (the kick "
             "included) and by how many the bound falls short of them.", "",
             "| actions to go | nodes | " + " | ".join(f"short by {g}" for g in range(GAPS - 1))
             + f" | short by {GAPS - 1} or more |", "|---" * (GAPS + 2) + "|"]
    for r, c in sorted(counts.items()):
        lines.append(f"| {r} | {c.sum()} | " + " | ".join(str(v) for v in c) + " |")
    (OUT / f"{args.actions}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
