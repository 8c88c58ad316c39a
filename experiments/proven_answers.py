"""How many answers the table planner proves, and what the tabulated bound (`nao_plan.layered.cost_to_go`) costs and
saves: with and without it (`Pruning.table_bound`), in the same run, for both action sets and both effect
tables, at the default settings.

For each case: the share of random scenarios proven (`planned` or `no_plan`, not `truncated`), the batch
throughput, and one plan's latency over different scenarios (p50 / p95), after compile.

    python experiments/proven_answers.py [--n 2000] [--seed 3] [--latency 200] [--actions paper] [--tables nao]
                                         [--capacity 1024]

Writes experiments/results/proven_answers/<device>.md and .json (<device>_<actions>_<tables>[_capacity<C>].* for
some cases).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig

OUT = Path(__file__).parent / "results" / "proven_answers"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=2000, help="random scenarios per case")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--latency", type=int, default=200, help="scenarios planned one at a time per case")
    ap.add_argument("--actions", nargs="+", choices=("paper", "full"), default=("paper", "full"))
    ap.add_argument("--tables", nargs="+", choices=("analytic", "nao"), default=("analytic", "nao"))
    ap.add_argument("--capacity", type=int, default=PlannerConfig.capacity,
                    help="nodes kept per layer and scenario (default: the planner's)")
    args = ap.parse_args()
    nao_plan.use_cpu_cores()
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    tables = {label: effects for label, effects in (("analytic", "analytic"), ("nao (calibrated)", "nao"))
              if effects in args.tables}
    rows = []
    for actions in args.actions:
        for table, effects in tables.items():
            for table_bound in (False, True):
                config = PlannerConfig(actions=actions, pruning=nao_plan.Pruning(table_bound=table_bound),
                                       capacity=args.capacity)
                start = time.perf_counter()
                planner = nao_plan.Planner(effects, config)
                planner.warm_up(args.n)
                planner.warm_up(1)
                prepare = time.perf_counter() - start
                planner.plan(scenarios)
                start = time.perf_counter()
                plans = planner.plan(scenarios)
                seconds = time.perf_counter() - start
                latency = []
                for i in range(args.latency):
                    one = scenarios[i]
                    start = time.perf_counter()
                    planner.plan(one)
                    latency.append(time.perf_counter() - start)
                status = collections.Counter(planner_status(plans))
                row = {"actions": actions, "table": table, "table_bound": table_bound,
                       "proven": 1 - status["truncated"] / args.n, "status": dict(status),
                       "scenarios_per_s": args.n / seconds, "one_plan_p50_ms": 1e3 * float(np.median(latency)),
                       "one_plan_p95_ms": 1e3 * float(np.percentile(latency, 95)),
                       "nodes_generated_mean": float(plans.nodes_generated.mean()), "prepare_s": prepare}
                rows.append(row)
                print(json.dumps(row), flush=True)
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "devices": [str(d) for d in jax.devices()],
            "date": time.strftime("%Y-%m-%d"), "n": args.n, "seed": args.seed,
            "distribution": "nao_plan.random_scenarios defaults", "config": f"PlannerConfig defaults (depth "
            f"{PlannerConfig.depth}, the platform's pool and probe) but actions, table_bound and capacity {args.capacity}"}
    OUT.mkdir(parents=True, exist_ok=True)
    name = jax.devices()[0].device_kind.replace(" ", "_").lower()
    if (tuple(args.actions), tuple(args.tables)) != (("paper", "full"), ("analytic", "nao")):
        name = "_".join([name, *args.actions, *args.tables])
    if args.capacity != PlannerConfig.capacity:
        name += f"_capacity{args.capacity}"
    (OUT / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    lines = [f"{args.n} random scenarios (seed {args.seed}, `random_scenarios` defaults), `PlannerConfig` defaults "
             f"but the action set, the tabulated bound and capacity {args.capacity}; {meta['date']}, "
             f"{meta['machine']}, JAX devices {', '.join(meta['devices'])}.  Ratios are against the same case "
             f"without the table, this run.", "",
             "| actions | table | tabulated bound | proven | planned / no_plan / truncated | scenarios/s | one plan "
             "p50 / p95 ms | nodes generated | build + compile s |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        base = next(r for r in rows if r["actions"] == row["actions"] and r["table"] == row["table"]
                    and not r["table_bound"])
        ratio = "" if row is base else f" ({row['scenarios_per_s'] / base['scenarios_per_s']:.2f}x)"
        s = row["status"]
        lines.append(f"| {row['actions']} | {row['table']} | {'on' if row['table_bound'] else 'off'} | "
                     f"{100 * row['proven']:.1f}% | {s.get('planned', 0)} / {s.get('no_plan', 0)} / "
                     f"{s.get('truncated', 0)} | {row['scenarios_per_s']:.0f}{ratio} | {row['one_plan_p50_ms']:.2f} / "
                     f"{row['one_plan_p95_ms']:.2f} | {row['nodes_generated_mean']:.0f} | {row['prepare_s']:.0f} |")
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def planner_status(plans: nao_plan.PlanBatch) -> list[str]:
    return [plans.STATUS_NAMES[s] for s in plans.status]


if __name__ == "__main__":
    main()
