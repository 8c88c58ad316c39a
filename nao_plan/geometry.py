"""Plane geometry on single points and angles (vmap it for batches)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np


def wrap_angle(angle):
    """Angle in [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def wrap_near(angle):
    """`wrap_angle` for an angle in [-2 pi, 2 pi) (a sum of two wrapped angles): two selects, no division."""
    return jnp.where(angle >= math.pi, angle - 2 * math.pi, jnp.where(angle < -math.pi, angle + 2 * math.pi, angle))


def norm(x, y):
    """The length of (x, y) as sqrt(x^2 + y^2): jnp.hypot guards against overflow, at several times the cost on
    a CPU, and the plane here spans tens of metres."""
    return jnp.sqrt(x * x + y * y)


def segment_distance(start, end, point):
    """Distance from `point` [2] to the segment start-end."""
    d = end - start
    t = jnp.clip(jnp.dot(point - start, d) / jnp.maximum(jnp.dot(d, d), 1e-12), 0.0, 1.0)
    gap = start + t * d - point
    return norm(gap[0], gap[1])


def _fit_atan() -> tuple[float, ...]:
    """Coefficients of atan(z) ~ z * sum_k a_k z^(2k), k < 6, on z in [0, 1]: least squares on Chebyshev nodes."""
    z = 0.5 + 0.5 * np.cos(np.pi * (np.arange(2001) + 0.5) / 2001)
    basis = np.stack([z ** (2 * k + 1) for k in range(6)], 1)
    return tuple(float(a) for a in np.linalg.lstsq(basis, np.arctan(z), rcond=None)[0])


_ATAN = _fit_atan()
ATAN2_ERROR = 4e-6  # rad: a bound on |atan2_fast - atan2| in float32 (a test checks it on a dense grid)


def atan2_fast(y, x):
    """atan2 to within `ATAN2_ERROR`, by an odd polynomial on the first octant.

    XLA's atan2 costs about 20 ns an element on a CPU, five times the rest of a
    search node's arithmetic; this costs a few multiplies and selects.
    """
    ax, ay = jnp.abs(x), jnp.abs(y)
    z = jnp.minimum(ax, ay) / jnp.maximum(jnp.maximum(ax, ay), 1e-30)
    z2 = z * z
    poly = _ATAN[-1]
    for a in reversed(_ATAN[:-1]):
        poly = poly * z2 + a
    angle = z * poly
    angle = jnp.where(ay > ax, math.pi / 2 - angle, angle)
    angle = jnp.where(x < 0, math.pi - angle, angle)
    return jnp.where(y < 0, -angle, angle)
