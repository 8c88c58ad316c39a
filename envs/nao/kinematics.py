"""Closed-form leg inverse kinematics of the NAO model, in JAX (vmappable, differentiable).

The hip roll and pitch axes and the ankle pitch and roll axes each meet in a
point, so with the hip yaw-pitch joint at zero a leg is a planar two-link chain
(thigh, tibia) rolled about x: the law of cosines gives the knee, the hip pitch
follows from the hip-ankle line, and the ankle pitch and roll cancel the hip's
so that the sole stays parallel to the torso's x-y plane.
"""

from __future__ import annotations

import jax.numpy as jnp

from nao_plan.envs.nao import constants


def leg_ik(ankle):
    """Joint angles [hip roll, hip pitch, knee, ankle pitch, ankle roll] that put the ankle joint at `ankle`
    [3] (m, in the torso frame, relative to the hip joint) with the sole flat.  Out-of-reach targets are
    clamped to the stretched leg, so the result is always finite."""
    t, s = constants.THIGH, constants.TIBIA
    x, y, z = ankle[0], ankle[1], ankle[2]
    roll = jnp.arctan2(y, -z)
    down = jnp.sqrt(y * y + z * z)  # hip-ankle distance in the rolled leg plane, downwards
    length = jnp.clip(jnp.hypot(x, down), abs(t - s) + 1e-6, t + s - 1e-6)
    knee_inner = jnp.arccos((t * t + s * s - length * length) / (2 * t * s))  # the angle at the knee
    knee = -(jnp.pi - knee_inner)  # negative bends the knee (nao.xml)
    hip_pitch = jnp.arctan2(x, down) + jnp.arccos((t * t + length * length - s * s) / (2 * t * length))
    ankle_pitch = -(hip_pitch + knee)
    return jnp.stack([roll, hip_pitch, knee, ankle_pitch, -roll])
