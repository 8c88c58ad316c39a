"""What orders a beam: an estimate of the actions a node still needs, for where a scenario's capacity must choose
among its successors (`SearchOptions.beam`).

Unlike the bound it need not be admissible, only a good guess: the robot walks to the kick point behind the ball
(turning first to face it, then, there, onto the kick line) at the effect table's typical speeds, and kicks.  A
bound that only measures the distance and the heading error rates walking past the ball on a parallel line as well
as walking up to it; this estimate does not.  Pruning still goes by the bound, and a dropped node still counts by
its bound (`SearchResult.exact`), so a beam guided by the estimate is reported as truncated where it was.
"""

from __future__ import annotations

import numpy as np

import jax.numpy as jnp

from nao_plan import geometry
from nao_plan.effects import EffectModel
from nao_plan.layered.types import SearchOptions

_FACE_RANGE = 0.5  # m: farther from the kick point than this the robot first faces it; nearer, only its heading counts


def pace(effects: EffectModel) -> np.ndarray:
    """[3] the estimate's constants of an effect table: the fastest walking primitive's speed (m/s), the fastest
    turn (rad/s), and the median duration of an action (s)."""
    walking = np.array([k != "kick" for k in effects.kinds])
    duration = effects.duration[walking]
    speed = np.hypot(effects.mean[walking, 0], effects.mean[walking, 1]) / duration
    turn = np.abs(effects.mean[walking, 2]) / duration
    return np.array([max(speed.max(), 1e-3), max(turn.max(), 1e-3), np.median(effects.duration)], np.float32)


def _angle(c, s, ux, uy):
    """|the angle from the unit vector (c, s) to (ux, uy)|."""
    return jnp.abs(geometry.atan2_fast(c * uy - s * ux, c * ux + s * uy))


def actions_estimate(pace, options: SearchOptions, x, y, c, s, bx, by, ux, uy, tg):
    """An estimate (float32 scalar) of the actions from a node to a goal, kick included (see the module)."""
    tol = options.tolerances
    kx, ky = bx - tol.kick_centre * ux, by - tol.kick_centre * uy
    dx, dy = kx - x, ky - y
    distance = geometry.norm(dx, dy)
    inv = 1.0 / jnp.maximum(distance, 1e-6)
    face = _angle(c, s, dx * inv, dy * inv) + _angle(dx * inv, dy * inv, ux, uy)
    far = jnp.minimum(distance / _FACE_RANGE, 1.0)
    turn = far * face + (1 - far) * _angle(c, s, ux, uy)
    seconds = distance / pace[0] + turn / pace[1]
    return jnp.where(tg, 0.0, seconds / pace[2] + 1)
