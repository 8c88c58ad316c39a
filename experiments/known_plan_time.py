"""The known plan's time as a bound of the searches after a batch's first (`Problem.limit_seconds`), A/B in one
process: each batch planned with it and without it (every later pass given no time limit, as before 2026-12-24), the
two alternating, on the same compiled programs (the limit is an argument, not a shape); the nodes generated, the
seconds, and whether every answer is the same.

    python experiments/known_plan_time.py [--actions full] [--n 2000] [--seeds 11,12,13] [--reps 1] [--single 0]

`--single K`: also K single plans (the first seed's first K scenarios), each with and without in turn.

Writes experiments/results/known_plan_time/<device>_<actions>.md.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import time
from pathlib import Path

import nao_plan

nao_plan.use_cpu_cores()

import jax  # noqa: E402  (after use_cpu_cores, which must run before JAX computes)
import numpy as np  # noqa: E402

from nao_plan import PlannerConfig  # noqa: E402

OUT = Path(__file__).parent / "results" / "known_plan_time"


def same_answers(a: nao_plan.PlanBatch, b: nao_plan.PlanBatch) -> bool:
    """Every status, length, duration and action the same."""
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("status", "depth", "duration", "actions"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--actions", default="full")
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", default="11,12,13")
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--single", type=int, default=0, help="single plans timed each way")
    args = ap.parse_args()
    planner = nao_plan.Planner("nao", PlannerConfig(actions=args.actions))
    planner.warm_up(args.n)
    one_pass = planner._plan_at
    without = lambda *a: one_pass(*a[:-1], np.full(len(a[0]), np.inf))  # every pass given no time limit
    rows, all_same = [], True
    for seed in map(int, args.seeds.split(",")):
        scenarios = nao_plan.random_scenarios(jax.random.key(seed), args.n)
        runs = {"with": [], "without": []}
        for rep in range(args.reps):
            # Alternating, each order in turn, so that the machine's drift hits both alike.
            for name in (("with", "without") if (seed + rep) % 2 else ("without", "with")):
                planner._plan_at = one_pass if name == "with" else without
                start = time.perf_counter()
                plans = planner.plan(scenarios)
                runs[name].append((time.perf_counter() - start, plans))
        planner._plan_at = one_pass
        same = all(same_answers(runs["with"][0][1], p) for _, p in runs["with"] + runs["without"])
        all_same &= same
        best = {k: min(t for t, _ in v) for k, v in runs.items()}
        nodes = {k: int(v[0][1].nodes_generated.sum()) for k, v in runs.items()}
        statuses = np.bincount(runs["with"][0][1].status, minlength=3)
        rows.append(f"| {seed} | {nodes['with'] / 1e6:.1f} M / {nodes['without'] / 1e6:.1f} M "
                    f"({nodes['with'] / nodes['without']:.2f}) | {best['with']:.2f} / {best['without']:.2f} s "
                    f"({best['without'] / best['with']:.2f}x) | {statuses[0]} / {statuses[1]} / {statuses[2]} | "
                    f"{'yes' if same else 'NO'} |")
        print(rows[-1], flush=True)
    single = []
    if args.single:
        planner.warm_up()
        scenarios = nao_plan.random_scenarios(jax.random.key(int(args.seeds.split(",")[0])), args.single)
        times, same = {"with": [], "without": []}, True
        for i in range(args.single):
            answers = {}
            for name in (("with", "without") if i % 2 else ("without", "with")):
                planner._plan_at = one_pass if name == "with" else without
                start = time.perf_counter()
                answers[name] = planner.plan(scenarios[i])
                times[name].append(time.perf_counter() - start)
            same &= all(getattr(answers["with"], f) == getattr(answers["without"], f)
                        for f in ("status", "actions", "durations", "steps", "depth", "duration"))
        planner._plan_at = one_pass
        all_same &= same
        ms = {k: 1e3 * np.asarray(v) for k, v in times.items()}
        single = ["", f"{args.single} single plans, each with and without in turn, p50 / p95 / max: with "
                  + " / ".join(f"{np.percentile(ms['with'], q):.2f}" for q in (50, 95, 100)) + " ms, without "
                  + " / ".join(f"{np.percentile(ms['without'], q):.2f}" for q in (50, 95, 100))
                  + f" ms; the same plans: {'yes' if same else 'NO'}.", ""]
        print(single[1], flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    device = jax.devices()[0].device_kind.replace(" ", "_").lower()
    text = "\n".join([
        f"# The known plan's time in the searches after the first ({time.strftime('%Y-%m-%d')}, commit {commit}, "
        f"{platform.machine()}, {len(planner.devices)} JAX device(s) of {device})", "",
        f"`python experiments/known_plan_time.py --actions {args.actions} --n {args.n} --seeds {args.seeds} --reps "
        f"{args.reps}" + (f" --single {args.single}" if args.single else "") + f"`: {args.n} random scenarios a "
        "seed, `PlannerConfig` defaults but the action set, each batch planned with `Problem.limit_seconds` and "
        "without it (the fastest of the repeats).", "",
        "| seed | nodes generated, with / without | seconds, with / without (speed-up) | planned / no_plan / truncated "
        "| same answers |", "|---|---|---|---|---|", *rows, "", *single])
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{device}_{args.actions}.md"
    path.write_text(text)
    print(f"wrote {path}; every answer the same: {all_same}")


if __name__ == "__main__":
    main()
