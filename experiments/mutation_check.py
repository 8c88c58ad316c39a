"""Mutation check: do the tests catch the bugs that matter?

Each mutation below is a named, deliberate bug: one piece of source text replaced by another.  The script copies
the package and the tests into a temporary folder (laid out as installed: `nao_plan/` with `envs/` as
`nao_plan/envs/`), checks that the chosen tests pass on the copy as it is, then for each mutation applies it to a
fresh copy of its file and runs the tests that should catch it.  A mutation is caught when they fail.  Run on
demand (it takes tens of minutes on a 2-core CPU), not in CI:

    python experiments/mutation_check.py [--only NAME ...] [--list] [--jobs K]

`--jobs K` runs K mutations at a time, each in a copy of its own (for a machine with cores to spare).

Writes experiments/results/mutation_check/results.md and results.json.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "mutation_check"


class Mutation(NamedTuple):
    name: str
    path: str  # the file, relative to the repository
    old: str  # text that occurs exactly once in it
    new: str
    tests: tuple[str, ...]  # pytest node ids or files, relative to tests/


SEARCH_ORACLE = ("test_search.py::test_vectorised_search_agrees_with_the_recursive_reference",
                 "test_search.py::test_other_action_sets_and_tables_agree_with_the_reference")
BOUND = ("test_bound.py",)
MONITOR = ("test_monitor.py",)

MUTATIONS = (
    # The monitor.
    Mutation("monitor: heading drift never checked", "envs/nao/execute.py",
             "if turned > monitor.heading_drift:", "if False:", MONITOR),
    Mutation("monitor: position drift never checked", "envs/nao/execute.py",
             "if off > monitor.position_drift:", "if False:", MONITOR),
    Mutation("monitor: heading difference not wrapped", "envs/nao/execute.py",
             "turned = abs(math.remainder(yaw - step.pose[2], 2 * math.pi))", "turned = abs(yaw - step.pose[2])",
             MONITOR),
    Mutation("monitor: the approach never times out", "envs/nao/execute.py",
             "if self.sim.time - asked >= approach_seconds:", "if False:", MONITOR),
    Mutation("monitor: a moved ball never noticed", "envs/nao/execute.py",
             "if ball_off > monitor.ball_moved:", "if False:", MONITOR + ("test_execute.py",)),
    Mutation("monitor: re-plans never run out", "envs/nao/execute.py",
             "if len(plans) > monitor.max_replans or sim.time", "if sim.time", MONITOR),
    Mutation("monitor: time never runs out", "envs/nao/execute.py",
             "if len(plans) > monitor.max_replans or sim.time >= monitor.max_seconds:",
             "if len(plans) > monitor.max_replans:", MONITOR),
    Mutation("monitor: a fall while walking not noticed", "envs/nao/execute.py",
             "return any(self.advance(action) for _", "return any(self.advance(action) and False for _", MONITOR),
    Mutation("monitor: a miss reported as a goal", "envs/nao/execute.py",
             'return "scored" if scored else "missed"', 'return "scored"', MONITOR),
    Mutation("monitor: a re-plan without a plan carries on", "envs/nao/execute.py",
             "if not plans[-1].found:", "if not plans[0].found:", MONITOR),
    # The bound.
    Mutation("bound: kick-pose disc without its rotation term", "nao_plan/propositions.py",
             "+ 2 * self.kick_centre * math.sin(self.heading / 2)", "", BOUND),
    Mutation("bound: two-way heading at half the tolerance", "nao_plan/layered/bound.py",
             "two_way = jnp.maximum(jnp.abs(error) - tol.heading - _EPS_RAD, 0.0)",
             "two_way = jnp.maximum(jnp.abs(error) - tol.heading / 2 - _EPS_RAD, 0.0)", BOUND),
    Mutation("bound: two kicks counted", "nao_plan/layered/bound.py",
             "jnp.ceil(lp).astype(jnp.int32) + 1)", "jnp.ceil(lp).astype(jnp.int32) + 2)", BOUND),
    Mutation("bound: distance to the disc without the disc", "nao_plan/layered/bound.py",
             "gap - tol.kick_disc - _EPS_M", "gap - _EPS_M", BOUND),
    Mutation("bound: step LP vertices scaled up", "nao_plan/layered/bound.py",
             "return np.array(feasible) * (1 - 1e-6)", "return np.array(feasible) * 1.3", BOUND),
    Mutation("bound: planning-graph level one too high", "nao_plan/layered/bound.py",
             "h = jnp.maximum(h, jnp.where(tg, pick(4), pick(0)))",
             "h = jnp.maximum(h, jnp.where(tg, pick(4), pick(0) + 1))", BOUND),
    Mutation("bound: one-way turn without its tolerance window", "nao_plan/layered/bound.py",
             "low = jnp.where(wrapped, 0.0, jnp.maximum(one_way - tol.heading, 0.0))",
             "low = jnp.where(wrapped, 0.0, one_way)", BOUND),
    # The search.
    Mutation("search: ties broken at 1e-7 s (float32 noise)", "nao_plan/layered/types.py",
             "TIE_SECONDS, TIE_METRES = 1e-3, 1e-3", "TIE_SECONDS, TIE_METRES = 1e-7, 1e-7", SEARCH_ORACLE),
    Mutation("search: the slowest goal wins", "nao_plan/layered/select.py",
             "node_time = functools.reduce(jnp.minimum, [goal_time[a] for a in rows])",
             "node_time = functools.reduce(jnp.maximum, [jnp.where(goal_time[a] < jnp.inf, goal_time[a], -jnp.inf) "
             "for a in rows])", SEARCH_ORACLE),
    Mutation("search: preconditions ignored", "nao_plan/layered/expand.py",
             'allowed &= ~act[f"pre_mask{p}"] | (old == act[f"pre_value{p}"])', "", SEARCH_ORACLE),
    Mutation("search: guaranteed effects ignored", "nao_plan/layered/expand.py",
             "allowed &= (code == FREE) | (new == jnp.where(code == KEEP, old, code == SET_TRUE))", "",
             SEARCH_ORACLE),
    Mutation("search: obstacles on the robot's path ignored", "nao_plan/layered/expand.py",
             "(gaps_sq > jnp.square(radius[:, None, :] + tol.robot_radius))", "(gaps_sq > -1.0)",
             ("test_search.py::test_obstacles_are_avoided_and_checked_against_the_reference",)),
    Mutation("search: obstacles on the ball's path ignored", "nao_plan/layered/expand.py",
             "(ball_gaps > radius + tol.ball_radius)", "(ball_gaps > -1.0)",
             ("test_search.py::test_obstacles_are_avoided_and_checked_against_the_reference",)),
    Mutation("table model: each pair's effect ignored (every node as from standing)", "nao_plan/layered/table.py",
             "row = jnp.where(nodes.last < 0, act[\"dx\"].shape[0] - 1, nodes.last)",
             "row = jnp.full_like(nodes.last, act[\"dx\"].shape[0] - 1)",
             ("test_search.py::test_other_action_sets_and_tables_agree_with_the_reference",)),
    Mutation("search: walks through the ball allowed", "nao_plan/layered/expand.py",
             "if not kick and tol.ball_clearance > 0 and not walks_move_ball:", "if False:",
             ("test_search.py::test_walks_keep_off_the_ball_with_a_clearance",)),
    Mutation("kick: its spread ignored by the goal test", "nao_plan/propositions.py",
             "caught &= goal_probability(bx, by, ux, uy, tx, ty, tol.target_radius, direction_sd) "
             ">= tol.goal_probability",
             "caught &= True", ("test_propositions.py",)),
    Mutation("search: a scenario over its capacity", "nao_plan/layered/select.py",
             "limit = capacity - found.astype(jnp.int32)", "limit = capacity + 1 - found.astype(jnp.int32)",
             ("test_search_options.py::test_the_pooled_tree_is_well_formed",)),
    Mutation("search: dropped nodes forgotten", "nao_plan/layered/select.py",
             "return Dropped(jnp.minimum(self.priority, other.priority), seconds)", "return self",
             ("test_search.py::test_capacity_overflow_is_reported_not_silent",)),
    Mutation("search: the pool's cuts never searched again", "nao_plan/planner.py",
             "if len(passes) > 1 and cut.any():", "if False:",
             ("test_search_options.py::test_a_small_shared_pool_changes_no_answer",)),
    Mutation("search: a successor's heading not rotated", "nao_plan/layered/expand.py",
             "cos = nodes.cos * succ.turn_cos - nodes.sin * succ.turn_sin", "cos = nodes.cos",
             SEARCH_ORACLE),
    # The propositions.
    Mutation("propositions: kick zone 5 cm nearer", "nao_plan/propositions.py",
             "(ahead >= tol.kick_near)", "(ahead >= tol.kick_near - 0.05)", SEARCH_ORACLE),
    Mutation("propositions: BallDir at twice the tolerance", "nao_plan/propositions.py",
             "c * ux + s * uy >= math.cos(tol.heading)", "c * ux + s * uy >= math.cos(2 * tol.heading)",
             SEARCH_ORACLE),
    Mutation("propositions: BallTarg 20 % wider", "nao_plan/propositions.py",
             "ball_targ = distance <= tol.target_radius", "ball_targ = distance <= 1.2 * tol.target_radius",
             SEARCH_ORACLE),
    Mutation("propositions: the target catches only half as wide", "nao_plan/propositions.py",
             "<= tol.target_radius ** 2", "<= (tol.target_radius / 2) ** 2", SEARCH_ORACLE),
    # Physics, calibration, tooling.
    Mutation("calibration: displacement frame's sign flipped", "envs/nao/calibrate.py",
             "return np.array([c * dx + s * dy, -s * dx + c * dy, turn])",
             "return np.array([c * dx - s * dy, s * dx + c * dy, turn])",
             ("test_calibrate.py",)),
    Mutation("calibration: the spread understated", "envs/nao/calibrate.py",
             "return delta.mean(0), np.cov(delta.T)", "return delta.mean(0), np.cov(delta.T) / 4",
             ("test_calibrate.py",)),
    Mutation("walk: forward steps 20 % short", "envs/nao/walk.py",
             "wanted = command * period", "wanted = command * period * jnp.array([0.8, 1.0, 1.0])",
             ("test_walk.py::test_every_primitive_walks_ten_seconds",)),
    Mutation("tuning: provenance names the wrong engine", "experiments/tune_kick.py",
             '"engine": args.engine,', '"engine": "mjx",', ("test_tuning.py",)),
    Mutation("plan table: positions not advanced", "nao_plan/planner.py",
             "(x, y, th), elapsed = step.pose, elapsed + step.duration", "elapsed = elapsed + step.duration",
             ("test_search.py::test_predicted_poses_follow_the_effect_table",)),
    Mutation("planner: a compile past the memory maps Linux allows is not refused", "nao_plan/planner.py",
             "if maps is not None and maps[0] + MAPS_PER_SEARCH * len(new) > maps[1]:", "if False:",
             ("test_planner_memory.py::test_a_process_near_its_memory_maps_limit_gets_the_refusal_not_a_crash",)),
    # The physics-built search.
    Mutation("physics: the replay kicks with the ball's side, not the plan's foot", "envs/nao/execute.py",
             'motion.primitive_action("kick", step.foot)', 'motion.primitive_action("kick")',
             ("test_physics_search.py::test_the_plan_names_the_foot_its_kick_was_rolled_out_with",)),
    Mutation("physics: a walk that pushes the ball still gives a successor", "envs/nao/physics_search.py",
             "done=~fell & ~pushed", "done=~fell",
             ("test_physics_search.py::test_a_walk_that_pushes_the_ball_gives_no_successor",)),
    Mutation("physics: a kick's approach that pushes the ball still kicks", "envs/nao/physics_search.py",
             "stop = settled | late | pushing | tick.fallen", "stop = settled | late | tick.fallen",
             ("test_physics_search.py::test_a_walk_that_pushes_the_ball_gives_no_successor",)),
)


def _copy_tree(dest: Path) -> None:
    """The package as installed (`nao_plan`, `nao_plan.envs`), the tests and the experiments, under `dest`."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "results")
    shutil.copytree(ROOT / "nao_plan", dest / "src" / "nao_plan", ignore=ignore)
    shutil.copytree(ROOT / "envs", dest / "src" / "nao_plan" / "envs", ignore=ignore)
    shutil.copytree(ROOT / "tests", dest / "tests", ignore=ignore)
    shutil.copytree(ROOT / "experiments", dest / "experiments", ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")


def _copied(dest: Path, path: str) -> Path:
    """Where a repository file lies in the copy."""
    if path.startswith("envs/"):
        return dest / "src" / "nao_plan" / path
    if path.startswith("nao_plan/"):
        return dest / "src" / path
    return dest / path


def _pytest(dest: Path, tests) -> tuple[int, float, str]:
    env = dict(os.environ, PYTHONPATH=str(dest / "src"), PYTHONDONTWRITEBYTECODE="1")
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                          *[f"tests/{t}" for t in tests]], cwd=dest, env=env, capture_output=True, text=True)
    lines = (run.stdout + run.stderr).strip().splitlines()
    return run.returncode, time.perf_counter() - start, lines[-1] if lines else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", help="names (or parts of names) of the mutations to run")
    ap.add_argument("--list", action="store_true", help="list the mutations and stop")
    ap.add_argument("--jobs", type=int, default=1, help="mutations at a time (default 1)")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or any(part in m.name for part in args.only)]
    if args.list:
        print("\n".join(f"{m.name}  ({', '.join(m.tests)})" for m in chosen))
        return 0
    for m in chosen:  # each mutation must apply to the code as it is
        count = (ROOT / m.path).read_text().count(m.old)
        if count != 1:
            raise SystemExit(f"mutation {m.name!r}: its text occurs {count} times in {m.path}, not once")
    with tempfile.TemporaryDirectory(prefix="nao-plan-mutants-") as tmp:
        pristine = Path(tmp) / "pristine"
        _copy_tree(pristine)
        probe = subprocess.run([sys.executable, "-c", "import nao_plan.envs.nao.execute as e; print(e.__file__)"],
                               cwd=pristine, env=dict(os.environ, PYTHONPATH=str(pristine / "src")),
                               capture_output=True, text=True)
        if not probe.stdout.startswith(str(pristine)):
            raise SystemExit(f"the copy is not what imports: {probe.stdout or probe.stderr}")
        tests = sorted({t for m in chosen for t in m.tests})
        code, seconds, tail = _pytest(pristine, tests)
        if code != 0:
            raise SystemExit(f"the tests fail without any mutation ({tail}); fix them first")
        print(f"unmutated: the {len(tests)} test selections pass ({seconds:.0f} s)", flush=True)

        def one(job):
            k, m = job
            dest = Path(tmp) / f"mutant{k}"
            shutil.copytree(pristine, dest)
            target = _copied(dest, m.path)
            target.write_text(target.read_text().replace(m.old, m.new))
            code, seconds, tail = _pytest(dest, m.tests)
            shutil.rmtree(dest)
            print(f"{'caught  ' if code else 'SURVIVED'} {m.name} ({seconds:.0f} s): {tail}", flush=True)
            return {"name": m.name, "file": m.path, "tests": list(m.tests), "caught": code != 0,
                    "seconds": round(seconds, 1), "pytest": tail}

        with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one, enumerate(chosen)))
    caught = sum(r["caught"] for r in rows)
    OUT.mkdir(parents=True, exist_ok=True)
    machine = f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    (OUT / "results.json").write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "machine": machine,
                                                  "caught": caught, "mutations": rows}, indent=1) + "\n")
    lines = [f"# Mutation check ({time.strftime('%Y-%m-%d')}, {machine})", "",
             f"{caught} of {len(rows)} mutations caught ({caught / len(rows):.0%}).", "",
             "| mutation | caught | tests | s |", "|---|---|---|---|"]
    lines += [f"| {r['name']} | {'yes' if r['caught'] else '**no**'} | {', '.join(r['tests'])} | {r['seconds']} |"
              for r in rows]
    (OUT / "results.md").write_text("\n".join(lines) + "\n")
    print(f"{caught} of {len(rows)} caught; wrote {OUT / 'results.md'}")
    return 0 if caught == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
