"""What the probe (`PlannerConfig.probe`) and the shared pool's size (`PlannerConfig.pool`) buy and cost: a planner
for each of `--configs` (PROBE:POOL, the first the baseline), in the same process, on the same random scenarios, for
each batch size: scenarios/s (the median and the best of `--reps` timings of the whole batch, the planners taking
turns), the nodes generated per scenario, whether the answers are those of the first (status, length and duration;
and the actions, where plans that tie may differ: `Planner.passes`), and each planner's warm-up (every pass of every
size compiled).

    python experiments/probe.py [--sizes 1000 10000] [--configs 0:128 16:64 16:48] [--seed 5] [--reps 4] \
        [--actions paper]

Writes experiments/results/probe/<device>_<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig

OUT = Path(__file__).parent / "results" / "probe"
# An answer's worth (a tie of length and time may differ in its actions, `Planner.passes`), then its plan.
VALUE, PLAN = ("status", "depth", "duration"), ("actions",)


def probe_pool(text: str) -> tuple[int, int]:
    """'PROBE:POOL' as two integers (`PlannerConfig` checks their ranges)."""
    try:
        probe, pool = map(int, text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--configs: PROBE:POOL, two integers (got {text!r})") from None
    return probe, pool


def same(plans, base, fields) -> float:
    """The share of scenarios whose `fields` are those of `base`; the depth only where both found a plan (that of an
    answer without one is the deepest layer its search reached, which a tighter bound lowers)."""
    n = len(base.status)
    equal = lambda f: np.all((getattr(plans, f) == getattr(base, f)).reshape(n, -1), 1) | (
        (f == "depth") & ~plans.found & ~base.found)
    return float(np.mean(np.all([equal(f) for f in fields], 0)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=(1000, 10000), help="batch sizes")
    ap.add_argument("--configs", type=probe_pool, nargs="+", default=((0, 128), (16, 64), (16, 48)),
                    help="PROBE:POOL of each planner, the first the baseline")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--reps", type=int, default=4, help="timings of each batch per planner")
    ap.add_argument("--actions", default="paper", choices=tuple(nao_plan.ACTION_SETS))
    ap.add_argument("--effects", default="nao", choices=nao_plan.effects.TABLES)
    args = ap.parse_args()
    if len(set(args.configs)) != len(args.configs):
        ap.error(f"--configs: each PROBE:POOL once (got {args.configs})")
    nao_plan.use_cpu_cores()  # a CPU's batch on every core (on an accelerator only the host's CPU devices)
    names = [f"{probe}:{pool}" for probe, pool in args.configs]
    planners = {name: nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions, probe=probe, pool=pool))
                for name, (probe, pool) in zip(names, args.configs)}
    warm_up = {}
    for name, planner in planners.items():
        start = time.perf_counter()
        planner.warm_up(*args.sizes)
        warm_up[name] = time.perf_counter() - start
    rows = []
    for n in args.sizes:
        scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), n)
        plans = {name: planner.plan_batch(scenarios) for name, planner in planners.items()}
        seconds = {name: [] for name in planners}
        for _ in range(args.reps):
            for name, planner in planners.items():
                start = time.perf_counter()
                planner.plan_batch(scenarios)
                seconds[name].append(time.perf_counter() - start)
        base = plans[names[0]]
        row = {"n": n, "status": np.bincount(base.status, minlength=3).tolist(), "seconds": seconds,
               "median_per_s": {k: n / statistics.median(s) for k, s in seconds.items()},
               "best_per_s": {k: n / min(s) for k, s in seconds.items()},
               "nodes_generated": {k: float(p.nodes_generated.mean()) for k, p in plans.items()},
               **{f"same_{what}": {k: same(p, base, fields) for k, p in plans.items()}
                  for what, fields in (("value", VALUE), ("plan", VALUE + PLAN))}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    device = jax.devices()[0]
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "device": device.device_kind,
            "devices": len(jax.devices()), "jax": jax.__version__, "date": time.strftime("%Y-%m-%d"),
            "seed": args.seed, "effects": args.effects, "actions": args.actions, "configs": names,
            "reps": args.reps, "warm_up_s": warm_up}
    name = "_".join(["cpu" if device.platform == "cpu" else re.sub(r"[^a-z0-9]+", "_", device.device_kind.lower())
                     .strip("_"), args.actions])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    lines = [f"# The probe and the shared pool ({meta['date']}, {meta['device']} x{meta['devices']}, jax {meta['jax']})",
             "", f"`python experiments/probe.py --sizes {' '.join(map(str, args.sizes))} --configs {' '.join(names)} "
             f"--seed {args.seed} --reps {args.reps} --actions {args.actions}`: random scenarios (`random_scenarios` "
             f"defaults), the `{args.effects}` table, `PlannerConfig` defaults but the action set, the probe and the "
             f"pool (PROBE:POOL); {meta['machine']}. Scenarios/s: the median (and best) of {args.reps} timings of the "
             "batch, the planners taking turns; the ratio is of the medians, against the first. Warm-up (every pass "
             "of every size compiled, the planners in this order, so that a later one may find its programs' shapes "
             "compiled): " + ", ".join(f"{k} {s:.0f} s" for k, s in warm_up.items()) + ".", "",
             "| scenarios | planned / no_plan / truncated | PROBE:POOL | scenarios/s | ratio | "
             "nodes generated per scenario | same status, and a plan's length and time | same actions too |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for k in names:
            ratio = row["median_per_s"][k] / row["median_per_s"][names[0]]
            lines.append(f"| {row['n']} | {' / '.join(map(str, row['status']))} | {k} | "
                         f"{row['median_per_s'][k]:.0f} ({row['best_per_s'][k]:.0f}) | **{ratio:.2f}x** | "
                         f"{row['nodes_generated'][k]:.0f} | {100 * row['same_value'][k]:.1f} % | "
                         f"{100 * row['same_plan'][k]:.1f} % |")
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
