"""Plans checked in full physics: random scenarios planned with the calibrated table, each executed in
MuJoCo's C engine with the monitor (`nao_plan.envs.execute`), with both action sets (otherwise
`execute.EXECUTION_CONFIG`).

    python experiments/execute_plans.py [--n 100] [--seed 3] [--sets full,paper] [--effects FILE] [--name results]

Scenarios: the ball uniform on the field, the robot 0.3-2 m from it, the target 2-6 m from the ball;
the first `--n` that the planner plans with the full set, executed with each set (a set that has no
plan for a scenario counts as `no_plan`).  `--effects`: another effect table (default the shipped one).
Writes experiments/results/execute_plans/{NAME.md,NAME.json}.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import nao_plan
from nao_plan.envs import execute
from nao_plan.envs.nao import calibrate
from nao_plan.envs.nao.execute import EXECUTION_CONFIG, OUTCOMES

OUT = Path(__file__).parent / "results" / "execute_plans"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--sets", default="full,paper", help="action sets, comma-separated (the first picks the scenarios)")
    ap.add_argument("--effects", type=Path, default=calibrate.EFFECTS_FILE, help="the effect table (JSON)")
    ap.add_argument("--name", default="results", help="the results files' name")
    ap.add_argument("--goal-probability", type=float, default=EXECUTION_CONFIG.tolerances.goal_probability,
                    help="Tolerances.goal_probability of the plans (default: EXECUTION_CONFIG's)")
    ap.add_argument("--heading", type=float, default=EXECUTION_CONFIG.tolerances.heading,
                    help="Tolerances.heading (BallDir, rad) of the plans (default: EXECUTION_CONFIG's)")
    args = ap.parse_args()
    effects = nao_plan.EffectModel.load(args.effects)
    sets = args.sets.split(",")
    tolerances = dataclasses.replace(EXECUTION_CONFIG.tolerances, goal_probability=args.goal_probability,
                                     heading=args.heading)
    planners = {name: nao_plan.Planner(effects, dataclasses.replace(EXECUTION_CONFIG, actions=name,
                                                                    tolerances=tolerances)) for name in sets}
    pool = nao_plan.random_scenarios(jax.random.key(args.seed), 20 * args.n, robot_distance=(0.3, 2.0),
                                     target_distance=(2.0, 6.0))
    planned = planners[sets[0]].plan(pool)
    chosen = np.flatnonzero(planned.found)[:args.n]
    results = {}
    for name, planner in planners.items():
        runs = []
        start = time.perf_counter()
        for i in tqdm(chosen, desc=name, unit="run"):
            run = execute(pool[int(i)], planner=planner)
            runs.append({"scenario": int(i), "outcome": run.outcome, "kicked_to_target": run.kicked_to_target,
                         "planned_s": float(run.plans[0].duration), "time_to_kick_s": run.time_to_kick,
                         "replans": run.replans, "reasons": list(run.reasons)})
        counts = collections.Counter(r["outcome"] for r in runs)
        scored = [r for r in runs if r["outcome"] == "scored" and r["kicked_to_target"]]
        results[name] = {"runs": runs, "outcomes": {o: counts.get(o, 0) for o in OUTCOMES},
                         "replans_mean": float(np.mean([r["replans"] for r in runs])),
                         "time_over_plan_median": (float(np.median([r["time_to_kick_s"] / r["planned_s"]
                                                                    for r in scored])) if scored else None),
                         "seconds": time.perf_counter() - start}
    OUT.mkdir(parents=True, exist_ok=True)
    meta = {"n": len(chosen), "seed": args.seed, "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
            "date": time.strftime("%Y-%m-%d"), "effects_file": str(args.effects), "sequels": effects.after is not None,
            "tolerances": dataclasses.asdict(tolerances),
            "effects": dict(effects.provenance)}
    (OUT / f"{args.name}.json").write_text(json.dumps({"meta": meta, **results}, indent=1) + "\n")
    lines = [f"{len(chosen)} random scenarios (seed {args.seed}) that the {sets[0]} set plans, executed in MuJoCo's C "
             f"engine with the monitor; {meta['date']}, {meta['machine']}; effect table `{args.effects.name}` "
             f"(calibrated {meta['effects'].get('date', '?')}, {'with' if meta['sequels'] else 'without'} sequels); "
             f"ball clearance {tolerances.ball_clearance} m, goal probability {tolerances.goal_probability}, BallDir "
             f"heading {tolerances.heading} rad.",
             "",
             "| action set | " + " | ".join(OUTCOMES) + " | re-plans per run | time to kick / planned (median, "
             "scored) |", "|---" * (len(OUTCOMES) + 3) + "|"]
    for name, r in results.items():
        ratio = r["time_over_plan_median"]
        lines.append(f"| {name} | " + " | ".join(str(r["outcomes"][o]) for o in OUTCOMES)
                     + f" | {r['replans_mean']:.1f} | {'-' if ratio is None else f'{ratio:.2f}'} |")
    (OUT / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
