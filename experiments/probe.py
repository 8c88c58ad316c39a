"""What the probe (`PlannerConfig.probe`) buys and costs: the planner with a probe of `--probe` nodes a layer
against the same planner without one (`probe=0`), in the same process, on the same random scenarios, for each batch
size: scenarios/s (the best of `--reps` timings of the whole batch, the two planners alternating), the nodes
generated per scenario, and whether the answers are the same (status, length, duration and actions).

    python experiments/probe.py [--sizes 2000 10000] [--seed 3] [--reps 3] [--actions paper] [--probe 16]

Writes experiments/results/probe/<device>_<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig

OUT = Path(__file__).parent / "results" / "probe"
FIELDS = ("status", "depth", "duration", "actions")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=(2000, 10000), help="batch sizes")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--reps", type=int, default=3, help="timings of each batch per planner")
    ap.add_argument("--actions", default="paper", choices=tuple(nao_plan.ACTION_SETS))
    ap.add_argument("--probe", type=int, default=16, help="the probe's nodes a layer")
    ap.add_argument("--effects", default="nao", choices=nao_plan.effects.TABLES)
    args = ap.parse_args()
    nao_plan.use_cpu_cores()  # a CPU's batch on every core (on an accelerator only the host's CPU devices)
    planners = {p: nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions, probe=p))
                for p in (args.probe, 0)}
    prepare = {}
    for p, planner in planners.items():
        start = time.perf_counter()
        planner.warm_up(*args.sizes)
        prepare[p] = time.perf_counter() - start
    rows = []
    for n in args.sizes:
        scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), n)
        plans = {p: planner.plan_batch(scenarios) for p, planner in planners.items()}  # the wider passes' compiles
        seconds = {p: [] for p in planners}
        for _ in range(args.reps):
            for p, planner in planners.items():
                start = time.perf_counter()
                planner.plan_batch(scenarios)
                seconds[p].append(time.perf_counter() - start)
        probed, plain = plans[args.probe], plans[0]
        row = {"n": n, "status": np.bincount(plain.status, minlength=3).tolist(),
               "same": {f: float(np.mean(np.all((getattr(probed, f) == getattr(plain, f)).reshape(n, -1), 1)))
                        for f in FIELDS},
               **{k: {p: v for p, v in values.items()} for k, values in (
                   ("scenarios_per_s", {p: n / min(s) for p, s in seconds.items()}),
                   ("seconds", seconds),
                   ("nodes_generated", {p: float(plans[p].nodes_generated.mean()) for p in planners}))}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    device = jax.devices()[0]
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "device": device.device_kind,
            "devices": len(jax.devices()), "jax": jax.__version__, "date": time.strftime("%Y-%m-%d"),
            "seed": args.seed, "effects": args.effects, "actions": args.actions, "probe": args.probe,
            "reps": args.reps, "warm_up_s": prepare}
    name = "_".join(["cpu" if device.platform == "cpu" else re.sub(r"[^a-z0-9]+", "_", device.device_kind.lower())
                     .strip("_"), args.actions])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    lines = [f"# The probe ({meta['date']}, {meta['device']} x{meta['devices']}, jax {meta['jax']})", "",
             f"`python experiments/probe.py --sizes {' '.join(map(str, args.sizes))} --seed {args.seed} --reps "
             f"{args.reps} --actions {args.actions} --probe {args.probe}`: random scenarios (`random_scenarios` "
             f"defaults), the `{args.effects}` table, `PlannerConfig` defaults but the action set and the probe; "
             f"{meta['machine']}. Scenarios/s: the best of {args.reps} timings of the batch, the two planners "
             f"alternating. Warm-up (every pass of every size compiled): {prepare[args.probe]:.0f} s with the probe, "
             f"{prepare[0]:.0f} s without (its programs then compiled already but the probe's).", "",
             f"| scenarios | planned / no_plan / truncated | scenarios/s, probe {args.probe} | without | ratio | "
             "nodes generated per scenario, probe / without | same answers |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        rate, nodes = row["scenarios_per_s"], row["nodes_generated"]
        same = min(row["same"].values())
        lines.append(f"| {row['n']} | {' / '.join(map(str, row['status']))} | {rate[args.probe]:.0f} | {rate[0]:.0f} | "
                     f"**{rate[args.probe] / rate[0]:.2f}x** | {nodes[args.probe]:.0f} / {nodes[0]:.0f} | "
                     f"{100 * same:.1f} % |")
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
