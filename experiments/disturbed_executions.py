"""Plans executed in a world that does not keep still: a random push on the robot and a random move of the ball
during each run, the monitor re-planning (`nao_plan.envs.execute` with `push` and `move_ball`).

    python experiments/disturbed_executions.py [--n 200] [--seed 7] [--push 1.0] [--name results]

Scenarios: `nao-plan baseline`'s (the ball on the field, the robot 0.3-2 m from it, the target 2-6 m beyond it), all
of them, not only those the planner plans.  Each run, drawn from its own generator (seed, scenario): a horizontal
push on the torso of U(0, `--push`) N s in a uniform direction at U(0.5, 4) s, and the ball put U(0.2, 0.6) m away
in a uniform direction (kept on the field and out of the target) at U(0.5, 4) s; the planner `execute`'s default
(the `nao` table, `EXECUTION_CONFIG`).  Writes experiments/results/disturbed_executions/{NAME.md,NAME.json}.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import nao_plan
from nao_plan.cli import BASELINE_ROBOT_DISTANCE, BASELINE_TARGET_DISTANCE
from nao_plan.envs import execute
from nao_plan.envs.nao.execute import EXECUTION_CONFIG, OUTCOMES, calibrated_planner

OUT = Path(__file__).parent / "results" / "disturbed_executions"


def disturbances(scenario: nao_plan.Scenario, rng: np.random.Generator, push_max: float):
    """A push (time s, (x, y) N s) and a ball move (time s, (x, y)) for one run."""
    angle = rng.uniform(-math.pi, math.pi)
    push = (float(rng.uniform(0.5, 4.0)), tuple(float(v) for v in rng.uniform(0, push_max) * np.array(
        [math.cos(angle), math.sin(angle)])))
    hx, hy = EXECUTION_CONFIG.field.half_extent
    radius = EXECUTION_CONFIG.tolerances.target_radius
    for _ in range(100):
        angle, distance = rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 0.6)
        point = np.asarray(scenario.ball) + distance * np.array([math.cos(angle), math.sin(angle)])
        if abs(point[0]) <= hx and abs(point[1]) <= hy and math.dist(point, scenario.target) > radius + 0.1:
            break
    else:
        point = np.asarray(scenario.ball)
    return push, (float(rng.uniform(0.5, 4.0)), tuple(float(v) for v in point))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--push", type=float, default=1.0, help="the largest push (N s; default 1)")
    ap.add_argument("--name", default="results", help="the results files' name")
    args = ap.parse_args()
    nao_plan.use_cpu_cores()
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n, robot_distance=BASELINE_ROBOT_DISTANCE,
                                          target_distance=BASELINE_TARGET_DISTANCE)
    planner = calibrated_planner()
    plans = planner.plan_batch(scenarios)
    runs, start = [], time.perf_counter()
    for i in tqdm(range(args.n), unit="run"):
        scenario = scenarios[i]
        push, move = disturbances(scenario, np.random.default_rng([args.seed, i]), args.push)
        run = execute(scenario, plan=plans[i], planner=planner, push=push, move_ball=move)
        runs.append({"scenario": i, "push": push, "move_ball": move, "outcome": run.outcome,
                     "kicked_to_target": run.kicked_to_target,
                     "time_to_kick_s": run.time_to_kick if math.isfinite(run.time_to_kick) else None,
                     "replans": run.replans, "reasons": list(run.reasons)})
    seconds = time.perf_counter() - start
    counts = collections.Counter(r["outcome"] for r in runs)
    causes = collections.Counter(reason.split(" ")[1] + " " + reason.split(" ")[2] for r in runs
                                 for reason in r["reasons"])
    meta = {"n": args.n, "seed": args.seed, "push_max_Ns": args.push, "machine": f"{platform.machine()}, "
            f"{os.cpu_count()} CPUs", "date": time.strftime("%Y-%m-%d"), "seconds": round(seconds, 1),
            "effects": dict(planner.effects.provenance)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{args.name}.json").write_text(json.dumps({"meta": meta, "outcomes": dict(counts), "runs": runs},
                                                      indent=1) + "\n")
    lines = [f"{args.n} random scenarios (seed {args.seed}), each executed in MuJoCo's C engine with the monitor, "
             f"a push of up to {args.push:g} N s and a ball move of 0.2-0.6 m during the run; {meta['date']}, "
             f"{meta['machine']}, {seconds:.0f} s.", "",
             "| " + " | ".join(OUTCOMES) + " | scored | re-plans per run |", "|---" * (len(OUTCOMES) + 2) + "|",
             "| " + " | ".join(str(counts.get(o, 0)) for o in OUTCOMES)
             + f" | {counts.get('scored', 0) / args.n:.1%} | {np.mean([r['replans'] for r in runs]):.2f} |", "",
             "Why the monitor re-planned (first words of each reason): "
             + ", ".join(f"{k} {v}" for k, v in causes.most_common()) + "."]
    (OUT / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
