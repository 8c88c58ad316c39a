"""Plans from the physics-built search, checked in full physics: how often they score, how well they predict.

For random scenarios (`nao_plan.random_scenarios`; by default the robot 0.3-2 m from the ball and the target 2-6 m
from it, as `execute_plans.py` draws them) the physics planner plans each from the robot standing at its pose;
every plan found is then (1) replayed open loop in MuJoCo's C engine from the same start (`nao_plan.envs.replay`),
and the end of each step compared with the plan's prediction, and (2) executed with
the monitor, re-planning in physics from the robot's state as it is (`execute(..., model="physics")`).  For
comparison the same scenarios are executed with the table planner (`execute(..., model="table")`).  Also: the
paper's two scenarios planned in physics in a fresh process, compile included.  Results are appended scenario by
scenario to experiments/results/physics_plans/<name>/runs-<part>.jsonl (a killed run resumes where it stopped) and
summarised, over every part, in summary.md / summary.json.  `--parts K --part i` runs every K-th scenario from
the i-th, so that K processes share the cores (then `--summarise` merges them), and `--processes K` starts those K
processes itself and summarises when they end; `--first N` leaves the scenarios
before the N-th to other processes (or another machine: each row records its machine's CPU count, and plan times
are summarised per machine).

    python experiments/physics_plans.py [--n 200] [--seed 1] [--capacity 16] [--engine c] [--name cpu]
        [--processes 16 --threads 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

OUT = Path(__file__).parent / "results" / "physics_plans"
PAPER = """
import json, sys, time
start = time.perf_counter()
import dataclasses
from nao_plan import Scenario
from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner
planner = PhysicsPlanner(dataclasses.replace(PHYSICS_CONFIG, capacity=int(sys.argv[1])), engine=sys.argv[2])
robot = tuple(float(v) for v in sys.argv[3].split(","))
plan = planner.plan(Scenario(robot=robot, ball=(0.0, 0.0), target=(7.0, 0.0)))
print(json.dumps({"seconds": time.perf_counter() - start, "status": plan.status, "actions": plan.actions,
                  "duration": plan.duration, "falls": plan.falls}))
"""


def machine() -> dict:
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "jax": jax.__version__, "devices": [str(d) for d in jax.devices()], "date": time.strftime("%Y-%m-%d"),
            "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                     cwd=Path(__file__).parent).stdout.strip()}


def _angle(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def run_one(index: int, scenario, physics, table_planner) -> dict:
    from nao_plan.envs import execute, replay

    row = {"index": index, "cpus": os.cpu_count(), "robot": scenario.robot, "ball": scenario.ball,
           "target": scenario.target}
    start, costs = time.perf_counter(), []
    plan = physics.plan(scenario, progress=costs.append)
    row.update(plan_seconds=time.perf_counter() - start, status=plan.status, actions=plan.actions,
               duration=plan.duration if plan.found else None, falls=plan.falls,
               rollouts=sum(c.rollouts for c in costs), physics_steps=sum(c.physics_steps for c in costs),
               beyond_reach=sum(c.beyond_reach for c in costs), pushes=sum(c.pushes for c in costs))
    if not plan.found:
        return row
    replayed = replay(scenario, plan)
    predicted = np.array([s.pose for s in plan.steps])[:len(replayed.poses)]
    row.update(feet=[s.foot for s in plan.steps], predicted_poses=predicted.tolist(),
               predicted_balls=[list(s.ball) for s in plan.steps],
               replayed_poses=replayed.poses.tolist(), replayed_balls=replayed.balls.tolist(),
               replay_outcome=replayed.outcome,
               replay_position_error=np.hypot(*(replayed.poses[:, :2] - predicted[:, :2]).T).tolist(),
               replay_heading_error=[abs(_angle(a - b)) for a, b in zip(replayed.poses[:, 2], predicted[:, 2])])
    start = time.perf_counter()
    run = execute(scenario, plan, planner=physics)
    row.update(execute_seconds=time.perf_counter() - start, outcome=run.outcome, replans=run.replans,
               reasons=list(run.reasons), replan_falls=sum(p.falls for p in run.plans[1:]),
               ball_closest=float(np.min(np.linalg.norm(run.ball - np.asarray(scenario.target), axis=1))))
    table = execute(scenario, planner=table_planner)
    row.update(table_outcome=table.outcome, table_replans=table.replans)
    return row


def summarise(rows: list, header: dict) -> tuple[dict, str]:
    planned = [r for r in rows if r.get("actions")]
    executed = [r for r in planned if "outcome" in r]
    outcomes = {}
    for r in executed:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    table = {}
    for r in executed:
        table[r["table_outcome"]] = table.get(r["table_outcome"], 0) + 1
    end_position = [r["replay_position_error"][-1] for r in executed if r["replay_position_error"]]
    end_heading = [r["replay_heading_error"][-1] for r in executed if r["replay_heading_error"]]
    step_position = [e for r in executed for e in r["replay_position_error"]]
    step_heading = [e for r in executed for e in r["replay_heading_error"]]
    within = [p <= 0.15 and h <= 0.15 for p, h in zip(end_position, end_heading)]
    # Where the kick's ball passed nearest the target, replayed against predicted (plans whose replay scored).
    kick_ball = [math.dist(r["replayed_balls"][-1], r["predicted_balls"][-1]) for r in executed
                 if "replayed_balls" in r  # (rows of first_run/, written before these fields, have none)
                 and r["replay_outcome"] == "scored" and len(r["replayed_balls"]) == len(r["predicted_balls"])]
    before_kick = [max(r["replay_position_error"][:-1], default=0.0) for r in executed if r["replay_position_error"]]
    seconds = [r["plan_seconds"] for r in rows if r["cpus"] == header["machine"]["cpus"]]
    elsewhere = {}
    for r in rows:
        if r["cpus"] != header["machine"]["cpus"]:
            elsewhere.setdefault(r["cpus"], []).append(r["plan_seconds"])
    summary = dict(header, scenarios=len(rows), planned=len(planned), executed=len(executed), outcomes=outcomes,
                   scored_rate=outcomes.get("scored", 0) / max(1, len(executed)),
                   table_outcomes=table, table_scored_rate=table.get("scored", 0) / max(1, len(executed)),
                   replay_scored=sum(r["replay_outcome"] == "scored" for r in executed),
                   replay_end_within_0_15=float(np.mean(within)) if within else None,
                   replay_kick_ball_error_p50_p95=[float(np.percentile(kick_ball, q)) for q in (50, 95)]
                   if kick_ball else None,
                   replay_before_kick_position_error_p95=float(np.percentile(before_kick, 95)) if before_kick else None,
                   replay_step_position_error_p50_p95=[float(np.percentile(step_position, q)) for q in (50, 95)]
                   if step_position else None,
                   replay_step_heading_error_p50_p95=[float(np.percentile(step_heading, q)) for q in (50, 95)]
                   if step_heading else None,
                   replay_step_error_max=[float(max(step_position)), float(max(step_heading))] if step_position else None,
                   plan_seconds_cpus=header["machine"]["cpus"],
                   plan_seconds_p50_p95_max=[float(np.percentile(seconds, 50)), float(np.percentile(seconds, 95)),
                                             float(max(seconds))] if seconds else None,
                   plan_seconds_elsewhere={cpus: [float(np.percentile(v, 50)), float(np.percentile(v, 95)),
                                                  float(max(v)), len(v)] for cpus, v in elsewhere.items()},
                   falls_in_search=sum(r["falls"] for r in rows),
                   rollouts=sum(r["rollouts"] for r in rows), beyond_reach=sum(r["beyond_reach"] for r in rows),
                   pushes=sum(r.get("pushes", 0) for r in rows),  # (rows of runs before the push rule have none)
                   replay_outliers=[{"index": r["index"], "position": r["replay_position_error"][-1],
                                     "heading": r["replay_heading_error"][-1]} for r in executed
                                    if r["replay_position_error"] and (r["replay_position_error"][-1] > 0.15
                                                                       or r["replay_heading_error"][-1] > 0.15)],
                   failures=[{"index": r["index"], "outcome": r["outcome"], "reasons": r["reasons"][-3:],
                              "ball_closest": r.get("ball_closest")} for r in executed if r["outcome"] != "scored"])
    lines = [f"# Physics plans checked in full physics ({header['machine']['date']})", "",
             f"Machine: {header['machine']['platform']}, {header['machine']['cpus']} CPUs; summarised at commit "
             f"{header['machine']['commit']}; engine "
             f"{header['engine']}; config {header['config']}.", "",
             "| quantity | value |", "|---|---|",
             f"| random scenarios (seed {header['seed']}) | {len(rows)} |",
             f"| planned in physics | {len(planned)} |",
             f"| executed with the monitor, physics plans and re-plans | {outcomes} |",
             f"| scored (physics) | {summary['scored_rate']:.1%} |",
             f"| the same scenarios, table planner (`execute` default) | {table} ({summary['table_scored_rate']:.1%} "
             "scored) |",
             f"| open-loop replay scored | {summary['replay_scored']} of {len(executed)} |",
             f"| replay ends within 0.15 m and 0.15 rad of the prediction | {summary['replay_end_within_0_15']} |",
             f"| replay: largest position error before the kick, p95 over plans | "
             f"{summary['replay_before_kick_position_error_p95']} m |",
             f"| replay: the kick's ball at its closest approach, from the predicted, p50 / p95 | "
             f"{summary['replay_kick_ball_error_p50_p95']} m |",
             f"| replay step error p50 / p95 | {summary['replay_step_position_error_p50_p95']} m, "
             f"{summary['replay_step_heading_error_p50_p95']} rad |",
             f"| replay step error, the largest | {summary['replay_step_error_max']} (m, rad) |"]
    if seconds:
        lines.append(f"| physics plan time p50 / p95 / max, one C-engine thread, on this {header['machine']['cpus']}"
                     f"-CPU machine | {summary['plan_seconds_p50_p95_max']} s |")
    lines += [f"| the same on a {cpus}-CPU machine (scenarios run there) | {v[:3]} s ({v[3]} scenarios) |"
              for cpus, v in summary["plan_seconds_elsewhere"].items()]
    lines += [f"| rollouts that fell during the searches | {summary['falls_in_search']} of {summary['rollouts']} |",
             f"| walking rollouts beyond the bound's reach | {summary['beyond_reach']} |",
             f"| walks and kick approaches that pushed the ball (no successor) | {summary['pushes']} |"]
    for name, paper in header.get("paper_scenarios", {}).items():
        lines.append(f"| the paper's {name.replace('_', ' ')}, planned in a fresh process | {paper['status']}, "
                     f"{len(paper['actions'])} actions, {paper['seconds']:.0f} s with the compile |")
    if summary["replay_outliers"]:
        lines += ["", "Replays ending farther than 0.15 m or 0.15 rad from the prediction:", ""]
        lines += [f"- scenario {o['index']}: {o['position']:.3f} m, {o['heading']:.3f} rad"
                  for o in summary["replay_outliers"]]
    if summary["failures"]:
        lines += ["", "Failures (the monitor's last re-plan reasons; where the ball passed nearest the target):", ""]
        lines += [f"- scenario {f['index']}: {f['outcome']}: {'; '.join(f['reasons']) or 'no re-plan'}"
                  + (f"; the ball passed {f['ball_closest']:.2f} m from the target" if f["ball_closest"] else "")
                  for f in summary["failures"]]
    return summary, "\n".join(lines) + "\n"


def paper_timings(capacity: int, engine: str) -> dict:
    out = {}
    for name, robot in (("experience_1", "-1.7,-1.11,0"), ("experience_2", "-3.09,0.37,0")):
        done = subprocess.run([sys.executable, "-c", PAPER, str(capacity), engine, robot], capture_output=True,
                              text=True, check=True)
        out[name] = json.loads(done.stdout.strip().splitlines()[-1])
        print(name, out[name], flush=True)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--capacity", type=int, default=16)
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--name", default="cpu", help="the results folder's name")
    ap.add_argument("--skip-paper", action="store_true", help="do not time the paper's two scenarios")
    ap.add_argument("--robot-distance", default="0.3,2.0", help="m, the robot from the ball (lo,hi)")
    ap.add_argument("--target-distance", default="2.0,6.0", help="m, the target from the ball (lo,hi)")
    ap.add_argument("--parts", type=int, default=1, help="processes sharing the scenarios")
    ap.add_argument("--part", type=int, default=0, help="which of them this is (0-based)")
    ap.add_argument("--processes", type=int, default=1,
                    help="start the parts itself, this many at once (as --parts K --part i each), then summarise")
    ap.add_argument("--first", type=int, default=0, help="the first scenario this process may run")
    ap.add_argument("--threads", type=int, help="C-engine threads (default: every core)")
    ap.add_argument("--summarise", action="store_true", help="only merge the parts' runs into the summary")
    args = ap.parse_args(argv)
    if args.processes < 1 or (args.processes > 1 and (args.parts != 1 or args.summarise)):
        ap.error("--processes: must be >= 1, and given without --parts and --summarise")
    import nao_plan
    from nao_plan.envs.nao import rollouts
    from nao_plan.envs.nao.execute import calibrated_planner
    from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner

    out = OUT / args.name
    out.mkdir(parents=True, exist_ok=True)
    config = dataclasses.replace(PHYSICS_CONFIG, capacity=args.capacity)
    header = {"machine": machine(), "seed": args.seed, "engine": args.engine, "parts": args.parts,
              "robot_distance": args.robot_distance, "target_distance": args.target_distance,
              "config": {"actions": config.actions, "depth": config.depth, "capacity": config.capacity,
                         "kick_near": config.tolerances.kick_near}}
    if not (args.skip_paper or args.summarise):
        header["paper_scenarios"] = paper_timings(args.capacity, args.engine)
        (out / "paper.json").write_text(json.dumps(header["paper_scenarios"], indent=1) + "\n")
    if args.processes > 1:
        # The parts, each a process of this script; the summary below once all have ended.
        same = [f"--{k.replace('_', '-')}={getattr(args, k)}" for k in (
            "n", "seed", "capacity", "engine", "name", "robot_distance", "target_distance", "first", "threads")
            if getattr(args, k) is not None]
        parts = [subprocess.Popen([sys.executable, __file__, *same, "--skip-paper", f"--parts={args.processes}",
                                   f"--part={i}"]) for i in range(args.processes)]
        if any(p.wait() for p in parts):
            sys.exit("physics_plans: a part failed (its output above); its finished rows are kept: run again")
    elif not args.summarise:
        engine = rollouts.CEngine(threads=args.threads) if args.engine == "c" else args.engine
        physics = PhysicsPlanner(config, engine=engine)
        table = calibrated_planner()
        span = lambda text: tuple(float(v) for v in text.split(","))
        scenarios = nao_plan.random_scenarios(jax.random.key(args.seed), args.n,
                                              robot_distance=span(args.robot_distance),
                                              target_distance=span(args.target_distance))
        log = out / (f"runs-{args.part}.jsonl" if args.first == 0 else f"runs-{args.first}-{args.part}.jsonl")
        done = {json.loads(line)["index"] for line in log.read_text().splitlines()} if log.exists() else set()
        with open(log, "a") as f:
            for i in range(args.first + args.part, args.n, args.parts):
                if i in done:
                    continue
                row = run_one(i, scenarios[i], physics, table)
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(f"{i}: {row['status']} {row.get('outcome')} (table {row.get('table_outcome')}) "
                      f"{row['plan_seconds']:.1f} s", flush=True)
        if args.parts > 1:
            return
    rows = [json.loads(line) for log in sorted(out.glob("runs-*.jsonl")) for line in log.read_text().splitlines()]
    if (out / "paper.json").exists():
        header["paper_scenarios"] = json.loads((out / "paper.json").read_text())
    summary, text = summarise(sorted(rows, key=lambda r: r["index"]), header)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
