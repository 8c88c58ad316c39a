"""Plane geometry on single points and angles (vmap it for batches)."""

from __future__ import annotations

import jax.numpy as jnp


def wrap_angle(angle):
    """Angle in [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def segment_distance(start, end, point):
    """Distance from `point` [2] to the segment start-end."""
    d = end - start
    t = jnp.clip(jnp.dot(point - start, d) / jnp.maximum(jnp.dot(d, d), 1e-12), 0.0, 1.0)
    gap = start + t * d - point
    return jnp.hypot(gap[0], gap[1])
