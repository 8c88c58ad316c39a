"""Executing a plan in full physics, MuJoCo's C engine, with the paper's monitor (its Fig. 5 and 6).

The robot starts standing with its torso at the scenario's pose and the ball at its place.  The plan's
primitives run one after the other through the motion controller (`motion.control`), the walk carrying
on from one primitive to the next as in a game: a walking primitive for its duration, a kick until the
robot has walked up to the ball, kicked and stands again.  After each walking primitive the monitor
compares the world with the plan's prediction and re-plans, from the measured torso pose and ball, when

- the ball lies more than `Monitor.ball_moved` from where the plan has it,
- the torso is more than `Monitor.position_drift` from the pose the plan predicted, or turned more than
  `Monitor.heading_drift` from it, or
- the plan's walking is done and its kick has not begun within `Monitor.approach_seconds` (the plan's
  time ran out without reaching the ball).

After the kick the ball rolls until it comes within the target's radius (the planner's model: the target
catches a ball whose path passes that close) or comes to rest.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import mujoco
import numpy as np

from nao_plan.effects import PRIMITIVES
from nao_plan.envs.nao import c_engine, calibrate, constants, kick, motion, walk
from nao_plan.planner import Plan, Planner, PlannerConfig
from nao_plan.propositions import Tolerances
from nao_plan.scenario import Scenario

# How `execute` plans unless given a planner.  The full action set: the paper's six primitives turn left only,
# so a robot that drifted past its heading must turn nearly a full circle, beyond the depth, and re-planning in
# physics with them mostly finds no plan (`experiments/execute_plans.py`).  Room for 1 024 nodes per layer: the
# full set overflows 256 in half of the random scenarios.  The kick zone's near edge at 0.15 m: a ball nearer
# than 0.13 m touches the feet while the robot walks up to it (the kick primitive's approach).  Together these
# took 26 to 31 scored and 4 to 1 without a plan of 50 random scenarios in a trial on this project's CPU.
EXECUTION_CONFIG = PlannerConfig(actions="full", capacity=1024, tolerances=Tolerances(kick_near=0.15))
ROLL_SECONDS = 15.0  # s: the longest the ball is followed after a kick (an 8 m kick rolls about 7 s)

_control = jax.jit(motion.control)


@dataclasses.dataclass(frozen=True)
class Monitor:
    """When to re-plan, checked after each walking primitive (see the module's docstring)."""

    ball_moved: float = 0.15  # m
    position_drift: float = 0.30  # m
    heading_drift: float = 0.30  # rad: the planner's BallDir tolerance
    approach_seconds: float = calibrate.APPROACH_SECONDS  # s: the calibration's kicks began within it
    max_replans: int = 20
    max_seconds: float = 60.0  # s of physics, every plan together

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ValueError(f"monitor.{f.name}: must be a finite number > 0 (got {v!r})")


@dataclasses.dataclass(frozen=True)
class Execution:
    """What happened when a plan ran in physics."""

    # 'scored' (the ball came within the target's radius), 'missed' (kicked, not to the target), 'fell',
    # 'no_plan' (the planner had none, or the world left its domain), 'gave_up' (`Monitor.max_replans` or
    # `max_seconds` ran out)
    outcome: str
    kicked_to_target: bool  # the kick sent it there (a walk can push the ball into the target too)
    time_to_kick: float  # s from the start until the last kick ended (the plan's duration includes its kick)
    replans: int
    reasons: tuple[str, ...]  # why each re-plan happened, in order
    plans: tuple[Plan, ...]  # the first plan and each re-plan
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3] the torso's (x, y, yaw)
    ball: np.ndarray  # [T, 2]


@functools.lru_cache(maxsize=1)
def calibrated_planner() -> Planner:
    """The planner `execute` uses unless given one: the physics-calibrated effect table, `EXECUTION_CONFIG`."""
    return Planner(calibrate.default_effects(), EXECUTION_CONFIG)


def execute(scenario: Scenario, plan: Plan | None = None, planner: Planner | None = None,
            monitor: Monitor = Monitor(), model: mujoco.MjModel | None = None,
            move_ball: tuple[float, tuple[float, float]] | None = None) -> Execution:
    """Run `plan` (default: `planner`'s plan of `scenario`) in the C engine, re-planning with `planner`
    (default `calibrated_planner()`) as `monitor` says.  `move_ball` = (time s, (x, y)): someone puts the
    ball elsewhere at that time (the world drifting away from the plan)."""
    planner = calibrated_planner() if planner is None else planner
    scenario = planner.check(scenario)[0]  # bad input is refused before anything runs
    plan = planner.plan(scenario) if plan is None else plan
    walk_params, kick_params = walk.default_params(), kick.default_params()
    state = motion.init(walk_params)
    sim = c_engine.Simulation(state.walk.targets, model, ball=scenario.ball, pose=scenario.robot)
    radius = planner.config.tolerances.target_radius
    target = np.asarray(scenario.target)
    times, bases, balls = [], [], []
    pending_move = move_ball

    def advance(action) -> bool:
        """One control tick; whether the robot has fallen."""
        nonlocal state, pending_move
        if pending_move is not None and sim.time >= pending_move[0]:
            sim.place_ball(pending_move[1])
            pending_move = None
        state, targets = _control(walk_params, kick_params, state, action, sim.seen_ball(), sim.gyro)
        sim.tick(targets)
        times.append(sim.time)
        bases.append(sim.torso())
        balls.append(sim.ball)
        return sim.fallen()

    def finish(outcome: str, kicked: bool = False, kick_ended: float = math.nan) -> Execution:
        base = np.array(bases).reshape(-1, 3)
        return Execution(outcome=outcome, kicked_to_target=kicked, time_to_kick=kick_ended, replans=len(plans) - 1,
                         reasons=tuple(reasons), plans=tuple(plans), time=np.array(times), base=base,
                         ball=np.array(balls).reshape(-1, 2))

    plans, reasons = [plan], []
    dt = constants.CONTROL_DT
    while True:
        if not plans[-1].found:
            return finish("no_plan")
        reason = None
        for step in plans[-1].steps:
            action = motion.primitive_action(step.action)
            if PRIMITIVES[step.action].kind != "kick":
                for _ in range(round(step.duration / dt)):
                    if advance(action):
                        return finish("fell")
                reason = _drift(monitor, step, sim)
                if reason is not None:
                    break
                continue
            asked = sim.time
            while not bool(state.kicking):
                if sim.time - asked >= monitor.approach_seconds:
                    reason = f"the kick had not begun {monitor.approach_seconds:.1f} s after it was asked for"
                    break
                if advance(action):
                    return finish("fell")
            if reason is not None:
                break
            began = len(balls)
            while bool(state.kicking):
                if advance(np.zeros(4, np.float32)):
                    return finish("fell")
            ended = sim.time
            closest = float(np.min(np.linalg.norm(np.array(balls[began:]) - target, axis=1)))  # since the kick began
            while closest > radius:
                resting = np.linalg.norm(balls[-1] - balls[-2]) / dt < calibrate.REST_SPEED
                if resting or sim.time - ended >= ROLL_SECONDS:
                    return finish("missed", False, ended)
                if advance(np.zeros(4, np.float32)):
                    return finish("fell")
                closest = min(closest, float(np.linalg.norm(balls[-1] - target)))
            return finish("scored", True, ended)
        if reason is None:  # a plan whose kick did not end the run: cannot happen for a plan that ends in a kick
            reason = "the plan ended without a kick"
        reasons.append(reason)
        if np.linalg.norm(sim.ball - target) <= radius:  # the robot walked it in
            return finish("scored")
        if len(plans) > monitor.max_replans or sim.time >= monitor.max_seconds:
            return finish("gave_up")
        measured = Scenario(robot=sim.torso(), ball=tuple(float(v) for v in sim.ball), target=scenario.target,
                            obstacles=scenario.obstacles)
        try:
            plans.append(planner.plan(measured))
        except ValueError as err:  # the world left the planner's domain (the ball off the field, say)
            reasons.append(f"could not re-plan: {err}")
            return finish("no_plan")


def _drift(monitor: Monitor, step, sim: c_engine.Simulation) -> str | None:
    """Why the world has drifted from the plan's prediction after `step`, or None."""
    ball_off = float(np.hypot(*(sim.ball - np.asarray(step.ball))))
    if ball_off > monitor.ball_moved:
        return f"the ball lay {ball_off:.2f} m from where the plan had it"
    x, y, yaw = sim.torso()
    off = math.hypot(x - step.pose[0], y - step.pose[1])
    if off > monitor.position_drift:
        return f"the robot stood {off:.2f} m from the predicted pose"
    turned = abs(math.remainder(yaw - step.pose[2], 2 * math.pi))
    if turned > monitor.heading_drift:
        return f"the robot faced {turned:.2f} rad from the predicted heading"
    return None
