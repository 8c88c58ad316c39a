"""How much of the layered search's work lies past each plan's optimal length: the search keeps every node whose
depth plus bound is within the depth limit (10), where the depth-first peer's last iteration keeps those within
the optimal length only.  For random scenarios the planner's answers at depth 10, then each depth limit k = 1..10
for the whole batch: the nodes generated per scenario, by the answer's length, at depth 10 and at the limit of the
answer's own length (the same answer, checked), and what iterative deepening of the limit (k = 1, 2, ... until a
scenario is planned, as the peer deepens) would generate in all.

    python experiments/nodes_past_optimum.py [--n 1000] [--seed 3] [--actions paper]

Writes experiments/results/nodes_past_optimum/<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig
from nao_plan.planner import PlanBatch

OUT = Path(__file__).parent / "results" / "nodes_past_optimum"
DEPTH = PlannerConfig.depth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--actions", default=PlannerConfig.actions, choices=tuple(nao_plan.ACTION_SETS))
    args = ap.parse_args()
    started = time.perf_counter()
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    at = {k: nao_plan.Planner("nao", PlannerConfig(depth=k, actions=args.actions)).plan(scenarios)
          for k in range(1, DEPTH + 1)}
    full = at[DEPTH]
    planned = full.status == PlanBatch.PLANNED
    # Iterative deepening: each limit in turn until the scenario is planned (or the last limit).
    deepening = np.zeros(args.n)
    settled = np.zeros(args.n, bool)
    for k in range(1, DEPTH + 1):
        deepening += np.where(settled, 0, at[k].nodes_generated)
        settled |= at[k].status == PlanBatch.PLANNED
    rows = []
    for k in range(1, DEPTH + 1):
        mine = planned & (full.depth == k)
        if not mine.any():
            continue
        same = bool(np.all((at[k].status[mine] == PlanBatch.PLANNED) & (at[k].depth[mine] == k)
                           & np.isclose(at[k].duration[mine], full.duration[mine], atol=1e-3)))
        rows.append({"length": k, "scenarios": int(mine.sum()),
                     "nodes_at_limit_10": float(full.nodes_generated[mine].mean()),
                     "nodes_at_own_length": float(at[k].nodes_generated[mine].mean()), "same_answer": same})
    by_status = {name: {"scenarios": int((full.status == s).sum()), "nodes": float(
        full.nodes_generated[full.status == s].mean()) if (full.status == s).any() else 0}
                 for s, name in enumerate(PlanBatch.STATUS_NAMES)}
    summary = {"n": args.n, "seed": args.seed, "actions": args.actions, "by_status": by_status,
               "planned_nodes_at_own_length_share": float(sum(r["nodes_at_own_length"] * r["scenarios"] for r in rows)
                                                          / max(full.nodes_generated[planned].sum(), 1)),
               "planned_share_of_all_nodes": float(full.nodes_generated[planned].sum() / full.nodes_generated.sum()),
               "deepening_share": float(deepening.sum() / full.nodes_generated.sum()),
               "date": time.strftime("%Y-%m-%d"),
               "machine": f"{platform.machine()}, {jax.device_count()} JAX device(s)",
               "seconds": round(time.perf_counter() - started, 1)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{args.actions}.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    s = summary
    md = [f"# The layered search's nodes past the optimal length ({s['date']}, {s['machine']})", "",
          f"`python experiments/nodes_past_optimum.py --n {s['n']} --seed {s['seed']} --actions {s['actions']}` "
          f"({s['seconds']:.0f} s; `nao` table, capacity {PlannerConfig.capacity}, the defaults otherwise). "
          f"At depth 10: "
          + ", ".join(f"{v['scenarios']} {k} ({v['nodes']:.0f} nodes generated each)" for k, v in by_status.items())
          + ".", "",
          "| plan length | scenarios | nodes per scenario, limit 10 | at the limit of its own length | same answer |",
          "|---|---|---|---|---|"]
    md += [f"| {r['length']} | {r['scenarios']} | {r['nodes_at_limit_10']:.0f} | {r['nodes_at_own_length']:.0f} | "
           f"{'yes' if r['same_answer'] else 'no'} |" for r in rows]
    md += ["", f"The planned scenarios generate {s['planned_share_of_all_nodes']:.0%} of all nodes; at the limits of "
           f"their own lengths they would generate {s['planned_nodes_at_own_length_share']:.0%} of what they do at 10. "
           f"Deepening the limit one at a time, every scenario until planned (the no-plan and truncated ones to 10), "
           f"would generate {s['deepening_share']:.0%} of the nodes of one search at 10."]
    (OUT / f"{args.actions}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
