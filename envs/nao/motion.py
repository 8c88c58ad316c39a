"""The robot's motion controller: an action [4] per 20 ms tick -> the walk or the kick -> leg joint targets.

An action is (forward m/s, left m/s, turn rad/s, kick). While the kick component is <= 0.5 the walk engine follows
the twist. A kick (component > 0.5) is the planner's kick primitive: the robot first walks until the ball lies at
the kick spot of the kicking foot, turning meanwhile about the ball until its heading points where the kick is to
send the ball (the `aim`, as RoboCup teams' kick approaches do); the foot is chosen when the kick is first asked
for: the foot the component names (`KICK_LEFT`, `KICK_RIGHT`), else the foot on the ball's side (`KICK_BALL_SIDE`);
the kick begins at a foot exchange where both feet stand in their nominal places with the ball within
`SPOT_TOLERANCE` of the spot and the aim within `AIM_TOLERANCE` of the heading, and ends standing, when the walk
takes over again. A kick still asked for after it ended begins the next one; a kick asked for while kicking changes
nothing, and taking the ask back during a kick does not stop it (a kick cut short would leave the robot on one
foot).

The ball comes in the torso's yaw frame (x ahead, y left, m), as a robot's vision would give it, and the aim as
the direction (rad, in that frame; 0: straight ahead) from the ball to the point the kick is for, as its
localisation would give it (`aim`; a caller with no such point passes `NO_AIM`: the approach does not turn, and the
ball leaves `KICK_DEFLECTION` off the heading).
Like the walk and the kick, this is a pure function with fixed shapes, for `jax.vmap` and `jax.jit` by the caller.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.effects import primitive
from nao_plan.envs.nao import kick, walk

SPOT_TOLERANCE = 0.02  # m, the ball's largest distance from the kick spot at which a kick begins (tuned for 2 cm)
APPROACH_LIMITS = (0.3, 0.15, 0.15)  # m/s: forward, backward, sideways, while approaching the spot
APPROACH_TURN = 0.6  # rad/s, the approach's fastest turn towards the aim
AIM_TOLERANCE = 0.04  # rad, the aim's largest angle from the heading at which a kick begins
# The approach stops (a zero command, and the walk comes to rest) with the ball nearer the spot than this and the aim
# nearer the heading than `APPROACH_AIM_DEADBAND`.  Three quarters of the kick's own tolerances: the torso's sway
# while stepping moves the ball seen in its frame by 1-2 cm and the heading by 0.02 rad, so deadbands of 0.01 m and
# 0.02 rad (before 2026-12-24) kept the robot stepping in place beside a ball it could kick.  The planner's kick
# approaches took 2.1 s on average then, 1.4 s now with the walk's stop on a zero command (30 random runs of
# `nao-plan baseline`'s seed 3, every kick scoring before and after; the reactive behaviour's 1.4 s and 1.3 s).
APPROACH_DEADBAND = 0.75 * SPOT_TOLERANCE  # m
APPROACH_AIM_DEADBAND = 0.75 * AIM_TOLERANCE  # rad
APPROACH_STEPS = 2.0  # steps over which the approach means to close the distance to the spot and the aim
# rad: a kick with the left foot sends the ball this much right of the heading it began with (the right foot: left),
# so the approach turns the heading this much past the aim.  Measured in the C engine, 40 aimed kicks from across
# the kick zone, aims within 0.3 rad of the heading, the ball's direction over its first metre: -0.056 +- 0.031 rad
# (left), +0.058 +- 0.032 (right).  With the kick tuned after walks (2026-12-25) the calibrated kicks still leave within
# -0.01 and +0.01 rad of the line to the target after every predecessor (`experiments/results/calibrate_effects/`).
KICK_DEFLECTION = 0.056
NO_AIM = float("nan")  # `control`'s aim where the kick is for no particular point
# How the kick primitive is run as a plan's step (the calibration, the execution and the physics-built search):
APPROACH_SECONDS = 4.0  # s within which the kick must have begun (walked up to the ball), else it failed
REST_SPEED = 0.01  # m/s: the kicked ball is at rest below this speed
ROLL_SECONDS = 15.0  # s: the longest the ball is followed after a kick (an 8 m kick rolls about 7 s)
CLOSEST_PASSED = 0.01  # m: a kicked ball has passed its closest approach to the target once this much farther
# The kick component of an action: which foot kicks.  The ball's side flips with millimetres for a ball on the
# torso's axis, and the two feet turn the robot about 0.3 rad apart, so a plan that is to be run again as it was
# rolled out (the physics search's) names the foot its rollout used.
KICK_BALL_SIDE, KICK_LEFT, KICK_RIGHT = 1.0, 2.0, 3.0
FEET = {"left": KICK_LEFT, "right": KICK_RIGHT}


class MotionState(NamedTuple):
    walk: walk.WalkState
    kick: kick.KickState
    kicking: jax.Array  # [] bool, a kick is under way
    approaching: jax.Array  # [] bool, a kick was asked for and has not begun
    kick_left: jax.Array  # [] bool, the kick (asked for, or under way) is with the left foot


def primitive_action(name: str, foot: str | None = None) -> np.ndarray:
    """The action [4] that runs the planner's primitive `name` (`nao_plan.effects.primitive`); a kick with `foot`
    ('left' or 'right'), or with the foot on the ball's side (None)."""
    spec = primitive(name)  # raises on a name it does not know
    if foot is not None and (spec.kind != "kick" or foot not in FEET):
        raise ValueError(f"foot: must be None, or one of {tuple(FEET)} for a kick (got {foot!r} for {name!r})")
    kick_component = (KICK_BALL_SIDE if foot is None else FEET[foot]) if spec.kind == "kick" else 0.0
    return np.array([spec.forward, spec.lateral, spec.turn, kick_component], np.float32)


def init(walk_params: walk.WalkParams) -> MotionState:
    walk_state = walk.init(walk_params)
    return MotionState(walk=walk_state, kick=kick.init(walk_params, walk_state.targets), kicking=jnp.array(False),
                       approaching=jnp.array(False), kick_left=jnp.array(True))


def aim(torso_xy_yaw, ball_xy, target_xy):
    """`control`'s aim: the direction from the ball to the target on the field, from the torso's heading (rad, in
    [-pi, pi)); [..., 3], [..., 2], [..., 2] -> [...]."""
    bearing = jnp.arctan2(target_xy[..., 1] - ball_xy[..., 1], target_xy[..., 0] - ball_xy[..., 0])
    return jnp.mod(bearing - torso_xy_yaw[..., 2] + jnp.pi, 2 * jnp.pi) - jnp.pi


def aiming_error(aim_angle, left):
    """The heading's angle (rad) from where a kick with the left (or right) foot sends the ball along `aim_angle`
    (0 for `NO_AIM`)."""
    return jnp.where(jnp.isnan(aim_angle), 0.0, aim_angle + jnp.where(left, KICK_DEFLECTION, -KICK_DEFLECTION))


def approach_command(walk_params: walk.WalkParams, kick_params: kick.KickParams, ball, aim_angle, left):
    """The walk command [3] that brings `ball` (robot frame) to the kick spot of the left (or right) foot and turns
    the heading towards `aim_angle` (rad, robot frame, the foot's `KICK_DEFLECTION` added)."""
    horizon = APPROACH_STEPS * walk_params.step_period
    aim_angle = aiming_error(aim_angle, left)
    turn = jnp.where(jnp.abs(aim_angle) < APPROACH_AIM_DEADBAND, 0.0,
                     jnp.clip(aim_angle / horizon, -APPROACH_TURN, APPROACH_TURN))
    error = ball - kick.ball_spot(walk_params, kick_params, left)
    # Turning by w about the robot's centre moves the ball by w * (ball_y, -ball_x) in its frame: walking that
    # way too circles the ball, so that the turn does not undo the approach.
    speed = error / horizon + turn * jnp.stack([ball[1], -ball[0]])
    forward, backward, side = APPROACH_LIMITS
    command = jnp.stack([jnp.clip(speed[0], -backward, forward), jnp.clip(speed[1], -side, side), turn])
    on_spot = jnp.linalg.norm(error) < APPROACH_DEADBAND
    return jnp.where(on_spot & (turn == 0), 0.0, command)


def control(walk_params: walk.WalkParams, kick_params: kick.KickParams, state: MotionState, action, ball, aim_angle,
            gyro):
    """One control tick: the new state and the 12 leg joint targets. `ball` [2]: in the robot frame; `aim_angle`
    []: where a kick is to send the ball (rad, robot frame, `aim`; `NO_AIM`: anywhere)."""
    action = jnp.asarray(action, jnp.float32)
    ball = jnp.asarray(ball, jnp.float32)
    aim_angle = jnp.asarray(aim_angle, jnp.float32)
    kick_asked = action[3] > 0.5
    starting = kick_asked & ~state.approaching & ~state.kicking
    named = action[3] > 0.5 * (KICK_BALL_SIDE + KICK_LEFT)
    foot_left = jnp.where(named, action[3] < 0.5 * (KICK_LEFT + KICK_RIGHT), ball[1] >= 0)
    kick_left = jnp.where(starting, foot_left, state.kick_left)
    approaching = kick_asked & ~state.kicking
    command = jnp.where(approaching, approach_command(walk_params, kick_params, ball, aim_angle, kick_left),
                        action[:3])
    walk_state, walk_targets = walk.control(walk_params, state.walk, jnp.where(state.kicking, 0.0, command), gyro)
    exchange = walk_state.steps != state.walk.steps
    standing = walk.standing(state.walk)  # not stepping: before the walk's first tick, or stopped
    on_spot = jnp.linalg.norm(ball - kick.ball_spot(walk_params, kick_params, kick_left)) <= SPOT_TOLERANCE
    aimed = jnp.abs(aiming_error(aim_angle, kick_left)) <= AIM_TOLERANCE
    begins = approaching & walk.at_rest(walk_state) & (exchange | standing) & on_spot & aimed
    kick_state = jax.tree.map(lambda new, old: jnp.where(begins, new, old),
                              kick.init(walk_params, state.walk.targets), state.kick)
    kick_state, kick_targets = kick.control(kick_params, walk_params, kick_state, kick_left, gyro)
    kicking = state.kicking | begins
    targets = jnp.where(kicking, kick_targets, walk_targets)
    # While kicking the walk waits in its initial state, and starts from the stance the kick ends in.
    ended = kicking & (kick_state.time >= kick.duration(kick_params))
    fresh = walk.init(walk_params)._replace(targets=targets)
    walk_state = jax.tree.map(lambda new, old: jnp.where(kicking, new, old), fresh, walk_state)
    state = MotionState(walk=walk_state, kick=kick_state, kicking=kicking & ~ended,
                        approaching=approaching & ~begins, kick_left=kick_left)
    return state, targets


def kick_progress(kick_params: kick.KickParams, state: MotionState):
    """0 when no kick is under way, else the fraction of the kick done."""
    return jnp.where(state.kicking, state.kick.time / kick.duration(kick_params), 0.0)


def ball_in_robot_frame(torso_xy_yaw, ball_xy):
    """The ball [2] in the torso's yaw frame, from the torso's (x, y, yaw) and the ball on the field."""
    x, y, yaw = torso_xy_yaw[0], torso_xy_yaw[1], torso_xy_yaw[2]
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    dx, dy = ball_xy[0] - x, ball_xy[1] - y
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy])

