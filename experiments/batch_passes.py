"""Where a batch's time goes by pass: the scenarios each pass of `Planner.plan_batch` searches (the first over the
whole batch, then the pool's cuts and each widened capacity, `Planner.passes`) and its seconds, timed around the
planner's one-pass method, for repeated plans of the same random batch after `warm_up`.

    python experiments/batch_passes.py [--n 10000] [--chunk CHUNK] [--capacity 256] [--repeats 3] [--actions paper]

Prints one line a repeat; `docs/measurements.md`'s "Where a batch of 10 000 goes by pass" and the GPU paragraph quote it.
"""

from __future__ import annotations

import argparse
import time

import jax

import nao_plan
from nao_plan import PlannerConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--chunk", type=int, default=None, help="PlannerConfig.chunk (default: the platform's)")
    ap.add_argument("--capacity", type=int, default=PlannerConfig.capacity, help="PlannerConfig.capacity")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--actions", default=PlannerConfig.actions, help="PlannerConfig.actions")
    args = ap.parse_args()
    nao_plan.use_cpu_cores()
    planner = nao_plan.Planner("nao", PlannerConfig(chunk=args.chunk, capacity=args.capacity, actions=args.actions))
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    planner.warm_up(args.n)
    print(f"{jax.devices()[0].device_kind}, {len(planner.devices)} device(s), chunk {planner.chunk}; passes "
          "(capacity, slots a scenario, scenarios a call, of them real): "
          + ", ".join(f"({p.capacity}, {p.slots}, {p.scenarios}, {p.rows})" for p in planner.passes(args.n)))
    one_pass, log = planner._plan_at, []

    def timed(batch, previous, step, progress, limit, limit_seconds):
        start = time.perf_counter()
        answer = one_pass(batch, previous, step, progress, limit, limit_seconds)
        log.append((step.capacity, step.slots, len(batch), time.perf_counter() - start))
        return answer

    planner._plan_at = timed
    for _ in range(args.repeats):
        log.clear()
        start = time.perf_counter()
        plans = planner.plan(scenarios)
        total = time.perf_counter() - start
        counts = {name: int((plans.status == code).sum()) for name, code in (
            ("planned", plans.PLANNED), ("no_plan", plans.NO_PLAN), ("truncated", plans.TRUNCATED))}
        print(f"{args.n} scenarios in {total:.3f} s ({counts}); "
              + "; ".join(f"capacity {c} ({s} slots): {m} scenarios {t:.3f} s" for c, s, m, t in log), flush=True)


if __name__ == "__main__":
    main()
