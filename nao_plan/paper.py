"""The paper's two experiences (Shafii et al., Section 6): its scenarios, its Table II, and the rows that set a plan
executed in physics beside its prediction (`executed_steps`), for `nao-plan paper`."""

from __future__ import annotations

import dataclasses
import math

from nao_plan.scenario import Scenario

# The paper job's capacity unless given: with the nao table the full set's plan of experience 1 is proven at 4 096
# nodes a layer (at 256 and 1 024 it is found, and reported truncated).
CAPACITY = 4096
# "r = (-1.7; -1.11), b = (0; 0), and t = (7; 0)" and, for the second, "r is (-3.09; 0.37)"; the heading is not given.
SCENARIOS = {
    "experience_1": Scenario(robot=(-1.7, -1.11, 0.0), ball=(0.0, 0.0), target=(7.0, 0.0)),
    "experience_2": Scenario(robot=(-3.09, 0.37, 0.0), ball=(0.0, 0.0), target=(7.0, 0.0)),
}
# The action sets the job plans with: the paper's two readings and the full set.
READINGS = ("paper", "paper_left", "full")
# The paper's Table II: the robot's position before each of its six actions (experience 1).
TABLE_II = ((-1.72624, -1.11048), (-1.12624, -1.11048), (-0.526237, -1.11048), (-0.526237, -1.11048),
            (-0.526237, -1.11048), (-0.00301497, -0.515413))


@dataclasses.dataclass(frozen=True)
class ExecutedStep:
    """A plan's step as it ran in physics."""

    plan: int  # which plan it belonged to: 0 the first, k the k-th re-plan
    action: str
    time: float  # s from the start, when it began
    planned: tuple[float, float, float]  # the pose the plan had the robot in when it began (x, y, theta)
    executed: tuple[float, float, float]  # the torso's pose in physics then


def executed_steps(run) -> tuple[ExecutedStep, ...]:
    """The steps of `run`'s plans (`nao_plan.envs.Execution`) in the order they ran, each plan's up to the re-plan
    that cut it short, with the pose predicted and the pose measured when each began."""
    begins = (0.0, *run.replan_times)
    cut = (*run.replan_times, math.inf)
    dt = run.time[0] if len(run.time) else 0.0  # the control tick (the first record is after one)
    rows = []
    for k, plan in enumerate(run.plans):
        t, planned = begins[k], plan.start
        for step in plan.steps:
            if t >= cut[k] - 1e-9 or t > run.time[-1] + 1e-9:
                break
            tick = round(t / dt) - 1 if dt else -1
            executed = tuple(float(v) for v in run.base[tick]) if tick >= 0 else tuple(run.plans[0].start)
            rows.append(ExecutedStep(k, step.action, t, tuple(planned), executed))
            t, planned = t + step.duration, step.pose
    return tuple(rows)


def execution_record(scenario: Scenario, run, target_radius: float) -> dict:
    """What `executions.json` keeps of a run (`nao_plan.envs.Execution`): the outcome, its times, the re-plans and
    why, where the ball went, and `executed_steps`."""
    ball_end = run.ball[-1] if len(run.ball) else scenario.ball
    nearest = min(math.dist(b, scenario.target) for b in run.ball) if len(run.ball) else math.inf
    return {"outcome": run.outcome, "kicked_to_target": run.kicked_to_target,
            "time_to_kick_s": run.time_to_kick if math.isfinite(run.time_to_kick) else None,
            "physics_s": float(run.time[-1]) if len(run.time) else 0.0, "replans": run.replans,
            "reasons": list(run.reasons), "replan_times_s": list(run.replan_times),
            "ball_end": [float(v) for v in ball_end], "ball_end_to_target_m": math.dist(ball_end, scenario.target),
            "ball_nearest_to_target_m": nearest, "target_radius_m": target_radius,
            "steps": [dataclasses.asdict(s) for s in executed_steps(run)]}


LABELS = {"paper": "`paper` (two-way)", "paper_left": "`paper_left` (one-way)", "full": "`full`",
          "paper_analytic": "`paper`, analytic table", "physics": "`paper`, physics-built search"}


def _plan_cell(plan: dict | None) -> str:
    if plan is None:
        return "-"
    if not plan["found"]:
        return f"{plan['status']} (depth {plan['depth']})"
    return f"{plan['status']}, {len(plan['steps'])} actions, {plan['duration']:.2f} s"


def _run_cell(run: dict | None) -> str:
    if run is None:
        return "-"
    kick = f", kick ended {run['time_to_kick_s']:.2f} s" if run["time_to_kick_s"] is not None else ""
    return (f"**{run['outcome']}**{kick}, {run['replans']} re-plans; ball came within "
            f"{run['ball_nearest_to_target_m']:.2f} m of the target")


def table2(plans: dict) -> str:
    """`table2.md`: every plan (`{experience}/{label}` -> `Plan`) as the paper's Table II, and the paper's own."""
    lines = ["# The paper's two experiences, re-planned", "",
             "Ball (0, 0), target (7, 0); robot heading 0 (the paper does not give it).", ""]
    for key, plan in plans.items():
        name, label = key.split("/")
        lines += [f"## {name}: robot at {SCENARIOS[name].robot[:2]}, {LABELS[label]}", "",
                  plan.describe().replace("\n", "\n\n", 1), ""]
    lines += ["## The paper's Table II (experience 1), for comparison", "", "| # | x (m) | y (m) |", "|---|---|---|"]
    lines += [f"| {i} | {x} | {y} |" for i, (x, y) in enumerate(TABLE_II, 1)]
    return "\n".join(lines)


def summary(results: dict, executions: dict) -> str:
    """The results beside the paper's, a row per plan and per execution (markdown)."""
    lines = ["| | " + " | ".join(SCENARIOS) + " |", "|---|" + "---|" * len(SCENARIOS),
             "| the paper | 6 actions (its Table II), executed in its simulator and kicked | planned and executed (its "
             "Fig. 9); length not given |"]
    labels = sorted({k.split("/")[1] for k in results}, key=list(LABELS).index)
    for label in labels:
        lines.append(f"| {LABELS[label]} | " + " | ".join(_plan_cell(results.get(f"{n}/{label}")) for n in SCENARIOS)
                     + " |")
        model = {"paper": "table", "physics": "physics"}.get(label)
        if model and any(f"{n}/{model}" in executions for n in SCENARIOS):
            lines.append("| ... executed in physics with the monitor | " + " | ".join(
                _run_cell(executions.get(f"{n}/{model}")) for n in SCENARIOS) + " |")
    return "\n".join(lines)


def _steps_table(run: dict, with_paper: bool) -> list[str]:
    head = "| # | action | planned x, y (m) | executed x, y (m) | apart (m) |" + (" the paper's x, y (m) |"
                                                                                 if with_paper else "")
    lines = [head, "|---" * (6 if with_paper else 5) + "|"]
    for i, step in enumerate(run["steps"], 1):
        planned, executed = step["planned"], step["executed"]
        mark = f" (re-plan {step['plan']})" if step["plan"] else ""
        row = (f"| {i} | {step['action']}{mark} | {planned[0]:.3f}, {planned[1]:.3f} | {executed[0]:.3f}, "
               f"{executed[1]:.3f} | {math.dist(planned[:2], executed[:2]):.3f} |")
        if with_paper:
            row += f" {TABLE_II[i - 1][0]:.3f}, {TABLE_II[i - 1][1]:.3f} |" if i <= len(TABLE_II) else " - |"
        lines.append(row)
    return lines


def report(results: dict, executions: dict, figures: dict, effects, settings: dict, seconds: float) -> str:
    """`report.md`: each result beside the paper's, with what explains every difference; every figure in it read from
    `results` (`plans.json`), `executions` (`executions.json`), `effects` (the table the plans used) and `settings`
    (machine, date, table, schema, depth, capacity, and the `tolerances` and `monitor` the runs used)."""
    lines = ["# The paper's two experiences, reproduced", "",
             f"`nao-plan paper` on {settings['machine']}, {settings['date']}, {seconds:.0f} s. Ball (0, 0), target "
             f"(7, 0), the robot at the paper's positions facing +x (the paper gives no heading). Table "
             f"`{settings['effects']}`, schema {settings['schema']}, depth {settings['depth']}, capacity "
             f"{settings['capacity']}. Plans: `plans.json`; executions in MuJoCo's C engine with the monitor: "
             f"`executions.json`; every plan as the paper's Table II: `table2.md`.", "",
             "## The results beside the paper's", "", summary(results, executions), ""]
    for name in SCENARIOS:
        for model in ("table", "physics"):
            run = executions.get(f"{name}/{model}")
            if run is None:
                continue
            lines += [f"## {name}, the {model} model's plan: planned beside executed"
                      + (" beside the paper's Table II" if name == "experience_1" else ""), "",
                      "The pose before each step as the plan had it and as the torso was in physics when the step "
                      "began (steps after a re-plan are the new plan's).", ""]
            lines += _steps_table(run, name == "experience_1")
            if run["reasons"]:
                lines += ["", "Re-plans: " + "; ".join(f"{t:.2f} s: {r}" for t, r in zip(run["replan_times_s"],
                                                                                        run["reasons"])) + "."]
            lines += ["", f"![Fig. 9: {name}, {model} plan in physics]({figures[f'fig9/{name}/{model}']})", ""]
            video = figures.get(f"video/{name}/{model}")
            if video:
                lines += [f"Rendered run: [{video}]({video})", ""]
    if "video/none" in figures:
        lines += [f"No videos were rendered: {figures['video/none']}. `nao-plan render` renders a run's "
                  "`trajectory.json` (of `nao-plan execute`) where OpenGL is available.", ""]
    lines += ["## The explored trees (Fig. 8)", ""]
    lines += [f"![{key}]({figure})" for key, figure in figures.items() if key.startswith("fig8/")]
    lines += ["", "## Why the results differ from the paper's", ""] + _differences(
        results, executions, effects, settings["tolerances"], settings["monitor"])
    return "\n".join(lines) + "\n"


def _differences(results: dict, executions: dict, effects, tolerances, monitor) -> list[str]:
    """The report's explanations, each with the numbers it rests on."""
    out = []
    one = [results.get(f"experience_1/{label}") for label in ("paper", "paper_left", "paper_analytic")]
    paper, left, analytic = one
    if left is not None and paper is not None:
        out.append(f"- **The reading of the action set.** The paper names six actions and does not say which way its "
                   f"curves and its turn go. Read one-way (all counter-clockwise, `paper_left`), experience 1 is "
                   f"{_plan_cell(left)}: a robot right of its line would have to circle. Read two-way (each curve and "
                   f"the turn towards the side the geometry asks at each node, so six apply at every node: the "
                   f"paper's b = 6), it is {_plan_cell(paper)}. The two-way reading is the one that reproduces a "
                   f"plan of the paper's kind.")
    if analytic is not None and paper is not None:
        out.append(f"- **Our walk's speeds.** With the analytic table, whose straight walk goes 0.6 m a second as the "
                   f"paper's Table II does (its x grows by 0.6 m a step), experience 1 is {_plan_cell(analytic)}, "
                   f"the paper's length ({len(TABLE_II)} actions). The calibrated table is what this project's "
                   f"NAO does in physics: {_walk_speeds(effects)}; its plans are longer ({_plan_cell(paper)}).")
    kick = _kick_travel(effects)
    if kick is not None:
        travel, spread = kick
        reached = [f"{n}: {r['outcome']}, the ball came within {r['ball_nearest_to_target_m']:.2f} m of the target"
                   for n, r in ((k.split("/")[0] + f" ({k.split('/')[1]} plan)", r) for k, r in executions.items())]
        scenario = SCENARIOS["experience_1"]
        gap = math.dist(scenario.ball, scenario.target)
        reach = gap - tolerances.target_radius
        out.append(f"- **The kick's reach and the target's radius.** The paper's target is {gap:g} m from the ball and "
                   f"it gives no radius; ours is {tolerances.target_radius:g} m (half a goal of 2011), and a goal "
                   f"counts when the ball's path enters it. This project's kick rolls {travel:.2f} +- {spread:.2f} m "
                   f"after a straight walk (the table), so only the longer kicks reach {reach:g} m; the table planner "
                   f"counts a kick when its path enters the radius with probability >= "
                   f"{tolerances.goal_probability:g}, and at {gap:g} m that is a near thing. "
                   + ("In physics: " + "; ".join(reached) + "." if reached else ""))
    if "experience_1/physics" in results:
        out.append(f"- **The physics-built search** rolls every layer out in MuJoCo from the real physical states, so "
                   f"its kicks are kicks whose ball reached the target in the rollout: experience 1 "
                   f"{_plan_cell(results['experience_1/physics'])}, experience 2 "
                   f"{_plan_cell(results.get('experience_2/physics'))} (status `truncated`: its beam keeps 16 nodes "
                   f"a layer, so it does not prove the plan the fastest).")
    t, m = tolerances, monitor
    out.append(f"- **Tolerances.** The paper gives none; ours (`nao_plan.Tolerances`): the ball {t.kick_near:.2f}-"
               f"{t.kick_far:.2f} m ahead of the robot's centre and within {t.kick_half_width:.2f} m of its heading "
               f"line (HaBall), the heading within {t.heading:g} rad of the ball-to-target direction (BallDir), the "
               f"target's radius {t.target_radius:g} m (BallTarg). The monitor re-plans when the ball is "
               f"{m.ball_moved:g} m off, the robot {m.position_drift:g} m or {m.heading_drift:g} rad off, or a kick "
               f"has not begun {m.approach_seconds:g} s after it was asked for; the paper's re-planned when the robot "
               f"had not reached the ball after 10 s.")
    out.append("- **Simulator and robot.** The paper ran the RoboCup 3D simulator (SimSpark, ODE) and its team's walk; "
               "this is MuJoCo with a NAO model written from the 2011 SimSpark figures and this project's walk and "
               "kick (the README's physics section).")
    return out


def _walk_speeds(effects) -> str:
    """The straight walk's metres in its second, from standing and after a straight (the table's sequels)."""
    i = effects.index("straight")
    if effects.after is None:
        return f"the straight walk goes {effects.mean[i, 0]:.2f} m in its {effects.duration[i]:.0f} s"
    standing, walking = (effects.after.mean[effects.row(p), i, 0] for p in (None, "straight"))
    return (f"a straight walk goes {standing:.2f} m in its first second from standing and {walking:.2f} m in a second "
            f"after a straight walk")


def _kick_travel(effects):
    """The kick's mean travel and its sd (m) after a straight walk, or None without a kick primitive."""
    if "kick" not in effects.names:
        return None
    k = effects.index("kick")
    if effects.after is None:
        return float(effects.kick[k, 0]), float(math.sqrt(effects.kick_cov[k, 0, 0]))
    row = effects.row("straight" if "straight" in effects.names else None)
    return float(effects.after.kick[row, k, 0]), float(math.sqrt(effects.after.kick_cov[row, k, 0, 0]))
