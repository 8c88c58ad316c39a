"""SE(2) helpers on single poses (vmap them for batches).  Poses are [x, y, theta]."""

from __future__ import annotations

import jax.numpy as jnp


def wrap_angle(angle):
    """Angle in [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def compose(pose, delta):
    """The pose reached by moving `delta` (in the frame of `pose`) from `pose`."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    return jnp.stack([
        pose[0] + c * delta[0] - s * delta[1],
        pose[1] + s * delta[0] + c * delta[1],
        wrap_angle(pose[2] + delta[2]),
    ])


def to_frame(pose, point):
    """A world point [2] in the frame of `pose`."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy])


def segment_distance(start, end, point):
    """Distance from `point` [2] to the segment start-end."""
    d = end - start
    t = jnp.clip(jnp.dot(point - start, d) / jnp.maximum(jnp.dot(d, d), 1e-12), 0.0, 1.0)
    gap = start + t * d - point
    return jnp.hypot(gap[0], gap[1])
