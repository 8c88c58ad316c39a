"""A sweep's throughput on several `jax.distributed` processes against one: the same sweep run by one process with
one JAX device on one core, then by P processes of one device and one core each on this host (pinned: XLA's CPU
backend otherwise spreads one device's operations over every core, and P processes share them), each planning
every P-th chunk; the planning throughput is the scenarios over the slowest process's planning seconds (both runs
compiled first, outside it).

Written with the machine's description to experiments/results/sweep_scaling/<device>.md and .json.

    python experiments/sweep_scaling.py [--processes 2] [--n 40000] [--rows-per-chunk 4096] [--effects nao]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).parent / "results" / "sweep_scaling"
# One core (SWEEP_CORE) and one JAX device per process, then the command line of `nao-plan sweep`.
LAUNCH = ("import os, sys; os.sched_setaffinity(0, {int(os.environ['SWEEP_CORE'])}); import nao_plan; "
          "nao_plan.use_cpu_cores(1); from nao_plan import cli; sys.exit(cli.main(sys.argv[1:]))")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _sweep(folder: Path, args, processes: int) -> list[float]:
    """The sweep in `processes` processes; each process's planning seconds (from the summary)."""
    flags = ["sweep", "--n", str(args.n), "--seed", "0", "--rows-per-chunk", str(args.rows_per_chunk), "--effects",
             args.effects, "--out", str(folder), "--quiet"]
    address = f"localhost:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, "-c", LAUNCH, *flags] + (
        ["--processes", str(processes), "--process-id", str(i), "--coordinator", address] if processes > 1 else []),
        env=dict(os.environ, JAX_PLATFORMS="cpu", SWEEP_CORE=str(i % os.cpu_count())), stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True)
        for i in range(processes)]
    for p in procs:
        _, err = p.communicate()
        if p.returncode:
            raise SystemExit(f"a sweep process failed:\n{err[-3000:]}")
    planning = json.loads((folder / "summary.json").read_text())["variants"]["base"]["planning"]
    return [planning[str(i)]["seconds"] for i in range(processes)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--n", type=int, default=40_000)
    ap.add_argument("--rows-per-chunk", type=int, default=4096)
    ap.add_argument("--effects", default="nao")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="sweep_scaling_"))
    try:
        rates = {}
        for processes in (1, args.processes):
            plan_seconds = _sweep(work / f"p{processes}", args, processes)
            seconds = max(plan_seconds)
            rates[processes] = {"scenarios_per_s": args.n / seconds, "plan_seconds": plan_seconds}
            print(f"{processes} process(es): {args.n / seconds:.0f} scenarios/s (planning seconds per process "
                  f"{', '.join(f'{s:.2f}' for s in rates[processes]['plan_seconds'])})")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ratio = rates[args.processes]["scenarios_per_s"] / rates[1]["scenarios_per_s"]
    print(f"{args.processes} processes / 1: {ratio:.2f}x")
    result = {"machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                          "cpus": os.cpu_count(), "python": platform.python_version(),
                          "date": time.strftime("%Y-%m-%d")},
              "settings": vars(args), "rates": rates, "ratio": ratio}
    OUT.mkdir(parents=True, exist_ok=True)
    name = f"cpu_{args.processes}_processes"
    (OUT / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    m = result["machine"]
    (OUT / f"{name}.md").write_text(
        f"Measured {m['date']} on {m['processor']}, {m['cpus']} CPUs: `nao-plan sweep --n {args.n} --rows-per-chunk "
        f"{args.rows_per_chunk} --effects {args.effects}`, one JAX CPU device and one core per process.\n\n"
        "| processes | scenarios/s (planning, the slowest process) |\n|---|---|\n"
        + "".join(f"| {p} | {r['scenarios_per_s']:.0f} |\n" for p, r in rates.items())
        + f"\n{args.processes} processes / 1: {ratio:.2f}x\n")
    print(f"wrote {OUT}/{name}.md and .json")


if __name__ == "__main__":
    main()
