"""The physics-built search's cost: physics steps per second of its layers against plain rollouts of the same
engine at the same batch, and scenarios per second.

Plain rollouts: `--batch` robots walking one second (`engine.run`, the controller in the loop), as the search's
walking primitives are rolled out.  The search: `--scenarios` random scenarios near the ball planned in physics
(`PhysicsPlanner`, depth `--depth`), once to compile and once timed; its physics steps are those its layers rolled
out (walks and kicks).  Both in this run, on this machine, with the engine `--engine` (c: MuJoCo's C engine on every
core; mjx: MJX on the default device).  Writes experiments/results/benchmark_physics_search/<engine>_<device>.md
and .json.

    python experiments/benchmark_physics_search.py --engine c --batch 256 --scenarios 8 --depth 3
    python experiments/benchmark_physics_search.py --engine mjx --batch 8192 --scenarios 64 --depth 3   # a GPU
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

OUT = Path(__file__).parent / "results" / "benchmark_physics_search"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--batch", type=int, default=256, help="robots of the plain rollout")
    ap.add_argument("--scenarios", type=int, default=8)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--capacity", type=int, default=16)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--mjx-batch", type=int, help="MJX: every call in chunks of this many robots (one compiled shape "
                    "per run length)")
    args = ap.parse_args(argv)
    import nao_plan
    from nao_plan.envs.nao import motion, rollouts
    from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner

    engine = rollouts.CEngine() if args.engine == "c" else rollouts.MjxEngine(batch=args.mjx_batch)
    steps_per_tick = engine.addresses.substeps
    # Plain rollouts: the batch walks straight for a second, once to compile, once timed.
    robots = engine.standing(np.zeros((args.batch, 3)), np.full((args.batch, 2), 50.0))
    actions = np.repeat(motion.primitive_action("straight")[None], args.batch, 0)
    start = time.perf_counter()
    engine.run(robots, actions, 50)
    print(f"plain rollouts compiled and run once in {time.perf_counter() - start:.1f} s", flush=True)
    start = time.perf_counter()
    engine.run(robots, actions, 50)
    plain_seconds = time.perf_counter() - start
    plain = args.batch * 50 * steps_per_tick / plain_seconds
    print(f"plain rollouts: {args.batch} robots x 1 s in {plain_seconds:.2f} s: {plain:,.0f} steps/s", flush=True)

    config = dataclasses.replace(PHYSICS_CONFIG, depth=args.depth, capacity=args.capacity, chunk=args.scenarios)
    planner = PhysicsPlanner(config, engine=engine)
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.scenarios, robot_distance=(0.3, 1.5),
                                          target_distance=(2.0, 5.0))
    start = time.perf_counter()
    planner.plan_batch(scenarios)  # compiles what this batch's layers need
    print(f"search compiled and run once in {time.perf_counter() - start:.1f} s", flush=True)
    costs = []
    start = time.perf_counter()
    plans = planner.plan_batch(scenarios, progress=costs.append)
    search_seconds = time.perf_counter() - start
    steps = sum(c.physics_steps for c in costs)
    layer_seconds = sum(c.seconds for c in costs)
    search = steps / layer_seconds
    result = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
                    "device": str(jax.devices()[0].device_kind), "date": time.strftime("%Y-%m-%d")},
        "engine": args.engine, "mjx_batch": args.mjx_batch, "plain_batch": args.batch, "plain_steps_per_s": plain,
        "scenarios": args.scenarios, "depth": args.depth, "capacity": args.capacity,
        "layers": [c._asdict() for c in costs], "search_seconds": search_seconds,
        "search_steps_per_s": search, "ratio_to_plain": search / plain,
        "scenarios_per_s": args.scenarios / search_seconds,
        "planned": int(plans.found.sum()), "status": {n: int((plans.status == i).sum())
                                                       for i, n in enumerate(plans.STATUS_NAMES)},
    }
    device = result["machine"]["device"].lower().replace(" ", "_")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{args.engine}_{device}.json").write_text(json.dumps(result, indent=1) + "\n")
    lines = [f"# Physics-built search vs plain rollouts ({result['machine']['date']}, {result['machine']['device']}, "
             f"{os.cpu_count()} CPUs, engine {args.engine})", "",
             "| measurement | value |", "|---|---|",
             f"| plain rollouts, {args.batch} robots walking 1 s | {plain:,.0f} physics steps/s |",
             f"| search, {args.scenarios} scenarios, depth {args.depth}, capacity {args.capacity} | "
             f"{search:,.0f} physics steps/s in its layers ({search / plain:.0%} of plain) |",
             f"| rollouts per layer | {[c.rollouts for c in costs]} |",
             f"| search time | {search_seconds:.2f} s ({result['scenarios_per_s']:.3g} scenarios/s; "
             f"{result['planned']} planned) |"]
    (OUT / f"{args.engine}_{device}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
