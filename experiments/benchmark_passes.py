"""Each pass of a batch timed on its own: the shared pool's first pass, then the second pass of the scenarios it cut
(room for their whole capacity) in calls of `Planner.chunk_size` and in calls of 64 scenarios (the rule before
2026-12-21), with both second passes' answers compared.

    python experiments/benchmark_passes.py N CHUNK [POOL]     # e.g. 100000 65536 on a GPU

Prints one line; the GPU runs' lines are kept in experiments/results/benchmark_planner/second_pass_chunk_*.log.
"""

import dataclasses
import sys
import time

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig
from nao_plan.planner import NO_PREVIOUS


def main() -> None:
    n, chunk = int(sys.argv[1]), int(sys.argv[2])
    pool = int(sys.argv[3]) if len(sys.argv) > 3 else None  # None: the platform's default
    planner = nao_plan.Planner("nao", PlannerConfig(chunk=chunk, pool=pool))
    batch = planner.check(nao_plan.random_scenarios(jax.random.key(0), n))
    planner.warm_up(n)

    def timed(*args, **kwargs):
        start = time.perf_counter()
        out = planner._plan_at(*args, **kwargs)
        return out, time.perf_counter() - start

    passes = planner.passes(n)
    (_, cut), first = timed(batch, NO_PREVIOUS, passes[0], None)
    head = f"{n} scenarios, chunk {chunk}, pool {pool}: first pass {first:.3f} s ({n / first:.0f}/s), {cut.sum()} cut"
    if not cut.any() or len(planner.pools) == 1:
        print(head + "; no second pass")
        return
    again = batch.take(np.flatnonzero(cut))
    size = passes[1].scenarios
    (wide, _), second = timed(again, NO_PREVIOUS, passes[1], None)
    calls_of_64 = dataclasses.replace(passes[1], scenarios=min(planner.chunk, 64), rows=min(planner.chunk, 64))
    timed(again.slice(0, 1), NO_PREVIOUS, calls_of_64, None)  # its compile
    (narrow, _), second_64 = timed(again, NO_PREVIOUS, calls_of_64, None)
    same = all(np.array_equal(getattr(wide, f), getattr(narrow, f)) for f in wide._array_fields())
    print(f"{head}; second pass in calls of {size}: {second:.3f} s, of 64: {second_64:.3f} s; same answers: {same}; "
          f"whole batch {n / (first + second):.0f}/s against {n / (first + second_64):.0f}/s")


if __name__ == "__main__":
    main()
