"""The paper's three propositions as geometric predicates (its Sec. IV.A).

- ``HaBall``: the ball lies in the robot's kick zone, a box in the robot frame:
  ``kick_near <= x <= kick_far`` ahead of the robot's centre and ``|y| <= kick_half_width``.
- ``BallDir``: the robot's heading is within ``heading`` of the direction from
  the ball to the target.  Once the ball is in the target there is nothing left
  to align and ``BallDir`` holds (this keeps Table I's kick effect, BallDir,
  true of a kick that scores).
- ``BallTarg``: the ball lies within ``target_radius`` of the target.

The kick moves the ball along the robot's heading (plus the primitive's
direction offset) by the primitive's travel distance; a ball whose path passes
within ``target_radius`` of the target stops there (the target catches it,
as a goal does).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from nao_plan import geometry
from nao_plan.checks import finite_number


NAMES = ("HaBall", "BallDir", "BallTarg")  # index order of the proposition axis
HA_BALL, BALL_DIR, BALL_TARG = (NAMES.index(name) for name in ("HaBall", "BallDir", "BallTarg"))


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Tolerances of the predicates, in metres and radians."""

    kick_near: float = 0.10  # m; the ball's centre ahead of the robot's centre, nearest ...
    kick_far: float = 0.40  # m; ... and farthest
    kick_half_width: float = 0.15  # m; either side of the heading
    heading: float = 0.30  # rad; BallDir
    target_radius: float = 1.00  # m; BallTarg: half the 2.1 m goal of 2011, so "into a goal-sized target"
    robot_radius: float = 0.15  # m; clearance of the robot's centre from an obstacle's disc
    ball_radius: float = 0.042  # m; clearance of the kicked ball's path from an obstacle's disc
    # m; the ball's least distance from the robot's centre along a walk of a model whose walks leave the ball where
    # it lies (the table model): the feet push a nearer ball.  A walk that starts nearer may not come nearer.  0: off.
    ball_clearance: float = 0.0
    # The least probability, under the kick's direction spread, that the kicked ball's path enters the target's
    # radius, for a kick to reach BallTarg (its mean path must enter it too).  A table without spread: the mean
    # path alone decides.
    goal_probability: float = 0.5

    def __post_init__(self):
        for f in dataclasses.fields(self):
            finite_number(f"tolerances.{f.name}", getattr(self, f.name), allow_minimum=True)
        if not self.kick_near < self.kick_far:
            raise ValueError(f"tolerances.kick_far: must be > kick_near={self.kick_near} (got {self.kick_far})")
        if not 0 < self.heading < math.pi:
            raise ValueError(f"tolerances.heading: must be in (0, pi) rad (got {self.heading})")
        for name in ("kick_half_width", "target_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"tolerances.{name}: must be > 0 (got {getattr(self, name)})")
        if not self.goal_probability < 1:
            raise ValueError(f"tolerances.goal_probability: must be in [0, 1) (got {self.goal_probability})")

    @property
    def kick_centre(self) -> float:
        """Distance behind the ball of the centre of the disc that holds every kick pose."""
        return (self.kick_near + self.kick_far) / 2

    @property
    def kick_disc(self) -> float:
        """Radius of that disc: robot positions from which the ball is in the kick zone, heading aligned.

        A kick pose is ball - R(phi) (u, v) with u, v in the zone and |phi - direction| <= heading; its
        distance from ball - kick_centre * e(direction) is at most |(u - kick_centre, v)| plus the chord
        2 kick_centre sin(heading / 2) that the rotation adds.
        """
        half_depth = (self.kick_far - self.kick_near) / 2
        return math.hypot(half_depth, self.kick_half_width) + 2 * self.kick_centre * math.sin(self.heading / 2)


def evaluate(x, y, c, s, bx, by, tx, ty, tol: Tolerances, to_target=None):
    """HaBall, BallDir, BallTarg of one state, from scalars: the robot at (x, y) with heading (c, s) = (cos, sin),
    the ball at (bx, by), the target at (tx, ty); `to_target`: `ball_to_target` of these if known already.

    Scalars in, scalars out, so that vmapped over nodes and actions every array
    is [nodes, actions] with no small trailing axis (XLA on a CPU vectorises those
    poorly).  BallDir compares cosines: |heading error| <= tol iff cos(error) >= cos(tol).
    """
    dx, dy = bx - x, by - y
    ahead, left = c * dx + s * dy, -s * dx + c * dy
    ha_ball = (ahead >= tol.kick_near) & (ahead <= tol.kick_far) & (jnp.abs(left) <= tol.kick_half_width)
    distance, ux, uy = ball_to_target(bx, by, tx, ty) if to_target is None else to_target
    ball_targ = distance <= tol.target_radius
    ball_dir = ball_targ | (c * ux + s * uy >= math.cos(tol.heading))
    return ha_ball, ball_dir, ball_targ


def ball_to_target(bx, by, tx, ty):
    """The distance from the ball to the target and the unit vector (ux, uy) of that direction (zero if none)."""
    gx, gy = tx - bx, ty - by
    distance = geometry.norm(gx, gy)
    inv = 1.0 / jnp.maximum(distance, 1e-9)
    return distance, gx * inv, gy * inv


def kicked_ball(bx, by, ux, uy, distance, tx, ty, tol: Tolerances, direction_sd=0.0):
    """Where a ball at (bx, by) kicked along the unit vector (ux, uy) for `distance` (m) comes to rest: where its
    path passes nearest the target if the path enters the target's radius and, with the kick's direction spread
    `direction_sd` (rad, normal), it does so with at least `tol.goal_probability` (`goal_probability`); else at
    the end of its travel."""
    along = jnp.clip((tx - bx) * ux + (ty - by) * uy, 0.0, distance)
    cx, cy = bx + along * ux, by + along * uy
    caught = jnp.square(cx - tx) + jnp.square(cy - ty) <= tol.target_radius ** 2
    caught &= goal_probability(bx, by, ux, uy, tx, ty, tol.target_radius, direction_sd) >= tol.goal_probability
    return jnp.where(caught, cx, bx + distance * ux), jnp.where(caught, cy, by + distance * uy)


def goal_probability(bx, by, ux, uy, tx, ty, radius, direction_sd, xp=jnp, erf=None):
    """The probability that a ray from (bx, by) along (ux, uy), its direction off by a normal error of `direction_sd`
    rad, passes within `radius` of (tx, ty): the error must fall within the target's half-angle asin(radius / d)
    of the bearing.  `direction_sd` 0: 1 within it, else 0."""
    erf = jax.lax.erf if erf is None else erf
    dx, dy = tx - bx, ty - by
    d = xp.sqrt(dx * dx + dy * dy)
    half = xp.arcsin(xp.minimum(radius / xp.maximum(d, 1e-9), 1.0))
    off = xp.arctan2(ux * dy - uy * dx, ux * dx + uy * dy)  # the bearing's angle from the kick's direction
    scale = 1.0 / (math.sqrt(2.0) * xp.maximum(direction_sd, 1e-9))
    return 0.5 * (erf((half - off) * scale) - erf((-half - off) * scale))
