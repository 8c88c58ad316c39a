"""Planner benchmark: latency of one plan, batch throughput, the compiled recursive peer, the recursive reference,
and what pruning saves.

Every figure is measured in this run, on this machine, and written with the
machine's description to experiments/results/benchmark_planner/<device>.md and .json.
On a CPU it asks JAX for one device per core (`nao_plan.use_cpu_cores`), as
`nao-plan` does, and measures the largest batch on one device as well.  The peer (`nao_plan.CompiledIDDFS`: the
paper's search in C, what a developer would write instead) plans the same scenarios with the simple bound a user writes first and with
this project's bounds, on one core and on every core, and is checked against the planner's proven answers.

    python experiments/benchmark_planner.py [--reference 12] [--batches 1,1000,10000] [--effects nao] [--actions paper]
                                            [--peer-batch 10000] [--peer-simple 1000] [--pruning 1000] [--deep-calls N]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan.effects import DEFAULT_TABLE, TABLES
from nao_plan import PlannerConfig

OUT = Path(__file__).parent / "results" / "benchmark_planner"


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()], "date": time.strftime("%Y-%m-%d")}


def timed(fn, repeat: int) -> np.ndarray:
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batches", default="1,1000,10000")
    ap.add_argument("--reference", type=int, default=12, help="scenarios the recursive reference plans")
    ap.add_argument("--pruning", type=int, default=1000, help="scenarios of the pruning table (0: none)")
    ap.add_argument("--latency-calls", type=int, default=200)
    ap.add_argument("--peer-batch", type=int, default=10000, help="scenarios the peer plans with this project's bounds")
    ap.add_argument("--peer-simple", type=int, default=1000,
                    help="scenarios the peer plans with the simple bound; 0: none (with the full set one scenario can "
                         "cost it minutes: 186 s the slowest of 20 random ones, 2026-12-24)")
    ap.add_argument("--deep-calls", type=int, help="times the planner and the peer plan the deep scenario again "
                                                     "(default --latency-calls; the peer's full-set searches of it "
                                                     "take tens of ms to seconds)")
    ap.add_argument("--chunk", type=int, help="scenarios per device and call (default: the planner's, by platform)")
    ap.add_argument("--effects", default=DEFAULT_TABLE, choices=TABLES,
                    help="the effect table (default: the planner's)")
    ap.add_argument("--actions", default=PlannerConfig.actions, choices=tuple(nao_plan.ACTION_SETS),
                    help="the action set (default: the planner's)")
    args = ap.parse_args()
    nao_plan.use_cpu_cores()
    batches = [int(b) for b in args.batches.split(",")]
    results: dict = {"machine": machine(), "config": {"depth": 10, "actions": args.actions, "schema": "relaxed",
                                                      "capacity": PlannerConfig.capacity,
                                                      "effects": args.effects}}
    planner = nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions))
    # The platform's defaults, as the planner resolved them.
    results["config"] |= {"pool": planner.pools[0], "probe": planner.probe}
    results["config"]["chunk"] = args.chunk if args.chunk is not None else planner.chunk
    scenarios = nao_plan.random_scenarios(jax.random.key(0), max(batches + [1000]))

    # One plan, after compile: a scenario whose optimal plan is deep (the paper's 10 s horizon, paper actions).
    probe = planner.plan(scenarios.slice(0, 1000))
    deep = int(np.flatnonzero(probe.found & (probe.status == probe.PLANNED))[np.argmax(
        probe.depth[probe.found & (probe.status == probe.PLANNED)])])
    one = scenarios[deep]
    planner.warm_up(1)
    deep_calls = args.latency_calls if args.deep_calls is None else args.deep_calls
    latency = timed(lambda: planner.plan(one), deep_calls)
    results["one_plan"] = {"scenario": one.__dict__, "depth": planner.plan(one).depth,
                           "p50_ms": 1e3 * float(np.median(latency)), "p95_ms": 1e3 * float(np.percentile(latency, 95))}
    print(f"one plan (depth {results['one_plan']['depth']}): p50 {results['one_plan']['p50_ms']:.2f} ms, "
          f"p95 {results['one_plan']['p95_ms']:.2f} ms")
    # A control loop plans one scenario at a time, a different one each cycle: the spread over many.
    singles = [scenarios[i] for i in range(args.latency_calls)]
    each = np.array([timed(functools.partial(planner.plan, s), 1)[0] for s in singles])
    results["one_plan_each"] = {"scenarios": len(singles), "p50_ms": 1e3 * float(np.median(each)),
                                "p95_ms": 1e3 * float(np.percentile(each, 95)), "max_ms": 1e3 * float(each.max())}
    print(f"one plan each of {len(singles)} scenarios: p50 {results['one_plan_each']['p50_ms']:.2f} ms, "
          f"p95 {results['one_plan_each']['p95_ms']:.2f} ms, max {results['one_plan_each']['max_ms']:.2f} ms")

    throughput = {}
    every, first = jax.devices(), jax.devices()[:1]
    runs = [(b, every) for b in batches] + ([(max(batches), first)] if len(every) > 1 else [])
    for b, devices in runs:
        part = scenarios.slice(0, b)
        bench = nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions, chunk=args.chunk),
                                 devices=devices)
        bench.warm_up(b)
        seconds = float(np.min(timed(functools.partial(bench.plan, part), 3 if b >= 1000 else 20)))
        key = f"{b}" if devices is every else f"{b} on one device"
        # Devices given real scenarios: a single scenario runs on the first; a batch in chunks, one a device per call.
        used = 1 if b == 1 else min(len(devices), -(-b // bench.chunk_size(b)))
        throughput[key] = {"seconds": seconds, "scenarios_per_s": b / seconds, "devices": used}
        print(f"batch {key}: {b / seconds:.0f} scenarios/s ({seconds:.3f} s, {used} device(s))")
    results["throughput"] = throughput
    results["peer"] = peer(planner, scenarios, singles, one, throughput, max(batches),
                           {"project": args.peer_batch, "simple": args.peer_simple}, deep_calls)

    # The recursive reference (the paper's Fig. 2) on the first scenarios of the same batch.
    reference = nao_plan.Reference(planner.effects, planner.schema, planner.config.tolerances,
                                   planner.options.turn_towards)
    k = args.reference
    best_b = str(max(batches))
    if k:
        start = time.perf_counter()
        ref_plans = [reference.plan(scenarios[i], 10) for i in range(k)]
        ref_seconds = time.perf_counter() - start
        vec = planner.plan(scenarios.slice(0, k))
        agree = all(bool(vec.found[i]) == r.found and (not r.found or int(vec.depth[i]) == r.depth)
                    for i, r in enumerate(ref_plans) if vec.status[i] != vec.TRUNCATED)
        ratio = throughput[best_b]["scenarios_per_s"] * ref_seconds / k
        results["reference"] = {"scenarios": k, "seconds": ref_seconds, "scenarios_per_s": k / ref_seconds,
                                "nodes_mean": float(np.mean([r.nodes for r in ref_plans])),
                                "agrees_where_exact": agree, f"speedup_vs_batch_{best_b}": ratio}
        print(f"recursive reference: {k / ref_seconds:.2f} scenarios/s on {k} scenarios "
              f"({results['reference']['nodes_mean']:.0f} nodes each); batch {best_b} is {ratio:.0f}x faster; "
              f"agree: {agree}")

    pruning = {}
    part = scenarios.slice(0, args.pruning)
    variants = {"default (bounds, no duplicate pruning)": {},
                "with duplicate pruning (1 mm x 1 mrad)": {"dedup_cell": (1e-3, 1e-3)},
                "no tabulated bound": {"table_bound": False}, "no cone bound": {"cone_bound": False},
                "no time bound": {"time_bound": False}, "no planning-graph bound": {"graphplan_bound": False},
                "none": {"time_bound": False, "graphplan_bound": False, "table_bound": False}}
    for name, change in variants.items() if args.pruning else ():
        # One pass with room for every scenario's capacity, so that the counts show the pruning alone.
        p = nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions, pool=0, probe=0,
                                                         pruning=nao_plan.Pruning(**change))).plan(part)
        pruning[name] = {"nodes_generated_mean": float(p.nodes_generated.mean()),
                         "nodes_expanded_mean": float(p.nodes_expanded.mean()),
                         "planned": int((p.status == p.PLANNED).sum()), "no_plan": int((p.status == p.NO_PLAN).sum()),
                         "truncated": int((p.status == p.TRUNCATED).sum())}
        print(f"{name}: {pruning[name]}")
    results["pruning"] = pruning

    OUT.mkdir(parents=True, exist_ok=True)
    name = jax.devices()[0].device_kind.replace(" ", "_").lower() + f"_{args.effects}" + (
        "" if args.actions == PlannerConfig.actions else f"_{args.actions}")
    (OUT / f"{name}.json").write_text(json.dumps(results, indent=1, default=str) + "\n")
    m = results["machine"]
    lines = [f"Measured {m['date']} on {m['processor']}, {m['cpus']} CPUs, JAX devices {', '.join(m['devices'])}, "
             f"jax {m['jax']}; the `{args.actions}` action set, the `{args.effects}` effect table.", "",
             "| measurement | value |", "|---|---|",
             f"| one plan, depth {results['one_plan']['depth']}, p50 / p95 | {results['one_plan']['p50_ms']:.2f} / "
             f"{results['one_plan']['p95_ms']:.2f} ms |",
             f"| one plan each of {results['one_plan_each']['scenarios']} scenarios, p50 / p95 / max | "
             f"{results['one_plan_each']['p50_ms']:.2f} / {results['one_plan_each']['p95_ms']:.2f} / "
             f"{results['one_plan_each']['max_ms']:.2f} ms |"]
    lines += [f"| batch {b} | {v['scenarios_per_s']:.0f} scenarios/s ({v['devices']} device(s)) |"
              for b, v in throughput.items()]
    if k:
        ref = results["reference"]
        lines += [f"| recursive reference ({k} scenarios) | {ref['scenarios_per_s']:.2f} scenarios/s |",
                  f"| batch {best_b} / reference | {ref[f'speedup_vs_batch_{best_b}']:.0f}x |"]
    lines += peer_lines(results["peer"])
    lines += ["", f"| pruning ({args.pruning} scenarios, capacity 256, no shared pool) | nodes generated per scenario | "
              "planned | no_plan | truncated |", "|---|---|---|---|---|"] if pruning else []
    lines += [f"| {n} | {v['nodes_generated_mean']:.0f} | {v['planned']} | {v['no_plan']} | {v['truncated']} |"
              for n, v in pruning.items()]
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}/{name}.md and .json")


def peer(planner, scenarios, singles, deep, throughput: dict, batch: int, limits: dict, deep_calls: int) -> dict:
    """The compiled peer with each bound of `limits` but those of 0 scenarios: one plan (each of `singles`, and the
    deep one `deep_calls` times), the first scenarios of the batch (at most `limits[bound]`) on one core and on every
    core, its nodes, and its agreement with the planner where the planner proves its answer; with the planner's
    figures of this run beside it."""
    cores = os.cpu_count() or 1
    planner_rate = throughput[str(batch)]["scenarios_per_s"]
    planner_per_core = planner_rate / throughput[str(batch)]["devices"]  # per device: a core, or a GPU
    out = {}
    for bound in (b for b in ("simple", "project") if limits[b] > 0):
        peer_search = nao_plan.CompiledIDDFS.of_planner(planner, bound)
        n = min(batch, limits[bound])
        part = scenarios.slice(0, n)
        depth = planner.config.depth
        each = np.array([timed(functools.partial(peer_search.plan, s, depth), 1)[0] for s in singles[:n]])
        deep_times = timed(functools.partial(peer_search.plan, deep, depth), deep_calls)
        one_core = float(np.min(timed(functools.partial(peer_search.plan, part, depth), 3)))
        every_core = float(np.min(timed(functools.partial(peer_search.plan, part, depth, threads=cores), 3)))
        answers = peer_search.plan(part, depth)
        vec = planner.plan(part)
        proven = vec.status != vec.TRUNCATED
        same = (answers.found == vec.found) & (~vec.found | (answers.depth == vec.depth))
        out[bound] = {
            "scenarios": n, "one_plan_each_p50_ms": 1e3 * float(np.median(each)),
            "one_plan_each_p95_ms": 1e3 * float(np.percentile(each, 95)),
            "one_plan_each_max_ms": 1e3 * float(each.max()), "deep_p50_ms": 1e3 * float(np.median(deep_times)),
            "deep_p95_ms": 1e3 * float(np.percentile(deep_times, 95)),
            "one_core_scenarios_per_s": n / one_core, "every_core_scenarios_per_s": n / every_core, "cores": cores,
            "nodes_mean": float(answers.nodes.mean()), "proven_by_planner": int(proven.sum()),
            "agrees_where_proven": float(same[proven].mean()),
            "planner_per_core_over_peer_one_core": planner_per_core / (n / one_core),
            "planner_over_peer_every_core": planner_rate / (n / every_core)}
        p = out[bound]
        print(f"compiled peer, {bound} bound ({n} scenarios): one plan each p50 {p['one_plan_each_p50_ms']:.3f} ms, "
              f"p95 {p['one_plan_each_p95_ms']:.3f} ms, max {p['one_plan_each_max_ms']:.2f} ms; deep p50 "
              f"{p['deep_p50_ms']:.3f} ms; {p['one_core_scenarios_per_s']:.0f}/s on 1 core, "
              f"{p['every_core_scenarios_per_s']:.0f}/s on {cores}; {p['nodes_mean']:.0f} nodes; agrees on "
              f"{100 * p['agrees_where_proven']:.1f}% of the planner's {p['proven_by_planner']} proven answers; "
              f"planner per device / peer per core {p['planner_per_core_over_peer_one_core']:.2f}, planner / peer on "
              f"every core {p['planner_over_peer_every_core']:.2f}")
    return out


def peer_lines(peer_results: dict) -> list[str]:
    lines = ["", "| compiled peer (C, recursive IDDFS) | one plan each, p50 / p95 / max | deep one, p50 / p95 | "
             "1 core | every core | nodes per scenario | agrees where the planner proves | planner per device / peer "
             "per core | planner / peer on every core |", "|---|---|---|---|---|---|---|---|---|"]
    for bound, p in peer_results.items():
        lines.append(f"| {bound} bound ({p['scenarios']} scenarios) | {p['one_plan_each_p50_ms']:.3f} / "
                     f"{p['one_plan_each_p95_ms']:.3f} / {p['one_plan_each_max_ms']:.2f} ms | {p['deep_p50_ms']:.3f} / "
                     f"{p['deep_p95_ms']:.3f} ms | {p['one_core_scenarios_per_s']:.0f}/s | "
                     f"{p['every_core_scenarios_per_s']:.0f}/s ({p['cores']} threads) | {p['nodes_mean']:.0f} | "
                     f"{100 * p['agrees_where_proven']:.1f}% of {p['proven_by_planner']} | "
                     f"{p['planner_per_core_over_peer_one_core']:.2f}x | {p['planner_over_peer_every_core']:.2f}x |")
    return lines


if __name__ == "__main__":
    main()
