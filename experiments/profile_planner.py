"""Where a batch search's time goes: XLA's profiler over a few calls of the planner's compiled batch pass, each
operation's time (on a CPU its self time: a `while` or `cond` thunk without the operations inside it; on a GPU each
kernel's duration) attributed to the line of `nao_plan` that made it (the compiled program's stack frames), summed
per function and per line; on a GPU also the kernels the program's text does not name and the time in which any
kernel runs.

    python experiments/profile_planner.py [--batch 1024] [--calls 3] [--effects nao] [--actions paper] [--seed 7]

The batch runs as one chunk on one device (a CPU's or a GPU's), the shared-pool pass only; a batch of one runs the
single-scenario program, its pool the capacity.  Writes
experiments/results/profile_planner/<device>.md and .json.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile
import time
from pathlib import Path

import jax

import nao_plan
from nao_plan import PlannerConfig
from nao_plan.effects import DEFAULT_TABLE, TABLES

OUT = Path(__file__).parent / "results" / "profile_planner"
PACKAGE = "nao_plan/"


def source_lines(hlo: str) -> dict[str, str]:
    """Each instruction of the compiled program's text -> 'file.py:function:line' of the innermost frame of its
    stack inside nao_plan (the profiler's operation names are the instructions')."""
    sections = {}
    current = None
    for line in hlo.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            current = sections.setdefault(line, {})
        elif current is not None and re.match(r"^\d+ ", line):
            key, value = line.split(" ", 1)
            current[int(key)] = value
        elif current is not None and line and not line[0].isdigit():
            current = None
    unquote = lambda v: v.strip('"')
    files, functions = ({k: unquote(v) for k, v in sections.get(s, {}).items()} for s in ("FileNames", "FunctionNames"))
    locations = {}
    for k, v in sections.get("FileLocations", {}).items():
        f = dict(re.findall(r"(\w+)=(\d+)", v))
        locations[k] = (files.get(int(f["file_name_id"]), "?"), functions.get(int(f["function_name_id"]), "?"),
                        int(f["line"]))
    frames = {}
    for k, v in sections.get("StackFrames", {}).items():
        f = dict(re.findall(r"(\w+)=(\d+)", v))
        frames[k] = (int(f["file_location_id"]), int(f["parent_frame_id"]))

    def innermost(frame: int) -> str:
        seen = set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            location, parent = frames[frame]
            file, function, line = locations.get(location, ("?", "?", 0))
            if PACKAGE in file:
                return f"{file.split(PACKAGE, 1)[1]}:{function}:{line}"
            frame = parent
        return "(no nao_plan frame)"

    out = {}
    for m in re.finditer(r"^\s*(?:ROOT )?%([\w.\-]+) = .*?stack_frame_id=(\d+)", hlo, re.M):
        out[m.group(1)] = innermost(int(m.group(2)))
    return out


def self_times(events: list[dict]) -> dict[str, float]:
    """Operation name -> summed self time (us): on each thread, an event's duration less the events it holds."""
    by_thread = collections.defaultdict(list)
    for e in events:
        by_thread[(e["pid"], e["tid"])].append(e)
    totals = collections.Counter()
    for thread in by_thread.values():
        thread.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack: list[list] = []  # [end, name, child time]

        def close(until):
            while stack and stack[-1][0] <= until:
                end, name, children, dur = stack.pop()
                totals[name] += dur - children
                if stack:
                    stack[-1][2] += dur

        for e in thread:
            close(e["ts"])
            stack.append([e["ts"] + e["dur"], e["name"], 0.0, e["dur"]])
        close(float("inf"))
    return totals


def busy_time(events: list[dict]) -> float:
    """The time (us) in which at least one of the events runs: the union of their intervals over every thread."""
    busy, end = 0.0, float("-inf")
    for e in sorted(events, key=lambda e: e["ts"]):
        start, stop = max(e["ts"], end), e["ts"] + e["dur"]
        if stop > start:
            busy += stop - start
            end = stop
    return busy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--effects", default=DEFAULT_TABLE, choices=TABLES)
    ap.add_argument("--actions", default=PlannerConfig.actions, choices=tuple(nao_plan.ACTION_SETS))
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--seed", type=int, default=7, help="the random scenarios' seed")
    ap.add_argument("--keep-trace", type=Path, help="copy the profiler's trace (.trace.json.gz) here")
    args = ap.parse_args()
    device = jax.devices()[0]
    planner = nao_plan.Planner(args.effects, PlannerConfig(actions=args.actions, chunk=args.batch), devices=[device])
    scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.batch)
    first = planner.passes(args.batch)[0]
    fn = planner._program(first)
    arguments = planner._arguments(scenarios.pad_to(first.scenarios), nao_plan.planner.NO_PREVIOUS, first)
    # A batch of one runs the single-scenario program (its pool the capacity), whose jitted search is `_packed`.
    lines = source_lines((fn._packed if first.single else fn).lower(*arguments).compile().as_text())
    jax.block_until_ready(fn(*arguments))
    start = time.perf_counter()
    for _ in range(args.calls):
        jax.block_until_ready(fn(*arguments))
    wall = (time.perf_counter() - start) / args.calls
    with tempfile.TemporaryDirectory() as trace_dir:
        with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
            for _ in range(args.calls):
                jax.block_until_ready(fn(*arguments))
        trace_file = glob.glob(f"{trace_dir}/**/*.trace.json.gz", recursive=True)[0]
        if args.keep_trace is not None:
            args.keep_trace.write_bytes(Path(trace_file).read_bytes())
        trace = json.load(gzip.open(trace_file))
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    processes = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events
               if e.get("ph") == "M" and e.get("name") == "thread_name"}
    gpu = device.platform != "cpu"
    # A GPU's kernels are on its device's stream rows (its other rows hold a module's or a step's span, which would
    # read as a kernel running all along); a CPU's operations on the host's, among the Python and runtime events.
    on_device = [e for e in events if e.get("ph") == "X" and "/device:" in processes.get(e["pid"], "")]
    rows = collections.Counter(threads.get((e["pid"], e["tid"]), "?") for e in on_device)
    streams = {row for row in rows if "stream" in row.lower()} or set(rows)
    ops = [e for e in on_device if threads.get((e["pid"], e["tid"]), "?") in streams] if gpu else [
        e for e in events if e.get("ph") == "X" and not e["name"].startswith("$")]
    # A GPU's kernel is named after its fusion with '_' for '.' (its `hlo_op` names the CUDA graph that launched it).
    lines.update({name.replace(".", "_"): where for name, where in list(lines.items())})
    # A CPU's thunks nest (a `while` holds its body's operations): self times.  A GPU's kernels do not, but its
    # streams' kernels overlap on the rows, which a self time would subtract from each other: whole durations.
    times = collections.Counter()
    if gpu:
        for e in ops:
            times[e["name"]] += e["dur"]
    else:
        times = self_times(ops)
    op_times = {name: us for name, us in times.items() if name in lines}
    # What the compiled program's text does not name: on a GPU's rows the library kernels (a sort's, a copy's),
    # counted apart so that time in which the card works is not read as idle; on a CPU the runtime's own events,
    # which wrap the operations (a wait for completion), so neither figure is kept there.
    others = collections.Counter({name: us for name, us in times.items() if name not in lines} if gpu else {})
    by_function, by_line = collections.Counter(), collections.Counter()
    for name, us in op_times.items():
        where = lines[name]
        by_line[where] += us
        by_function[where.rsplit(":", 1)[0]] += us
    total = sum(op_times.values())
    per_call = lambda us: us / args.calls / 1e3
    result = {"device": str(device), "device_kind": device.device_kind, "jax": jax.__version__,
              "date": time.strftime("%Y-%m-%d"), "batch": args.batch, "effects": args.effects,
              "actions": args.actions, "calls": args.calls, "wall_ms_per_call": wall * 1e3,
              "scenarios_per_s": args.batch / wall, "operations_ms_per_call": per_call(total),
              "operations": len(op_times), "launches_per_call": sum(e["name"] in lines for e in ops) / args.calls,
              "unattributed_ms_per_call": per_call(sum(others.values())),
              "busy_ms_per_call": per_call(busy_time(ops)) if gpu else None,
              "top_unattributed_ms": {k: per_call(v) for k, v in others.most_common(10)},
              "device_rows": dict(rows), "stream_rows": sorted(streams) if gpu else None,
              "by_function_ms": {k: per_call(v) for k, v in by_function.most_common()},
              "by_line_ms": {k: per_call(v) for k, v in by_line.most_common(args.top)},
              "top_operations_ms": {k: [per_call(v), lines[k]] for k, v in collections.Counter(op_times).most_common(
                  args.top)}}
    print(f"{args.batch} scenarios a call: {wall * 1e3:.1f} ms ({args.batch / wall:.0f} scenarios/s); "
          f"{per_call(total):.1f} ms in {len(op_times)} operations, {result['launches_per_call']:.0f} launches"
          + (f"; {result['unattributed_ms_per_call']:.1f} ms in kernels the program's text does not name; the card "
             f"works {result['busy_ms_per_call']:.1f} ms of the call" if gpu else ""))
    md = [f"# Where the batch search's time goes ({result['date']}, {device.device_kind}, jax {jax.__version__})", "",
          f"`python experiments/profile_planner.py --batch {args.batch} --effects {args.effects} --actions "
          f"{args.actions} --seed {args.seed}`: one chunk of {args.batch} scenarios on one device, "
          + ("the single-scenario program, " if first.single else "the shared-pool pass, ") +
          f"{args.calls} calls traced. A call: {wall * 1e3:.1f} ms ({args.batch / wall:.0f} scenarios/s); the "
          f"operations' own time {per_call(total):.1f} ms, {result['launches_per_call']:.0f} operation runs a call"
          + (f"; {result['unattributed_ms_per_call']:.1f} ms more in kernels the compiled program's text does not "
             f"name (a library's, copies: below); at least one kernel runs during {result['busy_ms_per_call']:.1f} "
             f"ms of the call. " if gpu else ". ") +
          "A fused operation counts at the line of its root (XLA names a fusion after it): the bound's lookups, say, "
          "at the line that adds the bound to the depth.",
          "", "| function (file:function) | ms a call | share |", "|---|---|---|"]
    md += [f"| {k} | {v:.2f} | {v / max(per_call(total), 1e-9):.0%} |" for k, v in result["by_function_ms"].items()
           if v >= 0.005 * per_call(total)]
    md += ["", "| line | ms a call |", "|---|---|"] + [f"| {k} | {v:.2f} |" for k, v in result["by_line_ms"].items()]
    if gpu:
        md += ["", "| kernel not named in the program | ms a call |", "|---|---|"] + [
            f"| {k} | {v:.2f} |" for k, v in result["top_unattributed_ms"].items()]
    print("\n".join(md[4:]))
    OUT.mkdir(parents=True, exist_ok=True)
    name = re.sub(r"[^a-z0-9]+", "_", device.device_kind.lower()).strip("_") if gpu else "cpu"
    stem = OUT / f"{name}_{args.effects}_{args.actions}_{args.batch}"
    stem.with_suffix(".md").write_text("\n".join(md) + "\n")
    stem.with_suffix(".json").write_text(json.dumps(result, indent=1))
    print(f"wrote {stem}.md and .json")


if __name__ == "__main__":
    main()
