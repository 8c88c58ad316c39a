"""The shared pool's size, A/B: whole batches (`Planner.plan`, both passes) of the default configuration with each
pool, interleaved in one process so that the machine's drift hits every pool alike, on every device JAX is given
(on a CPU one per core, `use_cpu_cores`), and each pool's answers against those of the capacity alone (no shared
pool).

    python experiments/benchmark_pools.py [--n 10000] [--pools 32,128] [--seeds 0,1,2] [--reps 3] [--actions paper]

Writes experiments/results/benchmark_planner/pools_ab_<device>.md and .json (another action set than `paper`:
pools_ab_<device>_<actions>.*).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import nao_plan

nao_plan.use_cpu_cores()

import jax  # noqa: E402  (after use_cpu_cores, which must run before JAX computes)
import numpy as np  # noqa: E402

from nao_plan import PlannerConfig  # noqa: E402

OUT = Path(__file__).parent / "results" / "benchmark_planner"


def same_answers(a: nao_plan.PlanBatch, b: nao_plan.PlanBatch) -> float:
    """The share of scenarios with the same status, length and duration (to 1 ms) in both batches."""
    same_time = np.isclose(a.duration, b.duration, atol=1e-3) | (np.isinf(a.duration) & np.isinf(b.duration))
    return float(np.mean((a.status == b.status) & (a.depth == b.depth) & same_time))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--pools", default="32,128")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--actions", default=PlannerConfig.actions, choices=tuple(nao_plan.ACTION_SETS))
    args = ap.parse_args()
    pools = [int(p) for p in args.pools.split(",")]
    planners = {pool: nao_plan.Planner("nao", PlannerConfig(actions=args.actions, pool=pool)) for pool in pools}
    alone = nao_plan.Planner("nao", PlannerConfig(actions=args.actions, pool=0))
    for planner in planners.values():
        planner.warm_up(args.n)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        scenarios = nao_plan.random_scenarios(jax.random.key(seed), args.n)
        reference = alone.plan(scenarios)
        rates = {pool: [] for pool in pools}
        for _ in range(args.reps):
            for pool, planner in planners.items():
                start = time.perf_counter()
                planner.plan(scenarios)
                rates[pool].append(args.n / (time.perf_counter() - start))
        for pool in pools:
            rows.append({"seed": seed, "pool": pool, "scenarios_per_s": rates[pool],
                         "median_per_s": float(np.median(rates[pool])),
                         "same_as_capacity_alone": same_answers(planners[pool].plan(scenarios), reference)})
        print({r["pool"]: round(r["median_per_s"]) for r in rows if r["seed"] == seed}, f"seed {seed}", flush=True)
    device = jax.devices()[0]
    name = "cpu" if device.platform == "cpu" else device.device_kind.lower().replace(" ", "_")
    meta = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {jax.device_count()} JAX device(s) "
            f"({device.device_kind})", "jax": jax.__version__, "n": args.n, "reps": args.reps, "actions": args.actions}
    if args.actions != PlannerConfig.actions:
        name = f"{name}_{args.actions}"
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"pools_ab_{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    base = pools[0]
    md = [f"# The shared pool's size, A/B ({meta['date']}, {meta['machine']}, jax {meta['jax']})", "",
          f"`python experiments/benchmark_pools.py --n {args.n} --pools {args.pools} --seeds {args.seeds} --reps "
          f"{args.reps} --actions {args.actions}`: the default configuration (`nao`, capacity "
          f"{PlannerConfig.capacity}) but the pool and the action set (`{args.actions}`); whole batches of "
          f"{args.n} random scenarios, the pools interleaved; the median of {args.reps} "
          f"timings each.", "",
          f"| seed | pool | scenarios/s (median) | against pool {base} | same answers as the capacity alone |",
          "|---|---|---|---|---|"]
    for r in rows:
        ref = next(x for x in rows if x["seed"] == r["seed"] and x["pool"] == base)["median_per_s"]
        md.append(f"| {r['seed']} | {r['pool']} | {r['median_per_s']:.0f} | {r['median_per_s'] / ref:.2f}x | "
                  f"{r['same_as_capacity_alone']:.2%} |")
    (OUT / f"pools_ab_{name}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
