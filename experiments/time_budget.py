"""A single plan under a time budget (`Planner.plan(..., time_budget=...)`): random scenarios planned one at a time
with each budget in turn (and none), the latency's p50 / p95 / max, the share of answers proven, and whether every
proven answer is the one without a budget.  The programs of every capacity are compiled first (`warm_up(1)`).

    python experiments/time_budget.py [--actions full] [--n 300] [--seed 9] [--budgets 0,0.005,0.01,0.015]

Writes experiments/results/time_budget/<device>_<actions>.md.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from nao_plan import PlannerConfig

OUT = Path(__file__).parent / "results" / "time_budget"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--actions", default="full")
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--seed", type=int, default=9)
    ap.add_argument("--budgets", default="0,0.005,0.01,0.015", help="seconds, comma-separated; none is always run")
    args = ap.parse_args()
    budgets = [None] + [float(b) for b in args.budgets.split(",")]
    planner = nao_plan.Planner("nao", PlannerConfig(actions=args.actions))
    planner.warm_up(1)
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n)
    latency = {b: [] for b in budgets}
    answers = {b: [] for b in budgets}
    for i in range(args.n):
        scenario = scenarios[i]
        # Each budget in turn on the same scenario, the order rotated so that none always runs first.
        for b in budgets[i % len(budgets):] + budgets[:i % len(budgets)]:
            start = time.perf_counter()
            plan = planner.plan(scenario, time_budget=b)
            latency[b].append(time.perf_counter() - start)
            answers[b].append((plan.status, plan.actions, round(plan.duration, 3)))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    device = jax.devices()[0]
    lines = [f"# A single plan under a time budget ({time.strftime('%Y-%m-%d')}, commit {commit}, "
             f"{platform.machine()}, {device.platform} ({getattr(device, 'device_kind', '')}), jax {jax.__version__})",
             "",
             f"`python experiments/time_budget.py --actions {args.actions} --n {args.n} --seed {args.seed} --budgets "
             f"{args.budgets}`: {args.n} random scenarios, `PlannerConfig` defaults but the action set (widening to "
             f"{planner.config.widen_to}), each planned with every budget in turn; every program compiled first.",
             "",
             "| time budget | p50 / p95 / max (ms) | proven | proven answers the same as without a budget |",
             "|---|---|---|---|"]
    for b in budgets:
        ms = 1e3 * np.array(latency[b])
        proven = [a[0] != "truncated" for a in answers[b]]
        same = sum(a == u for a, u, p in zip(answers[b], answers[None], proven) if p)
        lines.append(f"| {'none' if b is None else f'{1e3 * b:g} ms'} | {np.percentile(ms, 50):.2f} / "
                     f"{np.percentile(ms, 95):.2f} / {ms.max():.2f} | {np.mean(proven):.1%} | "
                     f"{same} of {sum(proven)} |")
    text = "\n".join(lines) + "\n"
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    name = "cpu" if device.platform == "cpu" else device.device_kind.lower().replace(" ", "_")
    (OUT / f"{name}_{args.actions}.md").write_text(text)


if __name__ == "__main__":
    main()
