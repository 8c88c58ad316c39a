"""A kick for the NAO model in pure JAX: foot keyframes in the torso frame -> leg inverse kinematics ->
joint targets, one call per 20 ms tick, with the walk's gyro damping.

From the walk's standing stance the torso moves over the support foot; the kicking foot lifts and draws
back, swings forward through the ball with its front face at the height of the ball's centre, comes back
to its place and down; then the torso moves back between the feet. Between keyframes every value
follows a smoothstep; the joint speed limit (6.14 rad/s) makes the swing as fast as the servos allow,
which is what sends the ball metres: the foot's targets jump to the end of the swing in `swing_time`.

The kick kicks with the foot that `left` names (an array, so that a batch of robots can kick with
different feet); the ball belongs at `ball_spot` in front of that foot. Like the walk, everything is a
function of (params, state, ..., gyro) with fixed shapes, for `jax.vmap` and `jax.jit` by the caller.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nao_plan.envs.nao import constants, walk


class KickParams(NamedTuple):
    """The kick's parameters (a pytree of floats)."""

    shift: float = 0.065  # m, the torso moves this far over the support foot
    shift_time: float = 0.5  # s, to move it there (and the same to move it back)
    lift: float = 0.05  # m, the kicking ankle's height while it draws back
    draw_back: float = 0.05  # m, how far the kicking ankle draws back behind its place
    draw_time: float = 0.3  # s
    reach: float = 0.12  # m, the kicking ankle ahead of its place at the end of the swing
    strike_height: float = 0.025  # m, the ankle's lift at the end of the swing (the toe meets the ball's centre)
    swing_time: float = 0.1  # s, the swing's keyframe time; the joint speed limit sets its real pace
    recover_time: float = 0.4  # s, the kicking foot back to its place and down
    settle_time: float = 0.3  # s, standing on both feet after the torso has moved back
    ball_gap: float = 0.03  # m, between the kicking foot's front face and the ball at the kick spot


class KickState(NamedTuple):
    time: jax.Array  # [] s since the kick began
    targets: jax.Array  # [12] the last leg joint targets, LEFT_LEG then RIGHT_LEG (rate limit)


PARAMS_FILE = Path(__file__).parent / "kick_params.json"  # written by experiments/tune_kick.py
PARAMS_FORMAT = "nao_plan.kick_params/1"


def default_params() -> KickParams:
    """The shipped parameters (kick_params.json, with their provenance) or the built-in defaults."""
    if PARAMS_FILE.exists():
        return load_params(PARAMS_FILE)
    return KickParams()


def load_params(path) -> KickParams:
    data = json.loads(Path(path).read_text())
    if data.get("format") != PARAMS_FORMAT:
        raise ValueError(f"{path}: format {data.get('format')!r}, expected {PARAMS_FORMAT!r}")
    values = data["params"]
    unknown = set(values) - set(KickParams._fields)
    if unknown:
        raise ValueError(f"kick params: unknown fields {sorted(unknown)}; allowed: {list(KickParams._fields)}")
    params = KickParams(**{k: float(v) for k, v in values.items()})
    check(params)
    return params


def check(params: KickParams) -> None:
    """Refuse parameters outside what the kick supports, naming the field."""
    ranges = {"shift": (0.0, 0.12), "lift": (0.0, 0.12), "draw_back": (0.0, 0.12), "reach": (0.0, 0.2),
              "strike_height": (0.0, 0.1), "ball_gap": (0.0, 0.1)}
    ranges.update({name: (0.02, 3.0) for name in
                   ("shift_time", "draw_time", "swing_time", "recover_time", "settle_time")})
    for name, (lo, hi) in ranges.items():
        value = getattr(params, name)
        if not math.isfinite(value) or not lo <= value <= hi:
            raise ValueError(f"kick params: {name}={value} outside [{lo}, {hi}]")


def _keyframes(params: KickParams):
    """Times [K] (s) and values [K, 3]: the torso's shift as a fraction of `shift`, the kicking ankle's
    forward offset and lift (m)."""
    p = params
    rows = [  # (duration of the segment that ends here, shift fraction, forward, lift)
        (0.0, 0.0, 0.0, 0.0),
        (p.shift_time, 1.0, 0.0, 0.0),  # on the support foot
        (p.draw_time, 1.0, -p.draw_back, p.lift),  # drawn back
        (p.swing_time, 1.0, p.reach, p.strike_height),  # through the ball
        (p.recover_time, 1.0, 0.0, 0.0),  # back in place, on the floor
        (p.shift_time, 0.0, 0.0, 0.0),  # between the feet again
        (p.settle_time, 0.0, 0.0, 0.0),
    ]
    times = jnp.cumsum(jnp.array([r[0] for r in rows]))
    return times, jnp.array([r[1:] for r in rows])


def duration(params: KickParams) -> float:
    """The kick's length (s), from its start to standing still on both feet."""
    return 2 * params.shift_time + params.draw_time + params.swing_time + params.recover_time + params.settle_time


def ball_spot(walk_params: walk.WalkParams, params: KickParams, left) -> jax.Array:
    """Where the ball's centre belongs (x, y) [2] in the torso frame of the standing robot for a kick with
    the left foot (`left` true) or the right one."""
    x = (constants.HIP_OFFSET[0] + walk_params.foot_forward + constants.FOOT_FRONT + params.ball_gap
         + constants.BALL_RADIUS)
    y = jnp.where(left, 0.5, -0.5) * walk_params.foot_width
    return jnp.stack([jnp.asarray(x, jnp.float32), y])


def init(walk_params: walk.WalkParams, targets=None) -> KickState:
    """A kick that begins now, from the walk's standing stance; `targets` [12]: the legs' last joint
    targets (from the walk, when the kick follows it)."""
    if targets is None:
        targets = walk.init(walk_params).targets
    return KickState(time=jnp.zeros(()), targets=jnp.asarray(targets, jnp.float32))


def control(params: KickParams, walk_params: walk.WalkParams, state: KickState, left, gyro,
            dt: float = constants.CONTROL_DT):
    """One control tick of a kick with the left foot (`left` true) or the right one: the new state and the
    12 leg joint targets. After `duration(params)` the robot stands still on both feet."""
    time = state.time + dt
    times, values = _keyframes(params)
    segment = jnp.clip(jnp.searchsorted(times, time, side="right") - 1, 0, len(times) - 2)
    u = jnp.clip((time - times[segment]) / (times[segment + 1] - times[segment]), 0.0, 1.0)
    value = values[segment] + (values[segment + 1] - values[segment]) * (u * u * (3 - 2 * u))
    shift_fraction, forward, lift = value[0], value[1], value[2]
    kicking = (jnp.stack([forward, 0.0, 0.0]), lift)
    standing = (jnp.zeros(3), jnp.zeros(()))
    feet = jax.tree.map(lambda k, s: jnp.where(left, k, s), (kicking, standing), (standing, kicking))
    shift = jnp.where(left, -1.0, 1.0) * params.shift * shift_fraction  # over the other foot
    wanted = walk.leg_joints(walk_params, feet, shift, gyro)
    targets = walk.rate_limited(state.targets, wanted, dt)
    return KickState(time=time, targets=targets), targets
