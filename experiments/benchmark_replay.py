"""The open-loop physics check of a sweep's sample (`nao_plan.envs.replay_batch`) in MJX against MuJoCo's C engine on
every core: the same plans in the same run, the seconds each took, and how often the two engines' outcomes agree.

    python experiments/benchmark_replay.py N [C_PLANS]     # e.g. 4096 256 on a GPU host; default C_PLANS 64

Plans N random scenarios (`random_scenarios`' defaults, seed 0) with the default planner, replays every plan found
in MJX twice (the first call compiles) and the first C_PLANS of them in the C engine, and prints one block; the runs'
blocks are kept in experiments/results/batch_replay/.
"""

import os
import platform
import sys
import time

import jax
import numpy as np

import nao_plan
from nao_plan.envs import replay_batch


def main() -> None:
    n = int(sys.argv[1])
    c_plans = int(sys.argv[2]) if len(sys.argv) > 2 else 64
    planner = nao_plan.Planner("nao")
    scenarios = nao_plan.random_scenarios(jax.random.key(0), n)
    plans = planner.plan(scenarios)
    rows = np.flatnonzero(plans.found)
    scenarios, plans = scenarios.take(rows), plans.take(rows)
    print(f"{n} random scenarios, {len(rows)} planned (nao table, {planner.config.actions} set); "
          f"{jax.devices()[0].device_kind} x {jax.device_count()}, {os.cpu_count()} cores, {platform.machine()}")

    def timed(engine, count):
        start = time.perf_counter()
        out = replay_batch(scenarios.take(np.arange(count)), plans.take(np.arange(count)), engine)
        return out, time.perf_counter() - start

    first, compiled = timed("mjx", len(rows))
    print(f"MJX, first call (compiles included): {compiled:.1f} s", flush=True)
    again, warm = timed("mjx", len(rows))
    by_c, c_seconds = timed("c", min(c_plans, len(rows)))
    m = len(by_c.outcome)
    same = again.outcome[:m] == by_c.outcome
    tally = lambda outcome: ", ".join(f"{o} {int((outcome == o).sum())}" for o in np.unique(outcome))
    repeat = (first.outcome == again.outcome).mean()
    print(f"MJX: {len(rows)} plans in {compiled:.1f} s with its compiles, {warm:.1f} s warm "
          f"({len(rows) / warm:.1f} plans/s); the two calls' outcomes the same: {repeat:.1%}")
    print(f"C engine on {os.cpu_count()} cores: {m} plans in {c_seconds:.1f} s ({m / c_seconds:.1f} plans/s); "
          f"MJX warm / C engine per plan: {(len(rows) / warm) / (m / c_seconds):.2f}x")
    print(f"outcomes, MJX: {tally(again.outcome)}; of the {m} run in both, MJX {tally(again.outcome[:m])}, "
          f"C {tally(by_c.outcome)}; the same outcome in {same.mean():.1%}")


if __name__ == "__main__":
    main()
