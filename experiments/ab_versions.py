"""The planner of another commit against the working tree's, in one process on the same random scenarios: each
batch size timed `--reps` times per version, the two taking turns (AB, then BA), wall-clock and the process's CPU
time; the warm-up of each (every pass of the sizes compiled); and whether the answers are the same (status, length
and time; the actions too).  This VM's speed drifts by up to 2x within minutes, so that only the two versions
timed side by side in one process compare (the CPU time is reported too: time the VM's host takes from the guest
does not count in it).

    python experiments/ab_versions.py --base COMMIT [--sizes 10000] [--actions paper] [--reps 6] [--seed 5]

`--base`: a commit of this repository (its `nao_plan` is extracted with `git archive`), or a folder holding a
`nao_plan` package (where there is no git, as on the device machine).  The other version is the `nao_plan` that
Python imports.  Both run with `PlannerConfig` defaults but the action set.  Writes
experiments/results/ab_versions/<device>_<actions>.md and .json.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import io
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import nao_plan
from probe import PLAN, VALUE, same  # this folder's script: an answer's worth, its plan, and the share that agree

OUT = Path(__file__).parent / "results" / "ab_versions"
BASE = "nao_plan_base"  # the name the base version is imported under


def import_base(base: str):
    """The `nao_plan` of `base` (a commit or a folder) imported as `BASE`: its files copied into a temporary folder,
    its imports of itself renamed (only those: its file formats' names stay, so that it reads the same tables)."""
    into = Path(tempfile.mkdtemp(prefix="ab_versions_"))
    atexit.register(shutil.rmtree, into, True)
    if Path(base, "nao_plan").is_dir():
        shutil.copytree(Path(base, "nao_plan"), into / BASE)
    else:
        root = Path(__file__).resolve().parent.parent
        try:
            archive = subprocess.run(["git", "-C", str(root), "archive", base, "nao_plan"], capture_output=True)
        except FileNotFoundError:
            raise SystemExit(f"--base: {base} is no folder holding nao_plan, and there is no git to read a commit")
        if archive.returncode:
            raise SystemExit(f"--base: neither a folder holding nao_plan nor a commit of {root} "
                             f"({archive.stderr.decode().strip()})")
        tarfile.open(fileobj=io.BytesIO(archive.stdout)).extractall(into, filter="data")
        (into / "nao_plan").rename(into / BASE)
    for source in (into / BASE).rglob("*.py"):
        source.write_text(re.sub(r"^(\s*from\s+)nao_plan\b", rf"\1{BASE}", source.read_text(), flags=re.M))
    sys.path.insert(0, str(into))
    return importlib.import_module(BASE)


def this_version() -> str:
    """The imported `nao_plan`'s commit, '+' where its files differ from it ('?' without git)."""
    where = Path(nao_plan.__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True)
    except FileNotFoundError:
        return "?"
    if head.returncode:
        return "?"
    dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--", "."], capture_output=True,
                           text=True).stdout.strip()
    return head.stdout.strip() + ("+" if dirty else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="a commit, or a folder holding a nao_plan package")
    ap.add_argument("--sizes", type=int, nargs="+", default=(10000,), help="batch sizes")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--reps", type=int, default=6, help="timings of each batch per version")
    ap.add_argument("--actions", default="paper", choices=tuple(nao_plan.ACTION_SETS))
    ap.add_argument("--effects", default="nao", choices=nao_plan.effects.TABLES)
    args = ap.parse_args()
    if args.reps < 1 or min(args.sizes) < 1:
        ap.error(f"--reps and --sizes: must be >= 1 (got {args.reps} and {args.sizes})")
    nao_plan.use_cpu_cores()  # a CPU's batch on every core (the two versions share JAX and its devices)
    base = import_base(args.base)
    versions = {"base": base, "this": nao_plan}
    planners = {k: m.Planner(args.effects, m.PlannerConfig(actions=args.actions)) for k, m in versions.items()}
    warm_up = {}
    for k, planner in planners.items():
        start = time.perf_counter()
        planner.warm_up(*args.sizes)
        warm_up[k] = time.perf_counter() - start
    rows = []
    for n in args.sizes:
        scenarios = {k: m.random_scenarios(jax.random.key(args.seed), n) for k, m in versions.items()}
        plans = {k: planner.plan_batch(scenarios[k]) for k, planner in planners.items()}
        wall, cpu = {k: [] for k in versions}, {k: [] for k in versions}
        for rep in range(args.reps):
            for k in (("base", "this") if rep % 2 == 0 else ("this", "base")):
                start, start_cpu = time.perf_counter(), time.process_time()
                planners[k].plan_batch(scenarios[k])
                wall[k].append(time.perf_counter() - start)
                cpu[k].append(time.process_time() - start_cpu)
        row = {"n": n, "status": np.bincount(plans["base"].status, minlength=3).tolist(), "wall_s": wall,
               "cpu_s": cpu, "median_per_s": {k: n / statistics.median(s) for k, s in wall.items()},
               "wall_ratio": statistics.median(wall["base"]) / statistics.median(wall["this"]),
               "cpu_ratio": statistics.median(cpu["base"]) / statistics.median(cpu["this"]),
               **{f"same_{what}": same(plans["this"], plans["base"], fields)
                  for what, fields in (("value", VALUE), ("plan", VALUE + PLAN))}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    device = jax.devices()[0]
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "device": device.device_kind,
            "devices": len(jax.devices()), "jax": jax.__version__, "date": time.strftime("%Y-%m-%d"),
            "base": args.base, "this": this_version(), "seed": args.seed, "effects": args.effects, "actions": args.actions,
            "reps": args.reps, "warm_up_s": warm_up}
    name = "_".join(["cpu" if device.platform == "cpu" else re.sub(r"[^a-z0-9]+", "_", device.device_kind.lower())
                     .strip("_"), args.actions])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    lines = [f"# This version ({meta['this']}) against {args.base} ({meta['date']}, {meta['device']} "
             f"x{meta['devices']}, jax {meta['jax']})", "",
             f"`python experiments/ab_versions.py --base {args.base} --sizes {' '.join(map(str, args.sizes))} "
             f"--seed {args.seed} --reps {args.reps} --actions {args.actions}`: random scenarios (`random_scenarios` "
             f"defaults), the `{args.effects}` table, `PlannerConfig` defaults but the action set; {meta['machine']}. "
             f"Each batch timed {args.reps} times per version, taking turns; scenarios/s from the median wall-clock "
             "time; the ratios (this version's speed over the base's) of the median wall-clock and CPU times. "
             "Warm-up (every pass of every size compiled, the base first): "
             + ", ".join(f"{k} {s:.0f} s" for k, s in warm_up.items()) + ".", "",
             "| scenarios | planned / no_plan / truncated | base, scenarios/s | this, scenarios/s | ratio, wall | "
             "ratio, CPU | same status, and a plan's length and time | same actions too |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['n']} | {' / '.join(map(str, row['status']))} | {row['median_per_s']['base']:.0f} | "
                     f"{row['median_per_s']['this']:.0f} | **{row['wall_ratio']:.3f}x** | {row['cpu_ratio']:.3f}x | "
                     f"{100 * row['same_value']:.1f} % | {100 * row['same_plan']:.1f} % |")
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
