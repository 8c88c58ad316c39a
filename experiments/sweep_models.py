"""How the schema and the action set change what is solvable: one sweep per combination, same scenarios.

    python experiments/sweep_models.py [--n 2000] [--seed 0] [--effects nao]

Writes experiments/results/sweep_models/{results.md,results.json}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import nao_plan
from nao_plan import PlannerConfig
from nao_plan.effects import DEFAULT_TABLE, TABLES

OUT = Path(__file__).parent / "results" / "sweep_models"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--capacity", type=int, default=PlannerConfig.capacity)
    ap.add_argument("--effects", default=DEFAULT_TABLE, choices=TABLES,
                    help="the effect table (default: the planner's)")
    args = ap.parse_args()
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    combos = [("paper", "paper"), ("relaxed", "paper_left"), ("relaxed", "paper"), ("relaxed", "full")]
    rows, results = [], {}
    for schema, actions in combos:
        planner = nao_plan.Planner(args.effects, PlannerConfig(schema=schema, actions=actions, capacity=args.capacity))
        start = time.perf_counter()
        with tqdm(total=args.n, desc=f"{schema}/{actions}", unit="scenario") as bar:
            plans = planner.plan_batch(scenarios, progress=bar.update)
        seconds = time.perf_counter() - start
        counts = {name: int((plans.status == code).sum()) for code, name in enumerate(plans.STATUS_NAMES)}
        found = plans.found
        results[f"{schema}/{actions}"] = {
            "status": counts, "solved": int(found.sum()), "seconds": seconds,
            "depth_histogram": np.bincount(plans.depth[found], minlength=11).tolist(),
            "duration_mean_s": float(plans.duration[found].mean()) if found.any() else None}
        mean_duration = results[f"{schema}/{actions}"]["duration_mean_s"] or float("nan")
        rows.append(f"| {schema} | {actions} | {found.mean():.1%} | {counts['planned']} | {counts['no_plan']} | "
                    f"{counts['truncated']} | {mean_duration:.2f} |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps({"n": args.n, "seed": args.seed, "capacity": args.capacity,
                                                  "results": results}, indent=1) + "\n")
    table = [f"{args.n} random scenarios (seed {args.seed}; ball uniform on the field, robot 0.5-5 m from it, target "
             f"1-7 m from the ball), depth 10, capacity {args.capacity}, the `{args.effects}` effect table.", "",
             "| schema | actions | solved | planned | no_plan | truncated | mean plan duration (s) |",
             "|---|---|---|---|---|---|---|"] + rows
    (OUT / "results.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
