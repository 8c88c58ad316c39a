"""The cost-to-go tables' build time (`nao_plan.layered.cost_to_go.build`, compile included) for the `nao` table's
action sets, and with `--against REV` the same build by that commit's module in the same process, alternating, with
every word of both tables compared.

    python experiments/benchmark_cost_to_go.py [--actions paper_left paper full] [--against 2eeaea4] [--repeats 1]
        [--name NAME]

Writes experiments/results/benchmark_cost_to_go/<NAME or the device's platform>.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from nao_plan import PlannerConfig
from nao_plan import schema as schema_lib
from nao_plan.effects import table_for, turns_towards
from nao_plan.layered import cost_to_go

OUT = Path(__file__).parent / "results" / "benchmark_cost_to_go"


def build_inputs(actions: str) -> tuple[tuple, dict]:
    """`build`'s arguments for the `nao` table's `actions`, as `cost_to_go.of_table` makes them: positional, and the
    schema's rules by keyword (a builder of a commit before them takes the positional ones alone)."""
    config = PlannerConfig(actions=actions)
    effects = table_for("nao", config.action_names())
    walking = np.array([k != "kick" for k in effects.kinds])
    means = effects.means()[walking]
    kicks = effects.duration[~walking].min(keepdims=True) if effects.after is None else \
        effects.after.duration[:, ~walking].min(1)
    rows = np.array([0 if effects.after is None else effects.row(n) for n in effects.names], np.int32)
    sides = effects.turn_sides()[walking] if turns_towards(actions) else np.zeros(int(walking.sum()), np.int32)
    pre, guaranteed = (codes[walking] for codes in cost_to_go.schema_codes(schema_lib.get(config.schema).compile(
        effects)))
    return ((means, effects.duration[walking], kicks, config.tolerances, cost_to_go.Grid(), rows[walking], sides),
            dict(preconditions=pre, guarantees=guaranteed))


def differences(words: np.ndarray, reference: np.ndarray) -> str:
    """The cells whose steps differ / whose seconds differ (the largest difference, in seconds units) of all: builds
    whose float32 sums round apart differ in the seconds' codes (`cost_to_go.pack`), each a lower bound."""
    steps = int(((words >> cost_to_go._HALF) != (reference >> cost_to_go._HALF)).sum())
    codes = (words & cost_to_go._LOW).astype(np.int64) - (reference & cost_to_go._LOW)
    return f"{steps} / {int((codes != 0).sum())} ({int(np.abs(codes).max())}) of {words.size}"


def module_at(rev: str):
    """`nao_plan/layered/cost_to_go.py` as it was at commit `rev`, imported as a module of its own."""
    source = subprocess.run(["git", "show", f"{rev}:nao_plan/layered/cost_to_go.py"], capture_output=True, text=True,
                            check=True, cwd=Path(__file__).parent).stdout
    path = Path(tempfile.mkdtemp()) / f"cost_to_go_{rev}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--actions", nargs="+", default=["paper_left", "paper", "full"])
    ap.add_argument("--against", help="a commit whose cost_to_go.py builds the same tables beside this one's")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--name", help="the results file's name (default: the device's platform, e.g. cpu)")
    args = ap.parse_args()
    builders = {"this": cost_to_go.build} | ({args.against: module_at(args.against).build} if args.against else {})
    device = jax.devices()[0]
    git = lambda *command: subprocess.run(["git", *command], capture_output=True, text=True,
                                          cwd=Path(__file__).parent).stdout.strip()
    this = git("rev-parse", "--short", "HEAD") + (" with changes" if git(
        "status", "--porcelain", "--", str(Path(cost_to_go.__file__))) else "")
    lines = [f"# The cost tables' build ({time.strftime('%Y-%m-%d')}, {device.device_kind}, jax {jax.__version__})", "",
             f"`python experiments/benchmark_cost_to_go.py --actions {' '.join(args.actions)}"
             + (f" --against {args.against}" if args.against else "") + f" --repeats {args.repeats}"
             + (f" --name {args.name}" if args.name else "") + "`: the `nao` "
             f"table's tables, seconds a build, compile included, the builders alternating; `this` is commit {this}.",
             "",
             "| action set | " + " | ".join(builders) + " | the same words | cells whose steps differ / whose seconds "
             "differ (largest difference, in the table's seconds units) |", "|---" * (len(builders) + 3) + "|"]
    for actions in args.actions:
        inputs, rules = build_inputs(actions)
        seconds, words = {name: [] for name in builders}, {}
        for _ in range(args.repeats):
            for name, build in builders.items():
                start = time.perf_counter()
                takes_rules = "preconditions" in inspect.signature(build).parameters
                words[name] = np.asarray(build(*inputs, **(rules if takes_rules else {})).words)
                seconds[name].append(time.perf_counter() - start)
        same = all(np.array_equal(words["this"], w) for w in words.values())
        differ = "; ".join(differences(w, words["this"]) for name, w in words.items() if name != "this")
        lines.append(f"| {actions} | " + " | ".join(", ".join(f"{s:.1f}" for s in seconds[n]) for n in builders)
                     + f" | {'yes' if same else 'no'} | {differ} |")
        print(lines[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{args.name or device.platform}.md"
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
