"""The reactive behaviour RoboCup 3D teams use instead of a planner, on this project's walk and kick: turn to the
ball, walk to a point behind it on the line from the ball to the target (around the ball when it is in the way),
face the target, kick.

Every 20 ms tick `action` maps what the robot sees (its pose, the ball, the target) to the motion controller's
action (`motion.control`): a walk command towards the approach point `ReactiveParams.behind` behind the ball, the
heading towards that point while far from it and along the ball-to-target line near it; once the ball lies in the
kick zone and the heading is within `kick_heading` of the line, the kick primitive, whose own approach walks the last
centimetres and aims (`motion.approach_command`).  A robot on the wrong side of the ball walks around it at
`clearance`, a waypoint `orbit_step` further round at a time (the path teams' behaviours take so as not to push the
ball).  Its speeds are the planner's primitives' (`nao_plan.effects.PRIMITIVES`), so that the two differ in what they
decide, not in how fast the walk goes.  `run` executes it in MuJoCo's C engine as `execute` runs a plan.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from nao_plan.checks import finite_number
from nao_plan.effects import PRIMITIVES
from nao_plan.envs.nao import motion
from nao_plan.envs.nao.execute import EXECUTION_CONFIG, Execution, Monitor, RunEnded, World
from nao_plan.scenario import Scenario, validate


@dataclasses.dataclass(frozen=True)
class ReactiveParams:
    """The behaviour's gains and thresholds (m, rad, s)."""

    # The first four were tuned for the shortest mean time to kick, every run scoring, over 30 random scenarios of
    # `nao-plan baseline`'s distribution with seed 101 (not the comparison's), among nine variants: from (0.30, 0.40,
    # 0.6, 0.8) 11.16 s, to these 10.37 s.
    behind: float = 0.25  # m: the approach point behind the ball (inside `EXECUTION_CONFIG`'s kick zone)
    clearance: float = 0.30  # m: the radius at which the robot walks around the ball
    behind_cone: float = 0.6  # rad: from within this angle of the line behind the ball, walk straight to the point
    orbit_step: float = 1.0  # rad: how far round the ball the next waypoint lies
    face_goal_beyond: float = 0.5  # m: farther than this from the waypoint, face it; nearer, face the target line
    forward: float = PRIMITIVES["straight"].forward  # m/s: the fastest walk forward (the planner's straight walk)
    side: float = PRIMITIVES["side_left"].lateral  # m/s: sideways (its side steps)
    turn: float = PRIMITIVES["turn_left"].turn  # rad/s: turning (its turn in place)
    position_gain: float = 1.5  # 1/s: the walk's speed per metre from the waypoint
    heading_gain: float = 2.0  # 1/s: the turn's rate per radian from the wanted heading
    kick_near: float = EXECUTION_CONFIG.tolerances.kick_near  # m: the kick zone, as the planner's kick has it
    kick_far: float = EXECUTION_CONFIG.tolerances.kick_far
    kick_half_width: float = EXECUTION_CONFIG.tolerances.kick_half_width
    kick_heading: float = EXECUTION_CONFIG.tolerances.heading  # rad: the line's largest angle from the heading
    hold_distance: float = 0.6  # m: a kick asked for is taken back if the ball gets farther than this

    def __post_init__(self):
        for f in dataclasses.fields(self):
            finite_number(f"params.{f.name}", getattr(self, f.name))
        if not self.kick_near < self.behind < self.kick_far:
            raise ValueError(f"params.behind: must lie in the kick zone ({self.kick_near}, {self.kick_far}) m "
                             f"(got {self.behind})")
        if not self.behind_cone < math.pi:
            raise ValueError(f"params.behind_cone: must be < pi rad (got {self.behind_cone})")


def _wrap(angle):
    return jnp.mod(angle + jnp.pi, 2 * jnp.pi) - jnp.pi


def waypoint(params: ReactiveParams, ball, target, robot_xy):
    """Where the robot walks next (x, y) on the field: the approach point behind the ball, or, from outside the cone
    behind it, a point on the circle of radius `clearance` about the ball `orbit_step` further round towards it."""
    line = target - ball
    line = line / jnp.maximum(jnp.linalg.norm(line), 1e-9)
    offset = robot_xy - ball
    # The robot's angle about the ball, from the point behind it (0) to the point ahead of it (+-pi).
    phi = jnp.arctan2(line[1] * offset[0] - line[0] * offset[1], -(line[0] * offset[0] + line[1] * offset[1]))
    round_to = phi - jnp.sign(phi) * params.orbit_step
    c, s = jnp.cos(round_to), jnp.sin(round_to)
    orbit = ball + params.clearance * jnp.stack([-(c * line[0] - s * line[1]), -(s * line[0] + c * line[1])])
    behind = ball - params.behind * line
    return jnp.where(jnp.abs(phi) <= params.behind_cone, behind, orbit), line


def action(params: ReactiveParams, torso, ball, target, kick_under_way):
    """The motion controller's action [4] for one tick: `torso` (x, y, yaw), `ball` and `target` (x, y) on the
    field; `kick_under_way`: the controller is approaching or kicking (`MotionState.approaching | kicking`)."""
    torso, ball, target = (jnp.asarray(v, jnp.float32) for v in (torso, ball, target))
    goal, line = waypoint(params, ball, target, torso[:2])
    c, s = jnp.cos(torso[2]), jnp.sin(torso[2])
    to_goal = goal - torso[:2]
    local = jnp.stack([c * to_goal[0] + s * to_goal[1], -s * to_goal[0] + c * to_goal[1]])
    far = jnp.linalg.norm(local) > params.face_goal_beyond
    line_error = _wrap(jnp.arctan2(line[1], line[0]) - torso[2])
    heading_error = jnp.where(far, jnp.arctan2(local[1], local[0]), line_error)
    turn = jnp.clip(params.heading_gain * heading_error, -params.turn, params.turn)
    velocity = params.position_gain * local
    # Far from the waypoint the robot walks where it faces, no faster than the heading allows (turning first where
    # it faces away); near it, it may step back too (the walk's backward limit is half its forward one).
    facing = jnp.maximum(jnp.cos(heading_error), 0.0)
    forward = jnp.clip(velocity[0], jnp.where(far, 0.0, -0.5 * params.forward), params.forward * facing)
    side = jnp.clip(velocity[1], -params.side, params.side)
    ball_seen = motion.ball_in_robot_frame(torso, ball)
    in_zone = ((ball_seen[0] >= params.kick_near) & (ball_seen[0] <= params.kick_far)
               & (jnp.abs(ball_seen[1]) <= params.kick_half_width) & (jnp.abs(line_error) <= params.kick_heading))
    # A kick asked for stays asked for while the ball is near: its approach takes it from the zone to the spot.
    kick = in_zone | (kick_under_way & (jnp.linalg.norm(ball_seen) <= params.hold_distance))
    walk_command = jnp.stack([forward, side, turn, 0.0])
    return jnp.where(kick, jnp.array([0.0, 0.0, 0.0, motion.KICK_BALL_SIDE], jnp.float32), walk_command)


@functools.lru_cache(maxsize=8)
def _compiled(params: ReactiveParams):
    return jax.jit(functools.partial(action, params))


def run(scenario: Scenario, params: ReactiveParams = ReactiveParams(), scene: mujoco.MjModel | None = None,
        max_seconds: float = Monitor.max_seconds,
        target_radius: float = EXECUTION_CONFIG.tolerances.target_radius) -> Execution:
    """The behaviour run in the C engine's `scene` from `scenario` (the robot standing), every tick recorded, until
    its kick's ball scores (its path within `target_radius` of the target) or comes to rest ('missed'), the robot
    falls ('fell'), `max_seconds` of physics pass ('gave_up'), the robot leaves the field or the physics becomes
    unstable; a ball the robot walks into the target scores without a kick.  The outcomes (`execute.OUTCOMES`) and
    `time_to_kick` are `execute`'s; `reasons` says why a run ended early.  Deterministic: the same scenario runs the
    same."""
    if not isinstance(params, ReactiveParams):
        raise ValueError(f"params: must be a ReactiveParams (got {type(params).__name__})")
    finite_number("max_seconds", max_seconds)
    finite_number("target_radius", target_radius)
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario (got {type(scenario).__name__})")
    tolerances = EXECUTION_CONFIG.tolerances
    validate(scenario.batch(), EXECUTION_CONFIG.field, tolerances.target_radius, tolerances.robot_radius)
    world = World(scenario, scene, None, max_seconds, EXECUTION_CONFIG.field, "its max_seconds")
    act = _compiled(params)
    target = np.asarray(scenario.target, np.float32)
    try:
        while not bool(world.state.kicking):
            if np.linalg.norm(world.sim.ball - target) <= target_radius:  # walked into the target
                return world.execution("scored")
            kick_under_way = bool(world.state.approaching | world.state.kicking)
            if world.advance(np.asarray(act(world.sim.torso(), world.sim.ball, target, kick_under_way))):
                return world.execution("fell")
        if world.kick_through() == "fell":
            return world.execution("fell")
        outcome = world.follow_ball(target_radius)
        return world.execution(outcome, kicked=outcome != "fell")
    except RunEnded as end:
        return world.execution(end.outcome, reasons=(end.reason,))
