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

import jax.numpy as jnp

from nao_plan import geometry

HA_BALL, BALL_DIR, BALL_TARG = 0, 1, 2
NAMES = ("HaBall", "BallDir", "BallTarg")  # index order of the proposition axis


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

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"tolerances.{f.name}: must be a finite number >= 0 (got {v!r})")
        if not self.kick_near < self.kick_far:
            raise ValueError(f"tolerances.kick_far: must be > kick_near={self.kick_near} (got {self.kick_far})")
        if not 0 < self.heading < math.pi:
            raise ValueError(f"tolerances.heading: must be in (0, pi) rad (got {self.heading})")
        for name in ("kick_half_width", "target_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"tolerances.{name}: must be > 0 (got {getattr(self, name)})")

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


def evaluate(pose, ball, target, tol: Tolerances):
    """[3] bool: HaBall, BallDir, BallTarg of one state.  pose [3], ball [2], target [2]."""
    local = geometry.to_frame(pose, ball)
    ha_ball = ((local[0] >= tol.kick_near) & (local[0] <= tol.kick_far)
               & (jnp.abs(local[1]) <= tol.kick_half_width))
    to_target = target - ball
    ball_targ = jnp.hypot(to_target[0], to_target[1]) <= tol.target_radius
    heading_error = geometry.wrap_angle(pose[2] - jnp.arctan2(to_target[1], to_target[0]))
    ball_dir = ball_targ | (jnp.abs(heading_error) <= tol.heading)
    return jnp.stack([ha_ball, ball_dir, ball_targ])


def kicked_ball(ball, direction, distance, target, tol: Tolerances):
    """[2]: where a ball kicked along `direction` (rad) for `distance` (m) comes to rest."""
    unit = jnp.stack([jnp.cos(direction), jnp.sin(direction)])
    along = jnp.clip(jnp.dot(target - ball, unit), 0.0, distance)
    closest = ball + along * unit
    gap = closest - target
    caught = jnp.hypot(gap[0], gap[1]) <= tol.target_radius
    return jnp.where(caught, closest, ball + distance * unit)
