"""How much faster than the planner's plans a plan of the same model can be: the planner finds the fewest actions
(then the fastest of those); an A* search over the same model (`nao_plan.reference.Reference`'s successors, float64)
finds the fastest plan of up to `--max-actions` actions, whatever its length.  The gap bounds what a time-optimal
objective could gain, before any physics: `nao-plan baseline` compares the planner's executions with the reactive
behaviour's, and this says whether the search leaves time on the table.

    python experiments/time_optimal.py [--n 40] [--seed 5] [--max-actions 14] [--budget 30]

Scenarios: `execute_plans.py`'s distribution (robot 0.3-2 m from the ball, target 2-6 m from it), planned as
`execute` plans (`EXECUTION_CONFIG`: the full set, the `nao` table).  A*'s heuristic is the planner's own tabulated
bound on the seconds still needed (`cost_to_go`, admissible; looked up in one jitted call per expansion); its
closed set merges states within 1 cm and 0.01 rad of the same sequel row, propositions and ball (so a faster plan
that only such a merge hides can be missed: the gap measured is a lower bound on A*'s side by at most that).  A
scenario A* does not settle within `--budget` seconds counts as unsettled.  Writes
experiments/results/time_optimal/cpu.md and .json.
"""

from __future__ import annotations

import argparse
import heapq
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

import nao_plan
from nao_plan import schema as schema_lib
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from nao_plan.layered import cost_to_go
from nao_plan.reference import Reference

OUT = Path(__file__).parent / "results" / "time_optimal"
MERGE_M, MERGE_RAD = 0.01, 0.01  # the closed set's resolution


def fastest_plan(ref: Reference, scenario: nao_plan.Scenario, seconds_to_go, rows, max_actions: int, budget: float):
    """A*: (seconds, actions, expansions) of the fastest plan of at most `max_actions` actions, None if there is none
    within them, or 'unsettled' past `budget` seconds of search."""
    names = ref.effects.names
    root = ref.root(scenario)
    start = time.perf_counter()
    heap = [(0.0, 0.0, 0, root, ())]
    closed, pushed = set(), 1
    while heap:
        if time.perf_counter() - start > budget:
            return "unsettled"
        _, elapsed, _, state, path = heapq.heappop(heap)
        if state.props["BallTarg"]:
            return elapsed, path, len(closed)
        key = (round(state.pose[0] / MERGE_M), round(state.pose[1] / MERGE_M), round(state.pose[2] / MERGE_RAD),
               state.row, tuple(state.props.values()), state.ball)
        if key in closed or len(path) >= max_actions:
            continue
        closed.add(key)
        children = [(a, ref.successor(scenario, state, a)) for a in range(len(names))]
        children = [(a, s) for a, s in children if s is not None]
        if not children:
            continue
        h = seconds_to_go(np.array([s.pose for _, s in children]), np.array(scenario.ball), np.array(scenario.target),
                          np.array([rows[a] for a, _ in children]))
        for (a, s), to_go in zip(children, np.asarray(h)):
            to_go = 0.0 if s.props["BallTarg"] else float(to_go)
            heapq.heappush(heap, (s.elapsed + to_go, s.elapsed, pushed, s, path + (names[a],)))
            pushed += 1
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--max-actions", type=int, default=14)
    ap.add_argument("--budget", type=float, default=30.0, help="seconds of A* per scenario at most")
    args = ap.parse_args()

    planner = nao_plan.Planner("nao", EXECUTION_CONFIG)
    cost = planner.model.rules.bound.cost
    # The planner's lookup, minus the slack it leaves for float32, as A*'s heuristic; rows: the sequel row a node
    # reached by each action is looked up in.
    slack = 1e-3
    seconds_to_go = jax.jit(jax.vmap(lambda pose, ball, target, row: cost_to_go.lookup(
        cost, pose[0], pose[1], jnp.cos(pose[2]), jnp.sin(pose[2]), ball[0], ball[1],
        *((target - ball) / jnp.linalg.norm(target - ball)), row)[1] - slack, (0, None, None, 0)))
    rows = np.asarray(cost.row_of_action)
    ref = Reference(planner.effects, schema_lib.get(EXECUTION_CONFIG.schema), EXECUTION_CONFIG.tolerances,
                    turn_towards=planner.options.turn_towards)
    batch = nao_plan.random_scenarios(jax.random.key(args.seed), args.n, robot_distance=(0.3, 2.0),
                                      target_distance=(2.0, 6.0))
    plans = planner.plan(batch)
    started = time.perf_counter()
    runs = []
    for i in tqdm(range(args.n), desc="A*"):
        scenario = nao_plan.Scenario(robot=tuple(map(float, batch.robot[i])), ball=tuple(map(float, batch.ball[i])),
                                     target=tuple(map(float, batch.target[i])))
        plan = plans[i]
        fastest = fastest_plan(ref, scenario, seconds_to_go, rows, args.max_actions, args.budget)
        run = {"planner_status": plan.status, "planner_seconds": plan.duration if plan.found else None,
               "planner_actions": plan.depth if plan.found else None}
        if fastest == "unsettled":
            run.update(astar="unsettled")
        elif fastest is None:
            run.update(astar="no_plan")
        else:
            seconds, actions, expanded = fastest
            run.update(astar="planned", astar_seconds=seconds, astar_actions=len(actions), astar_expanded=expanded)
        runs.append(run)
    both = [r for r in runs if r["planner_status"] == "planned" and r["astar"] == "planned"]
    saved = [1 - r["astar_seconds"] / r["planner_seconds"] for r in both]
    faster = [r for r in both if r["astar_seconds"] < r["planner_seconds"] - 0.05]
    summary = {"n": args.n, "seed": args.seed, "max_actions": args.max_actions, "budget_s": args.budget,
               "compared": len(both), "planner_mean_s": float(np.mean([r["planner_seconds"] for r in both])),
               "astar_mean_s": float(np.mean([r["astar_seconds"] for r in both])),
               "mean_saving": float(np.mean(saved)), "max_saving": float(np.max(saved)),
               "faster_by_over_0.05_s": len(faster),
               "astar_unsettled": sum(r["astar"] == "unsettled" for r in runs),
               "planner_not_planned": sum(r["planner_status"] != "planned" for r in runs),
               "machine": f"{platform.machine()}, {jax.device_count()} JAX device(s)", "date": time.strftime("%Y-%m-%d"),
               "seconds": round(time.perf_counter() - started, 1)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cpu.json").write_text(json.dumps({"summary": summary, "runs": runs}, indent=1))
    s = summary
    md = [f"# The planner's plans against the fastest plans of the same model ({s['date']}, {s['machine']})", "",
          f"`python experiments/time_optimal.py --n {s['n']} --seed {s['seed']} --max-actions {s['max_actions']} "
          f"--budget {s['budget_s']:g}` ({s['seconds']:.0f} s): {s['compared']} scenarios both planned (the planner "
          f"proved its answer; A* settled); {s['planner_not_planned']} the planner did not prove, "
          f"{s['astar_unsettled']} A* did not settle.", "",
          "| | mean plan, s | mean saving | largest saving | faster by > 0.05 s |", "|---|---|---|---|---|",
          f"| planner (fewest actions, then fastest) | {s['planner_mean_s']:.2f} | | | |",
          f"| A* (fastest, up to {s['max_actions']} actions) | {s['astar_mean_s']:.2f} | {s['mean_saving']:.2%} | "
          f"{s['max_saving']:.2%} | {s['faster_by_over_0.05_s']} of {s['compared']} |"]
    (OUT / "cpu.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
