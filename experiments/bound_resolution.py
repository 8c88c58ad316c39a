"""How the resolution of the bound's tabulated cost-to-go (`nao_plan.layered.cost_to_go.Grid`) changes the search:
nodes, scenarios/s and answers, planners of each grid side by side in one process.

The planner builds its table with `cost_to_go.of_table`'s default grid; this script swaps that default while each
planner is made (one planner per grid, the same table, action set and `PlannerConfig` defaults otherwise), then
plans the same random scenarios with each in turn, alternating their order from batch to batch so that a drift of
the machine's speed falls on both.  It checks that every planner gives the same status, and the same duration
(to the millisecond) wherever a plan is found, among the answers every grid proves: a tighter bound prunes more,
never another answer, and may prove what a looser one leaves truncated at the widest capacity (counted).

    python experiments/bound_resolution.py [--actions full] [--grids 3:120:72,3:120:144] [--n 1000] [--batches 4]

Writes experiments/results/bound_resolution/<device>_<actions>.md.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan.layered import cost_to_go


def planner_with_grid(grid: cost_to_go.Grid, config: nao_plan.PlannerConfig) -> nao_plan.Planner:
    defaults = cost_to_go.of_table.__defaults__
    if not isinstance(defaults[0], cost_to_go.Grid):  # of_table(effects, tolerances, grid=Grid(), turn_towards=False)
        raise SystemExit("cost_to_go.of_table's first default is no longer its grid: update this script")
    cost_to_go.of_table.__defaults__ = (grid,) + defaults[1:]
    try:
        return nao_plan.Planner("nao", config)
    finally:
        cost_to_go.of_table.__defaults__ = defaults


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--actions", default="full", choices=tuple(nao_plan.ACTION_SETS))
    ap.add_argument("--grids", default="3:120:72,3:120:144", help="extent (m):cells:headings, comma-separated")
    ap.add_argument("--n", type=int, default=None, help="scenarios a batch (default 10 000, the full set 1 000)")
    ap.add_argument("--batches", type=int, default=4, help="timed batches per grid, seeds 11, 12, ...")
    args = ap.parse_args()
    nao_plan.use_cpu_cores()
    n = args.n or (1000 if args.actions == "full" else 10000)
    grids = []
    for text in args.grids.split(","):
        extent, cells, headings = text.split(":")
        grids.append(cost_to_go.Grid(float(extent), int(cells), int(headings)))
    config = nao_plan.PlannerConfig(actions=args.actions)
    planners, built = {}, {}
    for grid in grids:
        start = time.perf_counter()
        planners[grid] = planner_with_grid(grid, config)
        built[grid] = time.perf_counter() - start  # the table's build, or its load from the cache
        planners[grid].plan_batch(nao_plan.random_scenarios(jax.random.key(5), n))  # compiles
    rates = {g: [] for g in grids}
    nodes = {g: [] for g in grids}
    truncated = {g: 0 for g in grids}
    for b in range(args.batches):
        scenarios = nao_plan.random_scenarios(jax.random.key(11 + b), n)
        answers = {}
        for grid in (grids if b % 2 == 0 else grids[::-1]):
            start = time.perf_counter()
            answers[grid] = planners[grid].plan_batch(scenarios)
            rates[grid].append(n / (time.perf_counter() - start))
            nodes[grid].append(float(answers[grid].nodes_generated.mean()))
        first = answers[grids[0]]
        for grid, other in answers.items():
            truncated[grid] += int((other.status == nao_plan.PlanBatch.TRUNCATED).sum())
            # A tighter bound may prove what a looser one left truncated at the widest capacity; what both prove
            # must agree.
            proven = (first.status != nao_plan.PlanBatch.TRUNCATED) & (other.status != nao_plan.PlanBatch.TRUNCATED)
            if not np.array_equal(other.status[proven], first.status[proven]):
                raise SystemExit(f"grid {grid}: statuses differ from {grids[0]}'s (batch {b})")
            found = proven & first.found
            if not np.allclose(other.duration[found], first.duration[found], atol=1e-3, rtol=0):
                raise SystemExit(f"grid {grid}: durations differ from {grids[0]}'s (batch {b})")
        print(b, {f"{g.headings}h/{g.cells}c": f"{rates[g][-1]:.0f}/s, {nodes[g][-1]:.0f} nodes" for g in grids},
              flush=True)
    base = grids[0]
    device = jax.devices()[0]
    name = "cpu" if device.platform == "cpu" else device.device_kind.lower().replace(" ", "_")
    lines = [f"# The bound's table resolution ({time.strftime('%Y-%m-%d')}, {platform.machine()}, "
             f"{len(jax.devices())} {device.platform} devices, jax {jax.__version__})", "",
             f"`python experiments/bound_resolution.py --actions {args.actions} --grids {args.grids} --n {n} "
             f"--batches {args.batches}`: the `nao` table, `PlannerConfig` defaults but the action set; batches of "
             f"{n} random scenarios (seeds 11-{10 + args.batches}), the planners alternating. Where every grid's "
             "answer is proven, the same status and plan duration for all.", "",
             "| grid (extent m, cells, headings) | table MB | built or loaded, s | nodes a scenario, mean | "
             "truncated, all batches | scenarios/s, median | against the first |", "|---|---|---|---|---|---|---|"]
    for grid in grids:
        lines.append(f"| {grid.extent:g}, {grid.cells}, {grid.headings} | {table_megabytes(planners[grid]):.0f} | "
                     f"{built[grid]:.1f} | {np.mean(nodes[grid]):.0f} | {truncated[grid]} | "
                     f"{np.median(rates[grid]):.0f} | "
                     f"{np.median(rates[grid]) / np.median(rates[base]):.2f}x |")
    out = Path(__file__).parent / "results" / "bound_resolution" / f"{name}_{args.actions}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"written to {out}")


def table_megabytes(planner: nao_plan.Planner) -> float:
    """The size of the cost-to-go tables in the planner's bound."""
    return np.asarray(planner.model.rules.bound.cost.words).nbytes / 1e6


if __name__ == "__main__":
    main()
