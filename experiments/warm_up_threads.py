"""A fresh planner's warm-up for a batch (every pass's program compiled), its programs compiled one after the
other or side by side in threads, as `Planner.warm_up` does on an accelerator.  Run once per mode, each in a fresh
process (a process compiles a configuration once):

    python experiments/warm_up_threads.py serial [--batch 65536]
    python experiments/warm_up_threads.py threads [--batch 65536]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import time

import jax

from nao_plan import PlannerConfig
from nao_plan.planner import NO_PREVIOUS, Planner
from nao_plan.scenario import Scenario, as_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("mode", choices=("serial", "threads"))
    ap.add_argument("--batch", type=int, default=65536)
    args = ap.parse_args()
    planner = Planner("nao", PlannerConfig())
    start = as_batch(Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(4.0, 0.0)))
    planner._check_passes(args.batch)
    steps = list({(p.single, p.slots, p.scenarios): p for p in planner.passes(args.batch)}.values())

    def run(step):
        return jax.block_until_ready(planner._program(step)(*planner._arguments(
            start.pad_to(planner._devices(step) * step.scenarios), NO_PREVIOUS, step)))

    clock = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(len(steps) if args.mode == "threads" else 1) as threads:
        list(threads.map(run, steps))
    print(f"{jax.devices()[0].device_kind}: {args.mode}, {len(steps)} programs, warm-up "
          f"{time.perf_counter() - clock:.1f} s")


if __name__ == "__main__":
    main()
