"""Closed-form leg inverse kinematics of the NAO model, in JAX (vmappable, differentiable).

A leg is hip yaw-pitch (about an axis tilted 45 degrees in the y-z plane), hip roll (x), hip pitch,
knee and ankle pitch (all about -y), ankle roll (x). The target is the ankle joint's position relative to
the hip joint and the foot's yaw, both in the torso frame, with the sole parallel to the torso's x-y
plane. Solved from the foot upwards (the approach of Kofinas et al. 2015): the hip seen from the ankle
gives the ankle roll, the knee (law of cosines) and the ankle pitch; what rotation remains at the hip is
split into yaw-pitch, roll and pitch about their axes.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from nao_plan.envs.nao import constants

_A = math.sqrt(0.5)
# Hip yaw-pitch axes of nao.xml (y, z components; x is 0). The right leg mirrors the left.
_YAW_PITCH_AXIS = {"l": (_A, _A), "r": (_A, -_A)}


def _rot_x(q):
    c, s = jnp.cos(q), jnp.sin(q)
    o, z = jnp.ones_like(q), jnp.zeros_like(q)
    return jnp.array([[o, z, z], [z, c, -s], [z, s, c]])


def _rot_y(q):
    c, s = jnp.cos(q), jnp.sin(q)
    o, z = jnp.ones_like(q), jnp.zeros_like(q)
    return jnp.array([[c, z, s], [z, o, z], [-s, z, c]])


def _rot_z(q):
    c, s = jnp.cos(q), jnp.sin(q)
    o, z = jnp.ones_like(q), jnp.zeros_like(q)
    return jnp.array([[c, -s, z], [s, c, z], [z, z, o]])


def _rot_axis(axis, q):
    """Rotation by q about the unit axis [3] (Rodrigues)."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(q) * k + (1 - jnp.cos(q)) * (k @ k)


def leg_ik(ankle, yaw=0.0, side: str = "l"):
    """Joint angles [hip yaw-pitch, hip roll, hip pitch, knee, ankle pitch, ankle roll] of the `side` leg
    ("l" or "r") that put the ankle joint at `ankle` [3] (m, torso frame, relative to the hip joint) with
    the sole flat and the foot turned by `yaw` (rad, about the torso's z).

    Out-of-reach targets are clamped to the stretched leg, so the result is always finite. Yaws the
    joint ranges cannot reach (the hip yaw-pitch only turns the toes inwards) come out beyond the range
    and the position servo stops at its limit; the walk engine plans within it."""
    t, s = constants.THIGH, constants.TIBIA
    ankle = jnp.asarray(ankle, dtype=jnp.float32)
    yaw = jnp.asarray(yaw, dtype=jnp.float32)
    foot = _rot_z(yaw)
    hip = foot.T @ (-ankle)  # the hip joint seen from the ankle, in the foot frame
    ankle_roll = jnp.arctan2(hip[1], hip[2])
    up = jnp.sqrt(hip[1] ** 2 + hip[2] ** 2)  # the hip above the ankle in the leg's pitch plane
    length = jnp.clip(jnp.hypot(hip[0], up), abs(t - s) + 1e-6, t + s - 1e-6)
    knee = -jnp.arccos(jnp.clip((length ** 2 - t * t - s * s) / (2 * t * s), -1.0, 1.0))
    ankle_pitch = jnp.arctan2(hip[0], up) - jnp.arctan2(t * jnp.sin(knee), t * jnp.cos(knee) + s)
    # What the three hip joints must do: yaw_pitch(q0) @ Rx(q1) @ Ry(-q2) == rest.
    rest = foot @ _rot_x(-ankle_roll) @ _rot_y(knee + ankle_pitch)
    a, b = _YAW_PITCH_AXIS[side]
    m = rest[:, 1]  # the hip pitch leaves y fixed, so the yaw-pitch and roll alone carry y to m
    sign = 1.0 if b > 0 else -1.0  # the branch through zero for either axis
    yaw_pitch = jnp.arctan2(-m[0] * sign, (b * m[1] - a * m[2]) * sign)
    after_yaw = _rot_axis(jnp.array([0.0, a, b]), yaw_pitch).T @ rest
    hip_roll = jnp.arctan2(after_yaw[2, 1], after_yaw[1, 1])
    pitch = _rot_x(hip_roll).T @ after_yaw
    hip_pitch = -jnp.arctan2(pitch[0, 2], pitch[0, 0])
    return jnp.stack([yaw_pitch, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll])
