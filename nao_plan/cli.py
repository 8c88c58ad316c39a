"""The `nao-plan` command line: plan one scenario, sweep many, re-plan the paper's two, run a plan in physics
(`execute`) and render a run (`render`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from nao_plan import ACTION_SETS
from nao_plan.effects import DEFAULT_TABLE, TABLES, EffectModel, named_table
from nao_plan.planner import Plan, PlanBatch, Planner, PlannerConfig, use_cpu_cores
from nao_plan.scenario import Scenario, random_scenarios
from nao_plan.schema import SCHEMAS

# The paper job's capacity unless given: with the nao table the full set's plan of experience 1 is proven at 4 096
# nodes a layer (at 256 and 1 024 it is found, and reported truncated).
PAPER_CAPACITY = 4096
PAPER_SCENARIOS = {
    "experience_1": Scenario(robot=(-1.7, -1.11, 0.0), ball=(0.0, 0.0), target=(7.0, 0.0)),
    "experience_2": Scenario(robot=(-3.09, 0.37, 0.0), ball=(0.0, 0.0), target=(7.0, 0.0)),
}
# The action sets `nao-plan paper` plans with: the paper's two readings and the full set.
PAPER_READINGS = ("paper", "paper_left", "full")
# The paper's Table II: the robot's position before each of its six actions (experience 1).
PAPER_TABLE_II = ((-1.72624, -1.11048), (-1.12624, -1.11048), (-0.526237, -1.11048), (-0.526237, -1.11048),
                  (-0.526237, -1.11048), (-0.00301497, -0.515413))


def _seed(text: str) -> int:
    """A seed for `jax.random.key`: an integer in [0, 2**32 - 1]."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value < 2 ** 32:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**32 - 1] (got {text!r})")
    return value


def _numbers(n: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}") from None
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return values

    return parse


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", type=_numbers(3), required=True, metavar="X,Y,TH", help="the torso's pose (m, m, rad)")
    p.add_argument("--ball", type=_numbers(2), required=True, metavar="X,Y", help="m")
    p.add_argument("--target", type=_numbers(2), required=True, metavar="X,Y", help="m")
    p.add_argument("--obstacle", type=_numbers(3), action="append", metavar="X,Y,R", help="m; repeatable")


def _scenario(args) -> Scenario:
    return Scenario(robot=args.robot, ball=args.ball, target=args.target, obstacles=tuple(args.obstacle or ()))


def _common(p: argparse.ArgumentParser, actions: bool = True, model: bool = True) -> None:
    p.add_argument("--depth", type=int, default=PlannerConfig.depth, help="most actions in a plan (default 10)")
    if actions:
        p.add_argument("--actions", choices=tuple(ACTION_SETS),
                       help="action set (default: paper with the table model, full with the physics model)")
    p.add_argument("--schema", default="relaxed", choices=tuple(SCHEMAS), help="symbolic schema (default relaxed)")
    p.add_argument("--capacity", type=int, help=f"nodes kept per layer and scenario (default: {PlannerConfig.capacity} "
                   "with the table model, 16 with the physics model)")
    p.add_argument("--pool", type=int, help=f"node slots per layer and scenario that a batch shares (table model; "
                   f"default {PlannerConfig.pool})")
    p.add_argument("--effects", default=DEFAULT_TABLE,
                   help="an effect table: 'nao' (the default: calibrated in physics for the shipped NAO, each "
                   "primitive after each predecessor), 'analytic' (the unicycle table), or a JSON file; the physics "
                   "model takes the table's spread for its bound")
    if model:
        p.add_argument("--model", default="table", choices=("table", "physics"),
                       help="successor model: 'table' composes an effect table (milliseconds a plan), 'physics' "
                       "rolls every layer out in physics (p50 45 s a plan on one CPU core; needs nao_plan.envs)")
        p.add_argument("--engine", default="c", choices=("c", "mjx"),
                       help="the physics model's rollouts: MuJoCo's C engine on every core, or MJX (default c)")


def _effects(args) -> EffectModel:
    if args.effects in TABLES:
        return named_table(args.effects)
    if not Path(args.effects).is_file():
        raise ValueError(f"--effects: must be one of {TABLES} or an effect table's JSON file (got {args.effects!r})")
    return EffectModel.load(args.effects)


def _planner(args, table_config: PlannerConfig = PlannerConfig()):
    """The planner the arguments ask for: the table `Planner` (`table_config` where the arguments say nothing), or
    the physics one (`nao_plan.envs`)."""
    given = dict(depth=args.depth, schema=args.schema)
    given.update({k: getattr(args, k) for k in ("actions", "capacity", "pool", "chunk")
                  if getattr(args, k, None) is not None})
    if getattr(args, "model", "table") == "physics":
        from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner

        return PhysicsPlanner(dataclasses.replace(PHYSICS_CONFIG, **given), engine=args.engine,
                              effects=_effects(args))
    return Planner(_effects(args), dataclasses.replace(table_config, **given))


def _layer_bar(args):
    """A progress callback for the physics model's layers (a bar of the depth, rollouts and physics steps)."""
    from tqdm import tqdm

    bar = tqdm(total=args.depth, unit="layer", disable=getattr(args, "quiet", False), file=sys.stderr)

    def progress(cost) -> None:
        if cost.depth == 1:
            bar.reset()
        bar.update(1)
        bar.set_postfix(nodes=cost.nodes, rollouts=cost.rollouts, steps=cost.physics_steps)

    return bar, progress


def _plan_json(plan: Plan) -> dict:
    return {"status": plan.status, "found": plan.found, "depth": plan.depth,
            "duration": plan.duration if math.isfinite(plan.duration) else None,
            "success_probability": plan.success_probability, "nodes_expanded": plan.nodes_expanded,
            "start": plan.start,
            "steps": [{"action": s.action, "duration": s.duration, "pose": s.pose, "ball": s.ball,
                       "propositions": s.propositions, "foot": s.foot} for s in plan.steps]}


def _describe(plan: Plan) -> str:
    head = f"status: {plan.status}"
    if plan.found:
        head += f", {plan.depth} actions, {plan.duration:.2f} s: " + " -> ".join(plan.actions)
    else:
        head += f" (searched {plan.depth} layers)"
    return head + f"\nnodes expanded: {plan.nodes_expanded}, generated: {plan.nodes_generated}\n" + (
        plan.table() if plan.found else "")


def cmd_plan(args) -> int:
    planner = _planner(args)
    scenario = _scenario(args)
    if args.model == "physics":
        bar, progress = _layer_bar(args)
        with bar:
            plan = planner.plan(scenario, progress=progress)
    else:
        plan = planner.plan(scenario)
    print(json.dumps(_plan_json(plan), indent=1) if args.json else _describe(plan))
    return 0


def cmd_sweep(args) -> int:
    import jax
    from tqdm import tqdm

    from nao_plan.plotting import plot_sweep

    if args.n < 1:
        raise ValueError(f"--n: must be >= 1 (got {args.n})")
    planner = _planner(args)
    scenarios = random_scenarios(jax.random.key(args.seed), args.n)
    physics = args.model == "physics"
    if not physics:
        planner.warm_up(args.n)  # compile both passes outside the timing
    start = time.perf_counter()
    with tqdm(total=args.n, unit="scenario", disable=args.quiet) as bar:
        if physics:  # a call per chunk of scenarios, its layers shown as they are rolled out
            parts = []
            for first in range(0, args.n, planner.config.chunk):
                part = scenarios.slice(first, first + planner.config.chunk)
                parts.append(planner.plan_batch(part, progress=lambda cost: bar.set_postfix(
                    layer=cost.depth, rollouts=cost.rollouts, steps=cost.physics_steps)))
                bar.update(len(part))
            plans = PlanBatch.concatenate(parts)
        else:
            plans = planner.plan_batch(scenarios, progress=bar.update)
    seconds = time.perf_counter() - start
    found = plans.found
    counts = {name: int((plans.status == code).sum()) for code, name in enumerate(plans.STATUS_NAMES)}
    durations = plans.duration[found]
    summary = {
        "scenarios": args.n, "seed": args.seed, "model": args.model, "actions": planner.config.actions,
        "schema": args.schema, "depth": args.depth, "capacity": planner.config.capacity, "pool": planner.config.pool,
        "status": counts,
        "solved_rate": float(found.mean()),
        "depth_histogram": np.bincount(plans.depth[found], minlength=args.depth + 1).tolist(),
        "duration_s": ({"mean": float(durations.mean()), "p50": float(np.median(durations)),
                        "p95": float(np.percentile(durations, 95)), "max": float(durations.max())}
                       if found.any() else None),
        "planning_time_s": seconds, "scenarios_per_s": args.n / seconds,
        "devices": ([f"{type(planner.engine).__name__} on {jax.devices()[0].platform}"] if physics
                    else [str(d) for d in planner.devices]),
        "falls": int(plans.falls.sum()),
        "nodes_expanded_mean": float(plans.nodes_expanded.mean()),
        "effects": dict(planner.effects.provenance),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    rows = ["| quantity | value |", "|---|---|"]
    rows += [f"| scenarios | {args.n} (seed {args.seed}) |", f"| model / actions / schema / depth / capacity | "
             f"{args.model} / {planner.config.actions} / {args.schema} / {args.depth} / {planner.config.capacity} |"]
    rows += [f"| {k} | {v} ({v / args.n:.1%}) |" for k, v in counts.items()]
    if summary["duration_s"]:
        d = summary["duration_s"]
        rows.append(f"| plan duration mean / p50 / p95 | {d['mean']:.2f} / {d['p50']:.2f} / {d['p95']:.2f} s |")
    rows.append(f"| depth histogram (0..{args.depth}) | {summary['depth_histogram']} |")
    rows.append(f"| planning time | {seconds:.2f} s ({summary['scenarios_per_s']:.3g} scenarios/s on "
                f"{', '.join(summary['devices'])}) |")
    if physics:
        rows.append(f"| rollouts whose robot fell | {summary['falls']} |")
    (out / "summary.md").write_text("\n".join(rows) + "\n")
    with open(out / "plans.csv", "w") as f:
        f.write("robot_x,robot_y,robot_theta,ball_x,ball_y,target_x,target_y,status,depth,duration,actions\n")
        for i in range(len(plans)):
            p = plans[i]
            f.write(",".join(f"{v:.4f}" for v in (*scenarios.robot[i], *scenarios.ball[i], *scenarios.target[i]))
                    + f",{p.status},{p.depth},{p.duration:.3f},{' '.join(p.actions)}\n")
    plot_sweep(out / "sweep.png", plans, f"{args.n} scenarios, {args.model} model, actions {planner.config.actions}, "
               f"schema {args.schema}")
    print("\n".join(rows))
    print(f"wrote {out}/summary.md, summary.json, plans.csv, sweep.png")
    return 0


def cmd_execute(args) -> int:
    from nao_plan.envs import execute
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG
    from nao_plan.plotting import plot_execution

    planner = _planner(args, EXECUTION_CONFIG)
    scenario = _scenario(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    run = execute(scenario, planner=planner)
    seconds = time.perf_counter() - start
    print(f"plan: {_describe(run.plans[0])}\n")
    print(f"outcome: {run.outcome}" + (", kicked to the target" if run.kicked_to_target else "")
          + (f"; the kick ended at {run.time_to_kick:.2f} s" if math.isfinite(run.time_to_kick) else "")
          + f"; {run.time[-1]:.2f} s of physics, {seconds:.1f} s here")
    print(f"re-plans: {run.replans}" + "".join(f"\n  {i}. {reason}" for i, reason in enumerate(run.reasons, 1)))
    record = {"scenario": dataclasses.asdict(scenario), "outcome": run.outcome,
              "kicked_to_target": run.kicked_to_target,
              "time_to_kick_s": run.time_to_kick if math.isfinite(run.time_to_kick) else None,
              "replans": run.replans, "reasons": list(run.reasons), "plans": [_plan_json(p) for p in run.plans],
              "time_s": run.time.tolist(), "torso": run.base.tolist(), "ball": run.ball.tolist(),
              "qpos": run.qpos.tolist()}
    (out / "trajectory.json").write_text(json.dumps(record) + "\n")
    plot_execution(out / "execution.png", scenario, run, planner.config.tolerances.target_radius,
                   f"{run.outcome}, {run.replans} re-plans")
    written = ["trajectory.json", "execution.png"]
    if args.video:
        written += _render(out / "execution.gif", run.qpos)
    print(f"wrote {out}/" + ", ".join(written))
    return 0


def cmd_calibrate(args) -> int:
    from nao_plan.effects import action_set
    from nao_plan.envs.nao import calibrate

    effects, jobs, results = calibrate.calibrated_table(action_set(args.actions), args.rollouts, args.seed,
                                                        "nao-plan calibrate", provenance={"action_set": args.actions})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    effects.save(out)
    kicks = [r for j, r in zip(jobs, results) if effects.kinds[effects.index(j.name)] == "kick"]
    print(f"{len(jobs)} rollouts in {dict(effects.provenance)['seconds']} s; falls: {sum(r['fell'] for r in results)}; "
          f"kicks not begun within their approach time: {sum(r['missed'] for r in kicks)} of {len(kicks)}")
    print(f"wrote {out}; plan with it: nao-plan plan --effects {out} ...")
    return 0


def cmd_render(args) -> int:
    try:
        qpos = np.asarray(json.loads(Path(args.trajectory).read_text())["qpos"], np.float64)
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"{args.trajectory}: not a trajectory of `nao-plan execute` ({err})") from None
    written = _render(Path(args.out), qpos)
    print(f"wrote {args.out}" if written else "nothing written")
    return 0


def _render(path: Path, qpos) -> list[str]:
    """The run rendered to `path` (an animated GIF); where MuJoCo's renderer has no OpenGL, a line that says so."""
    from nao_plan.envs.nao.render import NoRenderer, render

    try:
        return [render(path, qpos).name]
    except NoRenderer as err:
        print(f"nao-plan: no video: {err}", file=sys.stderr)
        return []


def cmd_paper(args) -> int:
    from nao_plan.plotting import plot_tree

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = ["# The paper's two experiences, re-planned", "",
              "Ball (0, 0), target (7, 0); robot heading 0 (the paper does not give it).", ""]
    results = {}
    if args.capacity is None:
        args.capacity = PAPER_CAPACITY
    for actions in PAPER_READINGS:
        args.actions = actions
        planner = _planner(args)
        for name, scenario in PAPER_SCENARIOS.items():
            plan = planner.plan(scenario)
            results[f"{name}/{actions}"] = _plan_json(plan)
            print(f"{name}, robot {scenario.robot[:2]}, actions {actions}, schema {args.schema}:\n{_describe(plan)}\n")
            report += [f"## {name}: robot at {scenario.robot[:2]}, action set `{actions}`", "",
                       _describe(plan).replace("\n", "\n\n", 1), ""]
            figure = out / f"fig8_{name}_{actions}.png"
            plot_tree(figure, scenario, planner.explore(scenario), planner.effects.names,
                      f"{name}, actions {actions}: {plan.status}" + (f", {plan.depth} actions" if plan.found else ""))
            report += [f"![explored tree]({figure.name})", ""]
    report += ["## The paper's Table II (experience 1), for comparison", "",
               "| # | x (m) | y (m) |", "|---|---|---|"]
    report += [f"| {i} | {x} | {y} |" for i, (x, y) in enumerate(PAPER_TABLE_II, 1)]
    report += ["", "## The readings of the paper's action set", "",
               f"The paper's plan of experience 1 has {len(PAPER_TABLE_II)} actions. `paper`: its six primitives, each "
               "curve and the turn towards the side the geometry asks at each node (b = 6); `paper_left`: all of them "
               "counter-clockwise; `full`: the 16 primitives, both ways, side and backward steps, half quanta.", "",
               "| reading | " + " | ".join(PAPER_SCENARIOS) + " |", "|---|" + "---|" * len(PAPER_SCENARIOS)]
    for actions in PAPER_READINGS:
        cells = [results[f"{name}/{actions}"] for name in PAPER_SCENARIOS]
        report.append(f"| `{actions}` | " + " | ".join(
            f"{c['status']}, {len(c['steps'])} actions, {c['duration']:.2f} s" if c["found"] else c["status"]
            for c in cells) + " |")
    (out / "table2.md").write_text("\n".join(report) + "\n")
    (out / "plans.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}/table2.md, plans.json and the fig8_*.png trees")
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="nao-plan", description=__doc__)
    sub = top.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan one scenario")
    _scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    _common(p)
    p.set_defaults(run=cmd_plan)
    s = sub.add_parser("sweep", help="plan N random scenarios and summarise")
    s.add_argument("--n", type=int, default=10_000)
    s.add_argument("--seed", type=_seed, default=0, help="the scenarios' random key, in [0, 2**32 - 1] (default 0)")
    s.add_argument("--out", default="nao-plan-out/sweep")
    s.add_argument("--chunk", type=int, help="scenarios per device and compiled call")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _common(s)
    s.set_defaults(run=cmd_sweep)
    e = sub.add_parser("execute", help="plan one scenario and run the plan in full physics (MuJoCo's C engine) with "
                                        "the paper's monitor, which re-plans when the world drifts from the plan")
    _scenario_args(e)
    e.add_argument("--out", default="nao-plan-out/execute",
                   help="where trajectory.json (time, torso, ball, the scene's qpos per 20 ms tick; the plans) and "
                   "execution.png go (default nao-plan-out/execute)")
    e.add_argument("--video", action="store_true", help="also render execution.gif (MuJoCo's off-screen renderer: "
                   "needs OpenGL, e.g. MUJOCO_GL=egl)")
    _common(e)
    e.set_defaults(run=cmd_execute)
    c = sub.add_parser("calibrate", help="calibrate an effect table in physics: every primitive after every "
                                          "predecessor, rolled out in MuJoCo's C engine on every core (32 rollouts "
                                          "a pair: 4-5 min for the full set on a 2-core CPU)")
    c.add_argument("--actions", default="full", choices=tuple(ACTION_SETS), help="the action set (default full)")
    c.add_argument("--rollouts", type=int, default=32, help="rollouts per primitive and predecessor, >= 2 "
                   "(default 32)")
    c.add_argument("--seed", type=_seed, default=0, help="the rollouts' random lead-ins and balls, in [0, 2**32 - 1] "
                   "(default 0)")
    c.add_argument("--out", default="nao-plan-out/calibrate/effects.json",
                   help="the table to write, for --effects (default nao-plan-out/calibrate/effects.json; the shipped "
                   "table `nao` stays as it is)")
    c.set_defaults(run=cmd_calibrate)
    r = sub.add_parser("render", help="render a trajectory.json of `nao-plan execute` to an animated GIF")
    r.add_argument("trajectory", help="a trajectory.json written by `nao-plan execute`")
    r.add_argument("--out", default="nao-plan-out/execute/execution.gif", help="the GIF to write")
    r.set_defaults(run=cmd_render)
    q = sub.add_parser("paper", help="re-plan the paper's two experiences with both action sets; write Table II "
                                      "and Fig. 8 analogues")
    q.add_argument("--out", default="nao-plan-out/paper")
    _common(q, actions=False, model=False)
    q.set_defaults(run=cmd_paper)
    return top


_POINT_FLAGS = ("--robot", "--ball", "--target", "--obstacle")


def _join_points(argv: list[str]) -> list[str]:
    """``--robot -1.7,-1.11,0`` as ``--robot=-1.7,-1.11,0``: argparse would read a leading minus as a flag."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in _POINT_FLAGS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _use_cpu_cores() -> None:
    """On a CPU, one JAX device per core, so that a batch runs on all of them (`nao_plan.use_cpu_cores`).  Where
    JAX has started already (`main` called from a program that uses it), its devices stay as they are; a sweep's
    summary says which it ran on."""
    try:
        use_cpu_cores()
    except RuntimeError:
        pass


def main(argv=None) -> int:
    args = parser().parse_args(_join_points(list(sys.argv[1:] if argv is None else argv)))
    _use_cpu_cores()
    try:
        return args.run(args)
    except (ValueError, OSError) as err:
        print(f"nao-plan: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
