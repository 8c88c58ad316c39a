"""The `nao-plan` command line: plan one scenario, sweep many, re-plan the paper's two, run a plan in physics
(`execute`) and render a run (`render`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from nao_plan import ACTION_SETS
from nao_plan.effects import CURVE_RADII, DEFAULT_TABLE, EffectModel, table_or_file
from nao_plan.planner import (ACCELERATOR_CHUNK, ACCELERATOR_POOL, CPU_CHUNK, CPU_POOL, CPU_PROBE, WIDENING, Plan,
                              Planner, PlannerConfig, use_cpu_cores)
from nao_plan.scenario import Scenario, random_scenarios
from nao_plan.schema import SCHEMAS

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


def _radii(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated radii (m), got {text!r}") from None


def _variation_args(p: argparse.ArgumentParser) -> None:
    """The flags that vary the action set's primitives (`PlannerConfig.curve_radii`, `quantum`)."""
    p.add_argument("--curve-radii", type=_radii, metavar="R,R,...",
                   help=f"the action set's curves of these radii instead (m, each in [{CURVE_RADII[0]:g}, "
                   f"{CURVE_RADII[1]:g}]; default: the set's)")
    p.add_argument("--quantum", type=float, help="every walk of the action set held this many times as long "
                   "(default 1: as the set names them)")


VARIATION_KEYS = ("curve_radii", "quantum")


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", type=_numbers(3), required=True, metavar="X,Y,TH",
                   help="the torso's pose on the field: x, y (m, the field centre the origin, |x| <= 10.5, |y| <= 7) "
                   "and the heading (rad, 0 along +x)")
    p.add_argument("--ball", type=_numbers(2), required=True, metavar="X,Y", help="the ball's centre on the field (m)")
    p.add_argument("--target", type=_numbers(2), required=True, metavar="X,Y",
                   help="where the ball is to go (m; more than the target's 1 m radius from the ball)")
    p.add_argument("--obstacle", type=_numbers(3), action="append", metavar="X,Y,R",
                   help="a disc to keep clear of: centre (m) and radius in (0, 5] m; repeatable (default none)")


def _scenario(args) -> Scenario:
    return Scenario(robot=args.robot, ball=args.ball, target=args.target, obstacles=tuple(args.obstacle or ()))


def _common(p: argparse.ArgumentParser, actions: bool = True, model: bool = True, executes: bool = False) -> None:
    """The planner's flags; `executes`: the command plans as `execute` does (its defaults are EXECUTION_CONFIG's)."""
    p.add_argument("--depth", type=int, default=None if executes else PlannerConfig.depth,
                   help="most actions in a plan, in [1, 24] (default " + (
                       "12 with the table model, as execute plans, 10 with the physics model" if executes else "10")
                   + ")")
    if actions:
        p.add_argument("--actions", choices=tuple(ACTION_SETS), help="action set (default: " + (
            "full, as execute plans" if executes else "paper with the table model, full with the physics model")
            + ")")
        _variation_args(p)
    p.add_argument("--schema", default="relaxed", choices=tuple(SCHEMAS), help="symbolic schema (default relaxed)")
    p.add_argument("--capacity", type=int, help="nodes kept per layer and scenario, in [1, 65536] (default: " + (
        "1024 with the table model, as execute plans" if executes else f"{PlannerConfig.capacity} with the table model")
        + ", 16 with the physics model)")
    p.add_argument("--pool", type=int, help=f"node slots per layer and scenario that a batch shares, 0: none (table "
                   f"model; default {CPU_POOL} on a CPU, {ACCELERATOR_POOL} on an accelerator)")
    p.add_argument("--probe", type=int, help="search every scenario of a batch first keeping this many nodes a "
                   "layer, its plans' lengths bounding the searches after it, 0: none (table model; default "
                   f"{CPU_PROBE} on a CPU, none on an accelerator)")
    p.add_argument("--widen-to", type=_widen_to, help=f"search a truncated answer again with {WIDENING}x the capacity, "
                   f"up to this many nodes a layer, until it is proven; 'none': never (table model; default "
                   f"{PlannerConfig.widen_to})")
    p.add_argument("--effects", default=DEFAULT_TABLE,
                   help="an effect table: 'nao' (the default: calibrated in physics for the shipped NAO, each "
                   "primitive after each predecessor), 'analytic' (the unicycle table), or a JSON file; the physics "
                   "model takes the table's spread for its bound")
    if model:
        p.add_argument("--model", default="table", choices=("table", "physics"),
                       help="successor model: 'table' composes an effect table (milliseconds a plan), 'physics' "
                       "rolls every layer out in physics (p50 17 s a plan on one CPU core, 2026-12-24; needs "
                       "nao_plan.envs)")
        p.add_argument("--engine", default="c", choices=("c", "mjx"),
                       help="the physics model's rollouts: MuJoCo's C engine on every core, or MJX (default c)")


def _widen_to(text: str):
    """`--widen-to`: an integer, or 'none' (kept as the word, so that a flag not given stays None)."""
    if text.lower() == "none":
        return "none"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer or 'none' (got {text!r})") from None


def _planner_fields(args) -> dict:
    """The planner's fields the flags give (none for a flag not given)."""
    keys = ("actions", "capacity", "pool", "probe", "chunk", "widen_to") + VARIATION_KEYS
    given = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    if given.get("widen_to") == "none":
        given["widen_to"] = None
    return given


def _effects(args) -> EffectModel:
    return table_or_file(args.effects, "--effects")


def _planner(args, table_config: PlannerConfig = PlannerConfig()):
    """The planner the arguments ask for: the table `Planner` (`table_config` where the arguments say nothing), or
    the physics one (`nao_plan.envs`)."""
    given = dict(schema=args.schema, **_planner_fields(args))
    if args.depth is not None:  # else the configuration's (`execute`'s and `baseline`'s by the model)
        given["depth"] = args.depth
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
            # No plan has no probability of success to give (the Plan's field is the empty product, 1).
            "success_probability": plan.success_probability if plan.found else None,
            "nodes_expanded": plan.nodes_expanded,
            "start": plan.start,
            "steps": [{"action": s.action, "duration": s.duration, "pose": s.pose, "ball": s.ball,
                       "propositions": s.propositions, "foot": s.foot} for s in plan.steps]}


def cmd_plan(args) -> int:
    planner = _planner(args)
    scenario = _scenario(args)
    if args.model == "physics":
        bar, progress = _layer_bar(args)
        with bar:
            plan = planner.plan(scenario, progress=progress)
    else:
        plan = planner.plan(scenario)
    print(json.dumps(_plan_json(plan), indent=1) if args.json else plan.describe())
    return 0


# The flags that say what to sweep: a configuration file says it instead, so none of them may come with one.
SWEEP_FLAGS = ("--n", "--seed", "--rows-per-chunk", "--physics-sample", "--physics-check", "--chunk", "--depth",
               "--actions", "--curve-radii", "--quantum", "--schema", "--capacity", "--pool", "--widen-to", "--effects",
               "--model", "--engine")


def _sweep_config(args):
    """The sweep of the configuration file, or of the flags."""
    from nao_plan.sweep import SweepConfig

    if args.config is not None:
        given = [f for f in SWEEP_FLAGS if any(a == f or a.startswith(f + "=") for a in args.argv)]
        if given:
            raise ValueError(f"{given[0]}: the configuration file {args.config} says what to sweep; give either it "
                             "or the flags")
        return SweepConfig.load(args.config)
    planner = dict(depth=args.depth, schema=args.schema, **_planner_fields(args))
    return SweepConfig(n=args.n, seed=args.seed, effects=args.effects, model=args.model, engine=args.engine,
                       rows_per_chunk=args.rows_per_chunk, physics_sample=args.physics_sample,
                       physics_check=args.physics_check, planner=tuple(sorted(planner.items())))


def cmd_sweep(args) -> int:
    import jax
    from tqdm import tqdm

    from nao_plan import sweep

    if args.processes < 1 or (args.processes == 1 and (args.process_id != 0 or args.coordinator is not None)):
        raise ValueError(f"--processes: must be >= 1, and above 1 where --process-id or --coordinator is given (got "
                         f"{args.processes})")
    if args.processes > 1:  # first: JAX must not compute before it (the physics model's modules do on import)
        if args.coordinator is None or not 0 <= args.process_id < args.processes:
            raise ValueError(f"--coordinator, --process-id: several processes need the coordinator's host:port and "
                             f"this process's index in [0, {args.processes - 1}] (got {args.coordinator!r}, "
                             f"{args.process_id})")
        # A process whose chunks are done waits at exit for the others (JAX's shutdown barrier), for a day at most.
        jax.distributed.initialize(args.coordinator, num_processes=args.processes, process_id=args.process_id,
                                   shutdown_timeout_seconds=24 * 3600)
    config = _sweep_config(args)
    sweep.check_memory(config)  # before anything is made
    index, count = jax.process_index(), jax.process_count()
    mine = sum(sweep.chunk_rows(config, i) for i in sweep.owned_chunks(config, index, count)) * len(config.variants())
    runs = config.physics_sample * len(config.variants()) if 0 in sweep.owned_chunks(config, index, count) else 0
    with tqdm(total=mine, unit="scenario", disable=args.quiet, file=sys.stderr) as bar, \
            tqdm(total=runs, unit="run", desc="physics", disable=args.quiet or not runs, file=sys.stderr) as runs_bar:
        phases = sweep.run(config, args.out, progress=bar.update, process_index=index, process_count=count,
                           physics_progress=runs_bar.update, calibration_bars=not args.quiet)
    if index == 0:
        # The summary reads every process's chunks: a wait on the files, not a collective (Gloo's gives up after
        # 30 s, and processes finish their shares minutes apart).
        sweep.wait_for_chunks(args.out, config)
        sweep.report(args.out, config, phases)
        out = Path(args.out)
        print((out / "summary.md").read_text(), end="")
        print(f"wrote {out}/summary.md, summary.json, sweep.png and chunks/ (Parquet, a file per "
              f"{config.rows_per_chunk} scenarios and variant)")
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
    print(f"plan: {run.plans[0].describe()}\n")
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


# `nao-plan baseline`'s scenarios: those of the planner's executions (`experiments/execute_plans.py`).
BASELINE_ROBOT_DISTANCE = (0.3, 2.0)  # m from the ball
BASELINE_TARGET_DISTANCE = (2.0, 6.0)  # m from the ball: within the kick's 5.8 m and the target's radius


def cmd_baseline(args) -> int:
    import platform

    import jax
    from tqdm import tqdm

    from nao_plan.envs.nao import comparison
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG, OUTCOMES

    if args.n < 1:
        raise ValueError(f"--n: must be >= 1 (got {args.n})")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    planner = _planner(args, EXECUTION_CONFIG)
    scenarios = random_scenarios(jax.random.key(args.seed), args.n, robot_distance=BASELINE_ROBOT_DISTANCE,
                                 target_distance=BASELINE_TARGET_DISTANCE)
    start = time.perf_counter()
    with tqdm(total=args.n, unit="scenario", disable=args.quiet, file=sys.stderr) as bar:
        result = comparison.compare(scenarios, planner, progress=bar.update)
    seconds = time.perf_counter() - start
    meta = {"n": args.n, "seed": args.seed, "robot_distance_m": BASELINE_ROBOT_DISTANCE,
            "target_distance_m": BASELINE_TARGET_DISTANCE, "actions": planner.config.actions,
            "capacity": planner.config.capacity, "effects": dict(planner.effects.provenance),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "date": time.strftime("%Y-%m-%d"),
            "seconds": round(seconds, 1)}

    def number(v: float) -> float | None:
        return v if math.isfinite(v) else None

    record = {"meta": meta, "both_scored": result.both_scored,
              "planner_time_saved": number(result.planner_time_saved),
              "paired_time_to_kick_s": {k: number(v) for k, v in result.paired_time_to_kick.items()},
              "summaries": {k: {**dataclasses.asdict(v), "time_to_kick_mean": number(v.time_to_kick_mean),
                                "time_to_kick_p50": number(v.time_to_kick_p50)} for k, v in result.summaries.items()},
              "runs": {k: [{**dataclasses.asdict(r), "time_to_kick": number(r.time_to_kick)} for r in runs]
                       for k, runs in result.runs.items()}}
    (out / "baseline.json").write_text(json.dumps(record, indent=1) + "\n")
    lines = [f"{args.n} random scenarios (seed {args.seed}; the robot {BASELINE_ROBOT_DISTANCE[0]}-"
             f"{BASELINE_ROBOT_DISTANCE[1]} m from the ball, the target {BASELINE_TARGET_DISTANCE[0]}-"
             f"{BASELINE_TARGET_DISTANCE[1]} m beyond it), each run in MuJoCo's C engine by the planner (actions "
             f"{planner.config.actions}, table {args.effects}, with the "
             f"monitor) and by the reactive baseline; {meta['date']}, {meta['machine']}, {seconds:.0f} s.", "",
             "| | " + " | ".join(OUTCOMES) + " | success | time to kick, mean / p50 (scored) |",
             "|---" * (len(OUTCOMES) + 3) + "|"]
    for name, summary in result.summaries.items():
        lines.append(f"| {name} | " + " | ".join(str(summary.outcomes[o]) for o in OUTCOMES)
                     + f" | {summary.success_rate:.1%} | {summary.time_to_kick_mean:.2f} / "
                     f"{summary.time_to_kick_p50:.2f} s |")
    paired = result.paired_time_to_kick
    lines += ["", f"Both scored {result.both_scored} of {args.n}; there the time to kick averaged "
              f"{paired['planner']:.2f} s planned and {paired['reactive']:.2f} s reactive: the planner kicked "
              f"{result.planner_time_saved:.1%} sooner."]
    (out / "baseline.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out}/baseline.md, baseline.json")
    return 0


def cmd_calibrate(args) -> int:
    from nao_plan.envs.nao import calibrate

    variation = {k: getattr(args, k) for k in VARIATION_KEYS if getattr(args, k) is not None}
    names = PlannerConfig(actions=args.actions, **variation).action_names()  # refuses a bad variation by name
    provenance = {"action_set": args.actions, **{k: str(v) for k, v in variation.items()}}
    effects, jobs, results = calibrate.calibrated_table(names, args.rollouts, args.seed, "nao-plan calibrate",
                                                        provenance=provenance)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    effects.save(out)
    kicks = [r for j, r in zip(jobs, results) if effects.kinds[effects.index(j.name)] == "kick"]
    print(f"{len(jobs)} rollouts in {dict(effects.provenance)['seconds']} s; falls: {sum(r['fell'] for r in results)}; "
          f"kicks not begun within their approach time: {sum(r['missed'] for r in kicks)} of {len(kicks)}")
    flags = f"--actions {args.actions}" + "".join(
        f" --{k.replace('_', '-')} {','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in variation.items())
    print(f"wrote {out}; plan with it: nao-plan plan --effects {out} {flags} ...")
    return 0


def cmd_render(args) -> int:
    try:
        qpos = np.asarray(json.loads(Path(args.trajectory).read_text())["qpos"], np.float64)
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"{args.trajectory}: not a trajectory of `nao-plan execute` ({err})") from None
    if not _render(Path(args.out), qpos):
        return 1  # no OpenGL: `_render` said so in one line
    print(f"wrote {args.out}")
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
    import platform

    from tqdm import tqdm

    from nao_plan import paper
    from nao_plan.plotting import plot_tree

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.capacity is None:
        args.capacity = paper.CAPACITY
    started = time.perf_counter()
    # The readings of the paper's set and the full set with the chosen table, and the paper's set with the analytic
    # table (the paper's own speeds) unless that is the chosen one.
    readings = [(actions, actions, args.effects) for actions in paper.READINGS]
    if args.effects != "analytic":
        readings.append(("paper_analytic", "paper", "analytic"))
    physics = {"none": (), "table": ("table",), "all": ("table", "physics")}[args.physics]
    stages = len(readings) * len(paper.SCENARIOS) + 2 * len(physics) * len(paper.SCENARIOS)
    bar = tqdm(total=stages, unit="stage", disable=args.quiet, file=sys.stderr)
    plans, planners, results, executions, figures = {}, {}, {}, {}, {}
    effects_choice = args.effects
    for label, actions, effects in readings:
        args.actions, args.effects = actions, effects
        planner = planners[label] = _planner(args)
        for name, scenario in paper.SCENARIOS.items():
            bar.set_description(f"planning {name}, {label}")
            plan = plans[f"{name}/{label}"] = planner.plan(scenario)
            results[f"{name}/{label}"] = _plan_json(plan)
            figure = figures[f"fig8/{name}/{label}"] = f"fig8_{name}_{label}.png"
            plot_tree(out / figure, scenario, planner.explore(scenario), planner.effects.names,
                      f"{name}, actions {actions} ({effects} table): {plan.status}"
                      + (f", {plan.depth} actions" if plan.found else ""))
            bar.update()
    args.effects = effects_choice
    if physics:
        executions = _paper_executions(args, out, physics, planners["paper"], plans, results, figures, bar)
    bar.close()
    seconds = time.perf_counter() - started
    (out / "plans.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "executions.json").write_text(json.dumps(executions, indent=1) + "\n")
    from nao_plan.envs import Monitor

    settings = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs", "date": time.strftime("%Y-%m-%d"),
                "effects": args.effects, "schema": args.schema, "depth": args.depth, "capacity": args.capacity,
                "tolerances": planners["paper"].config.tolerances, "monitor": Monitor()}
    (out / "report.md").write_text(paper.report(results, executions, figures, planners["paper"].effects, settings,
                                                seconds))
    (out / "table2.md").write_text(paper.table2(plans) + "\n")
    print(paper.summary(results, executions))
    print(f"wrote {out}/report.md, table2.md, plans.json, executions.json and the figures ({seconds:.0f} s)")
    return 0


def _paper_executions(args, out: Path, physics, table_planner, plans, results, figures, bar) -> dict:
    """The `paper` set's plans of both experiences run in physics with the monitor: the table's (re-planning with the
    table planner) and, with `physics` holding 'physics', the physics-built search's (re-planning with it); Fig. 9 and
    a rendered animation of each (one line where there is no OpenGL)."""
    from nao_plan import paper
    from nao_plan.envs import execute
    from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner
    from nao_plan.envs.nao.render import NoRenderer, Videos
    from nao_plan.plotting import plot_execution

    planners = {"table": table_planner}
    if "physics" in physics:
        planners["physics"] = PhysicsPlanner(dataclasses.replace(PHYSICS_CONFIG, actions="paper", depth=args.depth,
                                                                 schema=args.schema), effects=_effects(args))
    executions, videos = {}, {}
    with Videos() as renderer:
        for model in physics:
            planner = planners[model]
            radius = planner.config.tolerances.target_radius
            for name, scenario in paper.SCENARIOS.items():
                key = f"{name}/{model}"
                if model == "physics":
                    bar.set_description(f"physics-built search, {name}")
                    plans[f"{name}/physics"] = planner.plan(scenario)
                    results[f"{name}/physics"] = _plan_json(plans[f"{name}/physics"])
                    bar.update()
                bar.set_description(f"executing {name} ({model} plan)")
                run = execute(scenario, plan=plans[f"{name}/{'paper' if model == 'table' else 'physics'}"],
                              planner=planner)
                executions[key] = paper.execution_record(scenario, run, radius)
                figure = figures[f"fig9/{name}/{model}"] = f"fig9_{name}_{model}.png"
                plot_execution(out / figure, scenario, run, radius, f"{name}, the {model} model's plan in physics: "
                               f"{run.outcome}, {run.replans} re-plans")
                # Drawn in a child process while the next run is planned and executed.
                videos[f"video/{key}"] = f"fig9_{name}_{model}.gif"
                renderer.draw(out / videos[f"video/{key}"], run.qpos)
                bar.update()
        bar.set_description("rendering the videos")
        try:
            renderer.written()
            figures.update(videos)
        except NoRenderer as err:
            figures["video/none"] = str(err)
            print(f"nao-plan: no video: {err}", file=sys.stderr)
    return executions


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="nao-plan", description=__doc__)
    sub = top.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan one scenario")
    _scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    _common(p)
    p.set_defaults(run=cmd_plan)
    s = sub.add_parser("sweep", help="plan N random scenarios, or the sweep of a configuration file (a grid of "
                       "variations), chunk by chunk into Parquet files; a killed sweep resumes; summarise")
    s.add_argument("config", nargs="?", help="a TOML file that says what to sweep (see nao_plan.sweep; then none of "
                   "the flags that say it); without one, the flags")
    s.add_argument("--n", type=int, default=10_000, help="random scenarios, >= 1 (default 10000; "
                   "nao_plan.random_scenarios: the ball on the field, the robot 0.5-5 m from it, the target 1-7 m)")
    s.add_argument("--seed", type=_seed, default=0, help="the scenarios' random key, in [0, 2**32 - 1] (default 0)")
    s.add_argument("--out", default="nao-plan-out/sweep", help="where sweep.json, chunks/, summary.md/json and "
                   "sweep.png go; a folder of the same sweep is resumed (default nao-plan-out/sweep)")
    s.add_argument("--rows-per-chunk", type=int, default=65_536, help="scenarios per chunk file, in [1, 2**22] "
                   "(default 65536)")
    s.add_argument("--physics-sample", type=int, default=0, help="the first scenarios (the sweep's are random: a "
                   "uniform sample) whose plans each variant runs in physics (see --physics-check), in [0, the first "
                   "chunk's rows] (default 0)")
    s.add_argument("--physics-check", choices=("monitor", "c", "mjx"), default="monitor", help="how the physics "
                   "sample runs: each plan with the monitor in MuJoCo's C engine, re-planning (monitor, the default), "
                   "or open loop as one batch in the C engine (c) or in MJX (mjx, for an accelerator)")
    s.add_argument("--chunk", type=int, help=f"scenarios per device and compiled call, in [1, 2**20] (default "
                   f"{CPU_CHUNK} on a CPU, {ACCELERATOR_CHUNK} on a GPU or TPU, "
                   f"less where that does not fit its memory)")
    s.add_argument("--processes", type=int, default=1, help="processes of a jax.distributed run, each planning "
                   "every P-th chunk on its own devices (default 1)")
    s.add_argument("--process-id", type=int, default=0, help="this process's index in [0, P - 1] (default 0)")
    s.add_argument("--coordinator", help="host:port of process 0, for jax.distributed.initialize")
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
                   "needs OpenGL; without a display, where libEGL is installed, MUJOCO_GL defaults to egl, which Mesa "
                   "serves on a CPU)")
    _common(e, executes=True)
    e.set_defaults(run=cmd_execute)
    c = sub.add_parser("calibrate", help="calibrate an effect table in physics: every primitive after every "
                                          "predecessor, rolled out in MuJoCo's C engine on every core (32 rollouts "
                                          "a pair: 4-5 min for the full set on a 2-core CPU)")
    c.add_argument("--actions", default="full", choices=tuple(ACTION_SETS), help="the action set (default full)")
    _variation_args(c)
    c.add_argument("--rollouts", type=int, default=32, help="rollouts per primitive and predecessor, in [2, 256] "
                   "(default 32)")
    c.add_argument("--seed", type=_seed, default=0, help="the rollouts' random lead-ins and balls, in [0, 2**32 - 1] "
                   "(default 0)")
    c.add_argument("--out", default="nao-plan-out/calibrate/effects.json",
                   help="the table to write, for --effects (default nao-plan-out/calibrate/effects.json; the shipped "
                   "table `nao` stays as it is)")
    c.set_defaults(run=cmd_calibrate)
    b = sub.add_parser("baseline", help="the planner's executions in physics beside the reactive behaviour RoboCup "
                                         "teams use (walk behind the ball, face the target, kick), on the same random "
                                         "scenarios: success, falls, time to kick")
    b.add_argument("--n", type=int, default=20, help="random scenarios (default 20; each is run twice, about 2 s)")
    b.add_argument("--seed", type=_seed, default=3, help="the scenarios' random key, in [0, 2**32 - 1] (default 3)")
    b.add_argument("--out", default="nao-plan-out/baseline", help="where baseline.md and baseline.json go "
                   "(default nao-plan-out/baseline)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    _common(b, model=False, executes=True)
    b.set_defaults(run=cmd_baseline)
    r = sub.add_parser("render", help="render a trajectory.json of `nao-plan execute` to an animated GIF")
    r.add_argument("trajectory", help="a trajectory.json written by `nao-plan execute`")
    r.add_argument("--out", default="nao-plan-out/execute/execution.gif", help="the GIF to write")
    r.set_defaults(run=cmd_render)
    q = sub.add_parser("paper", help="the paper's two experiences reproduced: planned with the readings of its "
                                      "action set and the full set, the paper set's plans executed in physics with "
                                      "the monitor; Table II, Fig. 8, Fig. 9, videos and report.md")
    q.add_argument("--out", default="nao-plan-out/paper", help="where the report and the figures go "
                   "(default nao-plan-out/paper)")
    q.add_argument("--physics", default="all", choices=("all", "table", "none"),
                   help="what runs in physics: 'all' (the default) the table's plans and the physics-built search's "
                   "plans, each executed; 'table' the table's plans only; 'none' nothing (planning only)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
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


def _headless_rendering() -> None:
    """Where MUJOCO_GL is unset on a Linux host without a display, MuJoCo's default (GLFW) needs a window it cannot
    open: ask for EGL instead, which renders off-screen on a GPU's driver or Mesa's software one, where libEGL is
    installed (without it EGL cannot serve either, and GLFW's failure says what to install).  MuJoCo reads the
    variable when it is first imported, so this runs before any command imports it."""
    import ctypes.util

    if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"


def main(argv=None) -> int:
    argv = _join_points(list(sys.argv[1:] if argv is None else argv))
    args = parser().parse_args(argv)
    args.argv = argv  # what was given, for commands that refuse flags beside a file
    _use_cpu_cores()
    _headless_rendering()
    try:
        return args.run(args)
    except (ValueError, OSError) as err:
        print(f"nao-plan: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
