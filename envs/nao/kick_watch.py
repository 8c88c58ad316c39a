"""How a run of the kick primitive as a plan's step is watched, tick by tick: its phases (walking up to the ball,
kicking, the ball rolling), when the kick ended, the ball's closest approach to the target, and when the step is
over.  Written once with numpy or jax.numpy alike (`xp`, as `base`), for the host's tick loop over a batch of
robots (`physics_search.roll_kicks`) and for the scans that run plans on an accelerator (`batch_replay`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from nao_plan.envs.nao import constants, motion

APPROACHING, KICKING, ROLLING = 0, 1, 2  # `KickWatch.phase`
APPROACH_TICKS = round(motion.APPROACH_SECONDS / constants.CONTROL_DT)  # the kick must have begun within these
ROLL_TICKS = round(motion.ROLL_SECONDS / constants.CONTROL_DT)  # the ball is followed at most these after the kick
# m: a rolling ball whose line passes this much farther from the target than its radius misses it (the ball rolls
# straight; the margin covers what bends its path), so it need not be followed to rest when misses are of no use.
MISS_MARGIN = 0.25
# m/s: a walk during which the ball gains more speed than this within a tick pushed it (a free ball only slows down).
# It gives no successor in the physics-built search: in the domain only a kick moves the ball (the schema's walks
# leave it where it lies), and where a pushed ball goes hangs on millimetres of contact, so a plan built on a push
# does not come out the same when it runs again.
PUSH_SPEED = 0.05


class KickWatch(NamedTuple):
    """What is watched of R kicks ([R] arrays, [R, 2] for `nearest`)."""

    phase: np.ndarray  # int: APPROACHING, KICKING or ROLLING
    elapsed: np.ndarray  # int: ticks since the kick was asked for
    ended: np.ndarray  # int: the tick (of `elapsed`) at which the kick ended; 0 before
    closest: np.ndarray  # m: the ball's closest approach to the target since the kick began (inf before)
    nearest: np.ndarray  # [R, 2] where the ball was then
    speed: np.ndarray  # m/s: the ball's speed over the last tick


class Verdict(NamedTuple):
    """What a tick showed of R kicks ([R] bool)."""

    settled: np.ndarray  # the step is over: the ball rests, was followed long enough, or has passed the target
    late: np.ndarray  # the kick had not begun within APPROACH_TICKS
    pushing: np.ndarray  # the approach pushed the ball (PUSH_SPEED)


def start(ball_speed, xp=np) -> KickWatch:
    """The watch of kicks just asked for, their balls moving at `ball_speed` [R] (m/s)."""
    zeros = xp.zeros(ball_speed.shape, xp.int32)
    return KickWatch(phase=zeros, elapsed=zeros, ended=zeros, closest=xp.full(ball_speed.shape, xp.inf),
                     nearest=xp.zeros(ball_speed.shape + (2,)), speed=ball_speed)


def watch(w: KickWatch, previous, ball, kicking, target, radius: float, follow_misses: bool,
          xp=np) -> tuple[KickWatch, Verdict]:
    """The watch after a tick that moved the balls from `previous` to `ball` ([R, 2]), the motion controllers
    `kicking` after it ([R] bool), for the targets `target` ([R, 2]) of radius `radius`.  Once a ball has come
    within the radius it is followed until it has passed its closest approach; unless `follow_misses`, a ball whose
    line passes wide of the target, or that rolls away from it, is not followed to rest either (its kick cannot be
    a goal)."""
    dt = constants.CONTROL_DT
    elapsed = w.elapsed + 1
    distance = xp.linalg.norm(ball - target, axis=-1)
    better = (w.phase >= KICKING) & (distance < w.closest)
    closest = xp.where(better, distance, w.closest)
    nearest = xp.where(better[..., None], ball, w.nearest)
    began = (w.phase == APPROACHING) & kicking
    kick_ended = (w.phase == KICKING) & ~kicking
    ended = xp.where(kick_ended, elapsed, w.ended)
    phase = xp.where(began, KICKING, xp.where(kick_ended, ROLLING, w.phase))
    speed = xp.linalg.norm(ball - previous, axis=-1) / dt
    pushing = (phase == APPROACHING) & (speed - w.speed > PUSH_SPEED)
    passed = distance > closest + motion.CLOSEST_PASSED
    rolling = phase == ROLLING
    settled = rolling & ((speed < motion.REST_SPEED) | (elapsed - ended >= ROLL_TICKS)
                         | (passed & ((closest <= radius) | (not follow_misses))))
    if not follow_misses:  # a ball rolling on a line that misses the target is not followed further
        heading = (ball - previous) / xp.maximum(speed[..., None] * dt, 1e-9)
        to_target = target - ball
        aside = xp.abs(heading[..., 0] * to_target[..., 1] - heading[..., 1] * to_target[..., 0])
        away = (heading * to_target).sum(-1) < 0
        settled = settled | (rolling & (closest > radius) & ((aside > radius + MISS_MARGIN) | away))
    late = (phase == APPROACHING) & (elapsed >= APPROACH_TICKS)
    return (KickWatch(phase=phase, elapsed=elapsed, ended=ended, closest=closest, nearest=nearest, speed=speed),
            Verdict(settled=settled, late=late, pushing=pushing))
