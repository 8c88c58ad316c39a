"""An omnidirectional walk engine for the NAO model in pure JAX: commands -> gait phase -> foot
trajectories in the torso frame -> leg inverse kinematics -> joint targets, one call per 20 ms tick.

The walk is a linear inverted pendulum (LIPM) walk written in the torso frame, the way the RoboCup
walks of rUNSWift and B-Human are: the torso carries the centre of mass, and the feet move under it.
During a step the support foot slides backwards under the torso with the pendulum's time profile
(slow over the foot, fast at the ends: x(t) ~ sinh(t / Tc)) while the swing foot moves forward and
lifts; the torso sways towards the support foot with the pendulum's lateral solution (a cosh arc that
is zero at each foot exchange). Turning uses the hip yaw-pitch joints, which only turn the toes inwards,
so when turning left the right foot lands toed in and the left foot ends its stance toed in (and the
mirror for turning right). Gyro feedback on the ankles damps the torso's pitch and roll.

A command (forward m/s, left m/s, turn rad/s) takes effect at the next foot exchange, scaled into the
engine's step limits (a diamond: the three fractions of their limits sum to at most 1) and reached
within `accel_steps` steps, so that every sequence of commands gives continuous foot trajectories.
A zero command stops the walk at the first foot exchange with both feet back in their places, and the robot
stands there, feet down, until a command comes (`standing`), as it does before its first step.
Joint targets change at most by the 6.14 rad/s joint speed limit of the simulated NAO.

Everything is a function of (params, state, command, gyro) with fixed shapes: `jax.vmap` it over
robots (and over params, to tune), and `jax.jit` it where you call it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nao_plan.envs.nao import constants, kinematics

GRAVITY = 9.81
HEADING_ERROR_LIMIT = 0.5  # rad


class WalkParams(NamedTuple):
    """The walk's parameters (a pytree of floats, so that a batch of them can be vmapped)."""

    step_period: float = 0.24  # s, one step (one foot's swing)
    foot_lift: float = 0.04  # m, the swing foot's apex above the floor
    com_height: float = 0.26  # m, the pendulum height that shapes the stance and sway profiles
    leg_height: float = 0.19  # m, the ankle joint below the hip joint (knees bent)
    foot_width: float = 0.13  # m, lateral distance between the ankles (wider than the hips: toed-in feet clear)
    foot_forward: float = 0.0  # m, the ankles ahead of the hip joints (places the CoM over the feet)
    sway: float = 0.012  # m, torso shift towards the support foot at mid-step
    ankle_roll_gain: float = 0.1  # rad of ankle roll per rad/s of torso roll rate (> 0 damps)
    ankle_pitch_gain: float = -0.05  # rad of ankle pitch per rad/s of torso pitch rate (< 0 damps: axis -y)
    hip_roll_gain: float = 0.0  # rad of hip roll per rad/s of torso roll rate
    heading_gain: float = 0.5  # rad/s of turn per rad of heading error (the gyro's yaw rate, integrated)
    max_forward: float = 0.7  # m/s, the forward speed limit (backwards: half)
    max_side: float = 0.2  # m/s
    max_turn: float = 1.5  # rad/s
    accel_steps: float = 2.0  # steps to go from standing to the speed limit


class WalkState(NamedTuple):
    """One robot's walk (scalar leaves unless a shape is given)."""

    phase: jax.Array  # [] progress of the current step in [0, 1)
    left_swings: jax.Array  # [] bool, the left foot swings in the current step
    steps: jax.Array  # [] int32, steps begun since the walk started (the sway ramps in over two)
    step: jax.Array  # [3] (forward m, left m, turn rad) of the current step, fixed at its start
    left_start: jax.Array  # [3] (x, y, yaw) of the left ankle at the step's start, from its nominal place
    right_start: jax.Array  # [3] the same for the right ankle
    targets: jax.Array  # [12] the last leg joint targets, LEFT_LEG then RIGHT_LEG (rate limit)
    heading_error: jax.Array  # [] rad, the turn the commands asked for minus the turn the gyro measured


PARAMS_FILE = Path(__file__).parent / "walk_params.json"  # written by experiments/tune_walk.py
PARAMS_FORMAT = "nao_plan.walk_params/1"


def default_params() -> WalkParams:
    """The shipped parameters (walk_params.json, with their provenance) or the built-in defaults."""
    if PARAMS_FILE.exists():
        return load_params(PARAMS_FILE)
    return WalkParams()


def load_params(path) -> WalkParams:
    data = json.loads(Path(path).read_text())
    if data.get("format") != PARAMS_FORMAT:
        raise ValueError(f"{path}: format {data.get('format')!r}, expected {PARAMS_FORMAT!r}")
    values = data["params"]
    unknown = set(values) - set(WalkParams._fields)
    if unknown:
        raise ValueError(f"walk params: unknown fields {sorted(unknown)}; allowed: {list(WalkParams._fields)}")
    params = WalkParams(**{k: float(v) for k, v in values.items()})
    check(params)
    return params


def _pendulum_phase(params: WalkParams, phase):
    """The step's time from mid-step and its half length, both in units of the pendulum's time constant."""
    time_constant = jnp.sqrt(params.com_height / GRAVITY)
    return (phase - 0.5) * params.step_period / time_constant, 0.5 * params.step_period / time_constant


def _stance_profile(params: WalkParams, phase):
    """0 -> 1 over a step with the pendulum's velocity profile (slowest with the CoM over the foot)."""
    u, half = _pendulum_phase(params, phase)
    return 0.5 + 0.5 * jnp.sinh(u) / jnp.sinh(half)


def _sway_profile(params: WalkParams, phase):
    """0 at the foot exchanges, 1 at mid-step: the pendulum's lateral arc over the support foot."""
    u, half = _pendulum_phase(params, phase)
    return (1 - jnp.cosh(u) / jnp.cosh(half)) / (1 - 1 / jnp.cosh(half))


def _swing_profile(phase):
    return 0.5 - 0.5 * jnp.cos(jnp.pi * phase)


def _limited_step(params: WalkParams, command, previous):
    """The next step (m, m, rad) for a command (m/s, m/s, rad/s): inside the diamond of the limits and
    within one acceleration increment of the previous step."""
    period = params.step_period
    limit = jnp.stack([jnp.where(command[0] >= 0, params.max_forward, 0.5 * params.max_forward),
                       params.max_side, params.max_turn]) * period
    wanted = command * period
    load = jnp.sum(jnp.abs(wanted) / limit)
    wanted = wanted / jnp.maximum(load, 1.0)
    change = limit / params.accel_steps
    return previous + jnp.clip(wanted - previous, -change, change)


def _landing(step, left: bool):
    """Where a foot lands for a step (x, y, yaw from its nominal place): the foot on the side the robot
    moves to steps out and the other one waits, and the hip yaw-pitch only toes a foot inwards."""
    forward, side, turn = step[0], step[1], step[2]
    if left:
        return jnp.stack([0.5 * forward, jnp.maximum(side, 0.0), jnp.minimum(turn, 0.0)])
    return jnp.stack([0.5 * forward, jnp.minimum(side, 0.0), jnp.maximum(turn, 0.0)])


def _feet(params: WalkParams, state: WalkState):
    """The two ankles' (x, y, yaw) offsets and lifts at the state's phase."""
    phase = state.phase
    stance = _stance_profile(params, phase)
    swing = _swing_profile(phase)
    lift = params.foot_lift * (0.5 - 0.5 * jnp.cos(2 * jnp.pi * phase))
    out = []
    for left, start in ((True, state.left_start), (False, state.right_start)):
        land = _landing(state.step, left)
        swinging = state.left_swings if left else ~state.left_swings
        offset = jnp.where(swinging, start + (land - start) * swing, start + (land - state.step - start) * stance)
        out.append((offset, jnp.where(swinging, lift, 0.0)))
    return out


def init_state() -> WalkState:
    """Standing with the feet in their nominal places, the joint targets not yet set (`init` sets them); the first
    step swings the left foot."""
    zero = jnp.zeros(3)
    return WalkState(phase=jnp.zeros(()), left_swings=jnp.array(True), steps=jnp.zeros((), jnp.int32),
                     step=zero, left_start=zero, right_start=zero, targets=jnp.zeros(12),
                     heading_error=jnp.zeros(()))


def init(params: WalkParams) -> WalkState:
    """Standing with the feet in their nominal places; the first step swings the left foot."""
    state = init_state()
    return state._replace(targets=_leg_targets(params, state, jnp.zeros(3)))


def _leg_targets(params: WalkParams, state: WalkState, gyro):
    sway = params.sway * _sway_profile(params, state.phase) * jnp.minimum(1.0, state.steps / 2.0)
    shift = jnp.where(state.left_swings, -sway, sway)  # the torso moves over the support foot
    return leg_joints(params, _feet(params, state), shift, gyro)


def leg_joints(params: WalkParams, feet, shift, gyro):
    """The 12 leg joint angles (LEFT_LEG then RIGHT_LEG) that put the ankles at `feet`, ((x, y, yaw) offset
    [3] from the foot's nominal place, lift) for the left then the right foot, with the torso moved
    `shift` (m) to its left, plus the gyro damping. Shared with the kick."""
    legs = []
    for side, sign, (offset, lift) in (("l", 1.0, feet[0]), ("r", -1.0, feet[1])):
        yaw = offset[2]
        half_width = sign * 0.5 * params.foot_width
        x = offset[0] - jnp.sin(yaw) * half_width + params.foot_forward
        y = offset[1] + jnp.cos(yaw) * half_width - shift
        hip = jnp.array([constants.HIP_OFFSET[0], sign * constants.HIP_OFFSET[1]])
        ankle = jnp.stack([x - hip[0], y - hip[1], -params.leg_height + lift])
        q = kinematics.leg_ik(ankle, yaw, side)
        # Damping of the torso's roll and pitch through the ankles and hips.
        q = q.at[5].add(params.ankle_roll_gain * gyro[0])
        q = q.at[4].add(params.ankle_pitch_gain * gyro[1])
        q = q.at[1].add(params.hip_roll_gain * gyro[0])
        legs.append(q)
    return jnp.concatenate(legs)


def control(params: WalkParams, state: WalkState, command, gyro, dt: float = constants.CONTROL_DT):
    """One control tick: the new state and the 12 leg joint targets (LEFT_LEG then RIGHT_LEG, rad).

    `command` [3] is (forward m/s, left m/s, turn rad/s); `gyro` [3] the torso's angular velocity
    (rad/s, torso frame) from the IMU."""
    command = jnp.asarray(command, jnp.float32)
    gyro = jnp.asarray(gyro, jnp.float32)
    still = jnp.all(command == 0)  # asked to stand (before the heading's correction is added)
    # Open-loop footsteps veer (feet slip a little every step); the gyro's yaw rate keeps the heading
    # that the commands ask for. Clipped, so that a command beyond the limits winds nothing up.
    heading_error = jnp.clip(state.heading_error + (command[2] - gyro[2]) * dt, -HEADING_ERROR_LIMIT,
                             HEADING_ERROR_LIMIT)
    # A robot asked to stand holds no heading: the correction would keep its feet turning, and it would never stop.
    command = command.at[2].add(jnp.where(still, 0.0, params.heading_gain * heading_error))
    phase = state.phase + dt / params.step_period
    exchange = phase >= 1.0
    # At a foot exchange every foot starts from where the last step left it.
    ended = state._replace(phase=jnp.ones(()))
    (left_end, _), (right_end, _) = _feet(params, ended)
    next_step = _limited_step(params, command, state.step)
    stood = state
    state = WalkState(
        phase=jnp.where(exchange, phase - 1.0, phase),
        left_swings=jnp.where(exchange, ~state.left_swings, state.left_swings),
        steps=state.steps + exchange.astype(jnp.int32),
        step=jnp.where(exchange, next_step, state.step),
        left_start=jnp.where(exchange, left_end, state.left_start),
        right_start=jnp.where(exchange, right_end, state.right_start),
        targets=state.targets,
        heading_error=heading_error,
    )
    # Asked to stand, the robot stops stepping at the first foot exchange that begins a zero step from the nominal
    # stance, and stands on both feet until a command comes: stepping in place would lift a foot every step, which
    # rocks a robot that a kick left swaying over (2 of 200 runs fell so after a good kick, 2026-12-24).  It stands
    # in `init`'s state, so a walk from standing is the same whether the robot stood from the start or stopped (the
    # heading it held included: a standing robot holds none, so the gyro's wobble while it stands winds nothing up).
    halt = still & (standing(stood) | (exchange & at_rest(state)))
    state = jax.tree.map(lambda rest, going: jnp.where(halt, rest, going),
                         init_state()._replace(targets=state.targets), state)
    targets = rate_limited(state.targets, _leg_targets(params, state, gyro), dt)
    return state._replace(targets=targets), targets


def standing(state: WalkState):
    """Whether the robot stands on both feet in the nominal stance, not stepping (`init`'s state, or stopped by a zero
    command)."""
    return (state.steps == 0) & (state.phase == 0) & at_rest(state)


def at_rest(state: WalkState, tolerance: float = 5e-3):
    """Whether the current step is zero and began with both feet in their nominal places (to `tolerance`
    m or rad). At the foot exchange that begins such a step, or before the walk's first tick, the robot
    stands on both feet in the stance the kick begins from."""
    return jnp.all(jnp.abs(jnp.concatenate([state.step, state.left_start, state.right_start])) < tolerance)


def rate_limited(previous, wanted, dt: float):
    """Joint targets moved from `previous` towards `wanted` by at most the joint speed limit over `dt`."""
    speed = constants.MAX_JOINT_SPEED * dt
    return previous + jnp.clip(wanted - previous, -speed, speed)


def check(params: WalkParams) -> None:
    """Refuse parameters outside what the engine supports, naming the field."""
    ranges = {"step_period": (0.1, 1.0), "foot_lift": (0.0, 0.1), "com_height": (0.1, 0.5),
              "leg_height": (0.12, constants.THIGH + constants.TIBIA), "foot_width": (0.08, 0.25),
              "accel_steps": (1.0, 20.0)}
    for name, (lo, hi) in ranges.items():
        value = getattr(params, name)
        if not (lo <= value <= hi) or not math.isfinite(value):
            raise ValueError(f"walk params: {name}={value} outside [{lo}, {hi}]")
