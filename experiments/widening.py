"""What searching truncated answers again wider (`PlannerConfig.widen_to`) buys and costs: for each action set, the
planner with its defaults against the same planner without widening (`widen_to=None`), in the same process, on the
same random scenarios.

For each: the share of answers proven (`planned` or `no_plan`, not `truncated`), the batch's scenarios per second
(the median of `--reps` timings, the two planners alternating), one plan's latency over different scenarios
(p50 / p95 / p99 / max, after `warm_up(1)`), and how the answers that widening changed changed (shorter, faster).

    python experiments/widening.py [--n 2000] [--seed 3] [--latency 200] [--reps 3] [--actions paper full]

Writes experiments/results/widening/<device>_<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import collections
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

OUT = Path(__file__).parent / "results" / "widening"
NARROW = None  # `widen_to` of the planner compared with the defaults


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=2000, help="random scenarios per action set")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--latency", type=int, default=200, help="scenarios planned one at a time (0: none)")
    ap.add_argument("--reps", type=int, default=3, help="timings of the batch per planner")
    ap.add_argument("--actions", nargs="+", choices=("paper", "full"), default=("paper", "full"))
    ap.add_argument("--effects", default="nao", choices=nao_plan.effects.TABLES)
    args = ap.parse_args()
    nao_plan.use_cpu_cores()  # a CPU's batch on every core (on an accelerator only the host's CPU devices)
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    rows = []
    for actions in args.actions:
        planners = {w: nao_plan.Planner(args.effects, PlannerConfig(actions=actions, widen_to=w))
                    for w in (PlannerConfig.widen_to, NARROW)}
        prepare, plans, batch_s = {}, {}, collections.defaultdict(list)
        for w, planner in planners.items():
            prepare[w] = timed(lambda: (planner.warm_up(args.n), args.latency and planner.warm_up(1)))
            plans[w] = planner.plan_batch(scenarios)  # the wider passes' compiles, where warm_up has not run them
        for _ in range(args.reps):
            for w, planner in planners.items():
                batch_s[w].append(timed(lambda: planner.plan_batch(scenarios)))
        latency = collections.defaultdict(list)
        for i in range(args.latency):
            for w, planner in planners.items():
                latency[w].append(timed(lambda: planner.plan(scenarios[i])))
        wide, narrow = plans[PlannerConfig.widen_to], plans[NARROW]
        changed = (wide.status != narrow.status) | (wide.depth != narrow.depth) | (wide.duration != narrow.duration)
        both = changed & wide.found & narrow.found
        for w, planner in planners.items():
            status = collections.Counter(plans[w].STATUS_NAMES[s] for s in plans[w].status)
            ms = 1e3 * np.asarray(latency[w]) if latency[w] else np.full(1, np.nan)
            row = {"actions": actions, "widen_to": w, "capacities": list(planner.capacities),
                   "proven": 1 - status["truncated"] / args.n, "status": dict(status),
                   "scenarios_per_s": args.n / float(np.median(batch_s[w])), "batch_s": batch_s[w],
                   "one_plan_ms": {q: float(np.percentile(ms, p)) for q, p in
                                   (("p50", 50), ("p95", 95), ("p99", 99), ("max", 100))},
                   "prepare_s": prepare[w]}
            if w == PlannerConfig.widen_to:
                row["changed"] = {"answers": int(changed.sum()),
                                  "shorter": int((both & (wide.depth < narrow.depth)).sum()),
                                  "faster_s_mean": float(np.mean(narrow.duration[both] - wide.duration[both]))
                                  if both.any() else 0.0,
                                  "newly_found": int((wide.found & ~narrow.found).sum())}
            rows.append(row)
            print(json.dumps(row), flush=True)
    device = jax.devices()[0]
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "device": device.device_kind,
            "devices": len(jax.devices()), "jax": jax.__version__, "date": time.strftime("%Y-%m-%d"), "n": args.n,
            "seed": args.seed, "effects": args.effects, "reps": args.reps, "latency": args.latency}
    name = "_".join(["cpu" if device.platform == "cpu" else re.sub(r"[^a-z0-9]+", "_", device.device_kind.lower())
                     .strip("_"), *args.actions])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    lines = [f"# Widening truncated answers ({meta['date']}, {meta['device']} x{meta['devices']}, jax {meta['jax']})",
             "", f"`python experiments/widening.py --n {args.n} --seed {args.seed} --latency {args.latency} --reps "
             f"{args.reps} --actions {' '.join(args.actions)}`: {args.n} random scenarios (`random_scenarios` "
             f"defaults), the `{args.effects}` table, `PlannerConfig` defaults but the action set and `widen_to`; "
             f"{meta['machine']}. Scenarios/s: the median of {args.reps} timings of the whole batch, the two planners "
             f"alternating; one plan: {args.latency} scenarios, the two alternating.", "",
             "| actions | widen_to (capacities) | proven | planned / no_plan / truncated | scenarios/s | "
             "one plan p50 / p95 / p99 / max ms | warm-up s |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        s, ms = row["status"], row["one_plan_ms"]
        base = next(r for r in rows if r["actions"] == row["actions"] and r["widen_to"] == NARROW)
        ratio = "" if row is base else f" ({row['scenarios_per_s'] / base['scenarios_per_s']:.2f}x)"
        lines.append(f"| {row['actions']} | {row['widen_to']} ({', '.join(map(str, row['capacities']))}) | "
                     f"{100 * row['proven']:.1f} % | {s.get('planned', 0)} / {s.get('no_plan', 0)} / "
                     f"{s.get('truncated', 0)} | {row['scenarios_per_s']:.0f}{ratio} | {ms['p50']:.2f} / "
                     f"{ms['p95']:.2f} / {ms['p99']:.2f} / {ms['max']:.1f} | {row['prepare_s']:.0f} |")
    lines += ["", "Answers widening changed (against `widen_to=None`):", ""]
    for row in rows:
        if "changed" in row:
            c = row["changed"]
            lines.append(f"- {row['actions']}: {c['answers']} of {args.n}; {c['newly_found']} found a plan where none "
                         f"was; of those with a plan before and after, {c['shorter']} shorter, "
                         f"{c['faster_s_mean']:.3f} s faster on average")
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
