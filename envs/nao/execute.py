"""Executing a plan in full physics, MuJoCo's C engine, with the paper's monitor (its Fig. 5 and 6).

The robot starts standing with its torso at the scenario's pose and the ball at its place.  The plan's
primitives run one after the other through the motion controller (`motion.control`), the walk carrying
on from one primitive to the next as in a game: a walking primitive for its duration, a kick until the
robot has walked up to the ball, turning to aim at the target (`motion.aim`), kicked (with the foot the plan
names, else the one on the ball's side) and stands again.  After each walking primitive the monitor
compares the world with the plan's prediction and re-plans, from the measured torso pose and ball, when

- the ball lies more than `Monitor.ball_moved` from where the plan has it,
- the torso is more than `Monitor.position_drift` from the pose the plan predicted, or turned more than
  `Monitor.heading_drift` from it, or
- the plan's walking is done and its kick has not begun within `Monitor.approach_seconds` (the plan's
  time ran out without reaching the ball), or
- (`Monitor.clearance`, a table planner's plans) the next walk, taken in the planner's own model from the
  measured torso pose, would pass the ball nearer than the planner's `Tolerances.ball_clearance` or run into an
  obstacle: a drift well within `position_drift` can put a foot into the ball (3 of 400 random runs pushed it on,
  2026-12-24).  The check of classical plan monitors (what the next step needs, tested in the world as it is),
  applied to the physical conditions alone: the schema's propositions, tested so, broke on drifts of centimetres
  that the kick's approach absorbs, and re-planned 1.7 times a run.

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

from nao_plan.checks import finite_number
from nao_plan.effects import check_primitives, primitive
from nao_plan.envs.nao import c_engine, constants, kick, motion, walk
from nao_plan.planner import Plan, Planner, PlannerConfig
from nao_plan.propositions import Tolerances
from nao_plan.reference import Reference
from nao_plan.scenario import Field, Scenario

# How `execute` plans unless given a planner.  The full action set: with the paper's six primitives read one way
# (`paper_left`) a robot that drifted past its heading must turn nearly a full circle, beyond the depth, and
# re-planning in physics with them mostly found no plan (`experiments/execute_plans.py`; the two-way reading, the
# `paper` set now, was not tried in physics).  Room for 1 024 nodes per layer: the
# full set overflows 256 in half of the random scenarios.  The kick zone's near edge at 0.15 m: a ball nearer
# than 0.13 m touches the feet while the robot walks up to it (the kick primitive's approach).  Together these
# took 26 to 31 scored and 4 to 1 without a plan of 50 random scenarios in a trial on this project's CPU.  Walks
# keep the ball 0.20 m from the robot's centre, for the same reason: a plan that walked through the ball had the
# monitor re-plan in a third of the runs (`experiments/execute_plans.py`), and at 0.15 m the toes of a robot
# turning beside the ball still pushed it away, off the field in 3 of 400 runs of `nao-plan baseline` (seeds 3
# and 21, 2026-12-24; none at 0.20 m, with `Monitor.clearance`).  Depth 12: 4 of those 400 scenarios need 11 actions.
EXECUTION_CONFIG = PlannerConfig(actions="full", capacity=1024, depth=12,
                                 tolerances=Tolerances(kick_near=0.15, ball_clearance=0.20))

_control = jax.jit(motion.control)


@dataclasses.dataclass(frozen=True)
class Monitor:
    """When to re-plan, checked after each walking primitive (see the module's docstring)."""

    ball_moved: float = 0.15  # m
    position_drift: float = 0.30  # m
    heading_drift: float = 0.30  # rad: the planner's BallDir tolerance
    approach_seconds: float = motion.APPROACH_SECONDS  # s: the calibration's kicks began within it
    max_replans: int = 20
    max_seconds: float = 60.0  # s of physics, every plan together
    # Re-plan where a table planner's next walk, in its model from the world as measured, would touch the ball.
    clearance: bool = True

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name == "clearance":
                if not isinstance(self.clearance, bool):
                    raise ValueError(f"monitor.clearance: must be True or False (got {self.clearance!r})")
                continue
            finite_number(f"monitor.{f.name}", getattr(self, f.name))


@dataclasses.dataclass(frozen=True)
class Execution:
    """What happened when a plan ran in physics."""

    # 'scored' (the ball came within the target's radius), 'missed' (kicked, not to the target), 'fell',
    # 'no_plan' (the planner had none, or the world left its domain), 'gave_up' (`Monitor.max_replans` or
    # `max_seconds` ran out), 'left_field' (the torso went `OFF_FIELD` beyond the lines), 'diverged' (the physics became
    # unstable); the last three say why in `reasons`
    outcome: str
    kicked_to_target: bool  # the kick sent it there (a walk can push the ball into the target too)
    time_to_kick: float  # s from the start until the last kick ended (the plan's duration includes its kick)
    replans: int
    reasons: tuple[str, ...]  # why each re-plan happened, in order
    replan_times: tuple[float, ...]  # s, when each re-plan started (as many as the plans after the first)
    plans: tuple[Plan, ...]  # the first plan and each re-plan
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3] the torso's (x, y, yaw)
    ball: np.ndarray  # [T, 2]
    qpos: np.ndarray  # [T, nq] the scene's whole configuration after each tick (to render the run again)


@functools.lru_cache(maxsize=1)
def calibrated_planner() -> Planner:
    """The planner `execute` uses unless given one: the physics-calibrated effect table, `EXECUTION_CONFIG`."""
    return Planner("nao", EXECUTION_CONFIG)


@functools.lru_cache(maxsize=1)
def physics_planner():
    """The planner `execute(..., model="physics")` uses unless given one: the search tree rolled out in MuJoCo's C
    engine, `physics_planner.PHYSICS_CONFIG`."""
    from nao_plan.envs.nao.physics_planner import PhysicsPlanner

    return PhysicsPlanner()


MODELS = ("table", "physics")
OUTCOMES = ("scored", "missed", "fell", "no_plan", "gave_up", "left_field", "diverged")  # `Execution.outcome`


class RunEnded(Exception):
    """The world ended the run on a tick, whatever the plan was doing: `outcome` ('gave_up' when the physics ran
    its time, 'left_field' when the robot's torso left the field, 'diverged' when MuJoCo found the physics state
    unstable) and `reason`."""

    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


# m: a robot this far beyond the field's lines has left the game (a step or two over them, going round a ball near the
# line, has not; with the pushes of `experiments/disturbed_executions.py` 4 of 200 runs stepped just over a line).
OFF_FIELD = 1.0
# MuJoCo's warnings of a physics state gone bad: it resets the state to the model's rest pose and carries on, so a
# run that met one would go on from a teleported robot.
_UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)


class World:
    """The robot and the ball in the C engine, run a tick at a time (a plan's primitives, `walk` and `kick`, or any
    behaviour's actions, `advance`), every tick recorded, until `deadline` s of physics."""

    def __init__(self, scenario: Scenario, scene: mujoco.MjModel | None, move_ball, deadline: float = math.inf,
                 field: Field = Field(), deadline_reason: str = "its time limit", push=None):
        self.walk_params, self.kick_params = walk.default_params(), kick.default_params()
        self.state = motion.init(self.walk_params)
        self.sim = c_engine.Simulation(self.state.walk.targets, scene, ball=scenario.ball, pose=scenario.robot)
        self.target = np.asarray(scenario.target)
        self.times, self.bases, self.balls, self.qpos = [], [], [], []
        self.kick_began, self.kick_ended, self.closest_ball = 0, math.nan, None
        self.replan_times = []
        self._move, self._push = move_ball, push
        self.deadline, self._deadline_reason = deadline, deadline_reason
        self.field = field

    def advance(self, action) -> bool:
        """One control tick; whether the robot has fallen (`RunEnded` once the deadline has come, or when the robot
        has left the field or the physics became unstable)."""
        if self.sim.time >= self.deadline:
            raise RunEnded("gave_up", f"the physics ran {self._deadline_reason} ({self.deadline:g} s)")
        if self._move is not None and self.sim.time >= self._move[0]:
            self.sim.place_ball(self._move[1])
            self._move = None
        push = None
        if self._push is not None and self.sim.time >= self._push[0]:
            push, self._push = np.array([*self._push[1], 0.0]), None
        self.state, targets = _control(self.walk_params, self.kick_params, self.state, action, self.sim.seen_ball(),
                                       self.sim.aim(self.target), self.sim.gyro)
        unstable = sum(self.sim.data.warning[w].number for w in _UNSTABLE)
        self.sim.tick(targets, push)
        if sum(self.sim.data.warning[w].number for w in _UNSTABLE) > unstable:
            raise RunEnded("diverged", f"MuJoCo found the physics state unstable at {self.sim.time:.2f} s (and reset it)")
        torso = self.sim.torso()
        hx, hy = self.field.half_extent
        if abs(torso[0]) > hx + OFF_FIELD or abs(torso[1]) > hy + OFF_FIELD:
            raise RunEnded("left_field", f"the robot left the field at ({torso[0]:.2f}, {torso[1]:.2f}) m, "
                         f"{self.sim.time:.2f} s")
        self.times.append(self.sim.time)
        self.bases.append(torso)
        self.balls.append(self.sim.ball)
        self.qpos.append(self.sim.data.qpos.copy())
        return self.sim.fallen()

    def walk(self, step) -> bool:
        """A walking primitive for its duration; whether the robot fell."""
        action = motion.primitive_action(step.action)
        return any(self.advance(action) for _ in range(round(step.duration / constants.CONTROL_DT)))

    def kick(self, step, approach_seconds: float) -> str | None:
        """The kick primitive (with the foot `step` names, else the one on the ball's side): walk up to the ball, aiming
        at the target, until the kick begins, then kick. 'fell', 'late' (the kick had not begun
        `approach_seconds` after it was asked for) or None (it was done)."""
        action = motion.primitive_action("kick", step.foot)
        asked = self.sim.time
        while not bool(self.state.kicking):
            if self.sim.time - asked >= approach_seconds:
                return "late"
            if self.advance(action):
                return "fell"
        return self.kick_through()

    def kick_through(self) -> str | None:
        """A kick that has begun, run until it ends, the robot standing: 'fell' or None."""
        self.kick_began = len(self.balls)
        while bool(self.state.kicking):
            if self.advance(REST):
                return "fell"
        self.kick_ended = self.sim.time
        return None

    def execution(self, outcome: str, kicked: bool = False, plans=(), reasons=()) -> Execution:
        """The run so far as an `Execution` that ended with `outcome`; `kicked`: it ended with the kick's ball
        followed (`kicked_to_target` if it scored, `time_to_kick` the kick's end)."""
        return Execution(outcome=outcome, kicked_to_target=kicked and outcome == "scored",
                         time_to_kick=self.kick_ended if kicked else math.nan, replans=max(len(plans) - 1, 0),
                         reasons=tuple(reasons), replan_times=tuple(self.replan_times[:max(len(plans) - 1, 0)]),
                         plans=tuple(plans), time=np.array(self.times),
                         base=np.array(self.bases).reshape(-1, 3), ball=np.array(self.balls).reshape(-1, 2),
                         qpos=np.array(self.qpos).reshape(len(self.qpos), self.sim.model.nq))

    def follow_ball(self, radius: float, past_closest: bool = False) -> str:
        """After a kick, the ball followed until its path comes within `radius` of the target ('scored') or it comes
        to rest ('missed'); 'fell' if the robot falls meanwhile.  `past_closest`: a ball that scored is followed on
        to where the physics search leaves a kick's rollout (and reads the robot's pose): past its closest approach
        to the target, at rest, or `motion.ROLL_SECONDS` after the kick.  `closest_ball`: where it passed nearest."""
        distances = np.linalg.norm(np.array(self.balls[self.kick_began:]) - self.target, axis=1)  # since it began
        closest = float(distances.min())
        self.closest_ball = self.balls[self.kick_began + int(np.argmin(distances))]
        while True:
            distance = float(np.linalg.norm(self.balls[-1] - self.target))
            if distance < closest:
                closest, self.closest_ball = distance, self.balls[-1]
            scored = closest <= radius
            if scored and not (past_closest and distance <= closest + motion.CLOSEST_PASSED):
                return "scored"
            resting = np.linalg.norm(self.balls[-1] - self.balls[-2]) / constants.CONTROL_DT < motion.REST_SPEED
            if resting or self.sim.time - self.kick_ended >= motion.ROLL_SECONDS:
                return "scored" if scored else "missed"
            if self.advance(REST):
                return "fell"


REST = np.zeros(4, np.float32)  # the action of no walk and no kick: the robot stands


def execute(scenario: Scenario, plan: Plan | None = None, planner=None, monitor: Monitor = Monitor(),
            scene: mujoco.MjModel | None = None, move_ball: tuple[float, tuple[float, float]] | None = None,
            model: str = "table", push: tuple[float, tuple[float, float]] | None = None) -> Execution:
    """Run `plan` (default: `planner`'s plan of `scenario`) in the C engine's `scene` (default the shipped one),
    re-planning with `planner` as `monitor` says.  `model`: the planner's successor model when no planner is
    given, 'table' (`calibrated_planner()`) or 'physics' (`physics_planner()`, which re-plans from the robot's
    physical state as it is).  `move_ball` = (time s, (x, y)): someone puts the ball elsewhere at that time (the
    world drifting away from the plan); `push` = (time s, (x, y) N s): someone shoves the robot's torso with that
    horizontal impulse at that time (the walk survives 1 N s, `experiments/walk_robustness.py`)."""
    if model not in MODELS:
        raise ValueError(f"model: must be one of {MODELS} (got {model!r})")
    if planner is None:
        planner = physics_planner() if model == "physics" else calibrated_planner()
    # Bad input is refused before anything runs.
    batch = planner.check(scenario)
    if len(batch) != 1:
        raise ValueError(f"scenario: execute runs one scenario (got a batch of {len(batch)})")
    scenario = batch[0]
    check_primitives(planner.effects.names, "planner.effects")  # the motion controller runs what `primitive` knows
    if plan is not None and not isinstance(plan, Plan):
        raise ValueError(f"plan: must be None or a Plan (got {type(plan).__name__})")
    if move_ball is not None:
        _check_move_ball(move_ball, planner.config.field)
    if push is not None:
        _check_push(push)
    plan = planner.plan(scenario) if plan is None else plan
    world = World(scenario, scene, move_ball, monitor.max_seconds, planner.config.field, "the monitor's max_seconds",
                  push)
    radius = planner.config.tolerances.target_radius
    plans, reasons = [plan], []

    def finish(outcome: str, kicked: bool = False) -> Execution:
        return world.execution(outcome, kicked, plans, reasons)

    try:
        return _monitored(world, planner, monitor, scenario, plans, reasons, radius, finish)
    except RunEnded as end:
        reasons.append(end.reason)
        return finish(end.outcome)


MAX_PUSH = 10.0  # N s: `execute`'s largest push (ten times what the walk survives); more is no experiment


def _check_push(push) -> None:
    """`execute`'s `push` = (time s, (x, y) N s): a time >= 0 and an impulse of at most `MAX_PUSH`, else ValueError."""
    try:
        when, (x, y) = push
        when, x, y = float(when), float(x), float(y)
    except (TypeError, ValueError):
        raise ValueError(f"push: must be None or (time s, (x, y) N s) (got {push!r})") from None
    if not (math.isfinite(when) and when >= 0):
        raise ValueError(f"push: the time must be a finite number >= 0 s (got {when!r})")
    if not (math.isfinite(x) and math.isfinite(y) and math.hypot(x, y) <= MAX_PUSH):
        raise ValueError(f"push: the impulse must be finite and at most {MAX_PUSH:g} N s (got ({x:g}, {y:g}))")


def _check_move_ball(move_ball, field) -> None:
    """`execute`'s `move_ball` = (time s, (x, y)): a time >= 0 and a point on the field, else ValueError."""
    try:
        when, point = move_ball
        when = float(when)
    except (TypeError, ValueError):
        raise ValueError(f"move_ball: must be None or (time s, (x, y)) (got {move_ball!r})") from None
    if not (math.isfinite(when) and when >= 0):
        raise ValueError(f"move_ball: the time must be a finite number >= 0 s (got {when!r})")
    field.point("move_ball: the point", point)


def _monitored(world, planner, monitor: Monitor, scenario: Scenario, plans: list, reasons: list, radius: float,
               finish) -> Execution:
    """The plans run and re-planned as the monitor says (`execute`'s loop)."""
    from nao_plan.envs.nao.physics_planner import PhysicsPlanner

    # The table planner's own model, in which the next walk is taken from the world as measured.
    model = None if isinstance(planner, PhysicsPlanner) or not monitor.clearance else Reference(
        planner.effects, planner.schema, planner.config.tolerances, planner.options.turn_towards)
    while True:
        if not plans[-1].found:
            return finish("no_plan")
        reason = None
        steps = plans[-1].steps
        for k, step in enumerate(steps):
            if primitive(step.action).kind != "kick":
                if world.walk(step):
                    return finish("fell")
                reason = _drift(monitor, step, world.sim)
                if reason is None and model is not None and k + 1 < len(steps):
                    reason = _blocked(model, scenario, world.sim, step.action, steps[k + 1].action)
                if reason is not None:
                    break
                continue
            kicked = world.kick(step, monitor.approach_seconds)
            if kicked == "fell":
                return finish("fell")
            if kicked == "late":
                reason = f"the kick had not begun {monitor.approach_seconds:.1f} s after it was asked for"
                break
            outcome = world.follow_ball(radius)
            if outcome == "fell":
                return finish("fell")
            return finish(outcome, kicked=True)
        if reason is None:  # a plan whose kick did not end the run: cannot happen for a plan that ends in a kick
            reason = "the plan ended without a kick"
        reasons.append(reason)
        sim = world.sim
        if np.linalg.norm(sim.ball - world.target) <= radius:  # the robot walked it in
            return finish("scored")
        # No re-plan once the time is out (the world's deadline also stops a primitive on the tick it comes).
        if len(plans) > monitor.max_replans or sim.time >= monitor.max_seconds:
            return finish("gave_up")
        measured = _measured(scenario, sim)
        world.replan_times.append(sim.time)
        try:
            if isinstance(planner, PhysicsPlanner):  # from the world as it is, gait and all
                robots = planner.engine.of_data([sim.data], jax.tree.map(lambda v: np.asarray(v)[None], world.state),
                                                [sim.gyro])
                plans.append(planner.plan_from(measured, robots))
            else:  # the next plan's first step follows what the robot was doing (its table's sequels)
                plans.append(planner.plan(measured, previous=step.action))
        except ValueError as err:  # the world left the planner's domain (the ball off the field, say)
            reasons.append(f"could not re-plan: {err}")
            return finish("no_plan")


@dataclasses.dataclass(frozen=True)
class Replay:
    """A plan run open loop in the C engine: its primitives in order from its start (a kick with the foot the plan
    names), nothing checked."""

    outcome: str  # 'scored', 'missed', 'fell' or 'late' (a kick had not begun within its approach time)
    kicked_to_target: bool
    poses: np.ndarray  # [n, 3] the torso's (x, y, yaw) after each step done (a kick: once the ball was left)
    balls: np.ndarray  # [n, 2] the ball after each step (a kick that scored: where it passed nearest the target)
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3]
    ball: np.ndarray  # [T, 2]


def replay(scenario: Scenario, plan: Plan, scene: mujoco.MjModel | None = None,
           tolerances: Tolerances = EXECUTION_CONFIG.tolerances) -> Replay:
    """Run `plan`'s primitives in order from `scenario`'s start in the C engine's `scene`, open loop (no monitor, no
    re-plan), to compare where each step ends with where the plan predicted it (`tolerances.target_radius`: the
    target's)."""
    world = World(scenario, scene, None)
    poses, balls, outcome = [], [], "missed"
    for step in plan.steps:
        if primitive(step.action).kind != "kick":
            if world.walk(step):
                outcome = "fell"
                break
        else:
            # The robot's pose as the plan has it: where the search left the kick.
            outcome = world.kick(step, motion.APPROACH_SECONDS) or world.follow_ball(tolerances.target_radius,
                                                                              past_closest=True)
            if outcome not in ("scored", "missed"):
                break
        poses.append(world.sim.torso())
        balls.append(world.closest_ball if outcome == "scored" else world.sim.ball)
    return Replay(outcome=outcome, kicked_to_target=outcome == "scored", poses=np.array(poses).reshape(-1, 3),
                  balls=np.array(balls).reshape(-1, 2), time=np.array(world.times),
                  base=np.array(world.bases).reshape(-1, 3), ball=np.array(world.balls).reshape(-1, 2))


def _measured(scenario: Scenario, sim: c_engine.Simulation) -> Scenario:
    """`scenario` with the robot and the ball where they are in `sim` (what a re-plan starts from)."""
    return Scenario(robot=sim.torso(), ball=tuple(float(v) for v in sim.ball), target=scenario.target,
                    obstacles=scenario.obstacles)


def _blocked(model: Reference, scenario: Scenario, sim: c_engine.Simulation, done: str, action: str) -> str | None:
    """Why `action`, the plan's next, taken in `model` from the world as measured after the action `done`, would run
    into the ball or an obstacle, or None."""
    measured = _measured(scenario, sim)
    if model.path_is_clear(measured, model.root(measured, previous=done), model.effects.index(action)):
        return None
    return f"the next {action}, from the robot as measured, would come too near the ball or an obstacle"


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
