"""Motion primitives and their effects: the table the planner plans with.

An `EffectModel` holds, for each primitive the planner may use, the mean SE(2)
displacement of the robot in its own frame at the start of the primitive
(x forward, y left, theta counter-clockwise), the covariance of that
displacement, the fraction of executions that fell, and the duration.  A kick
also moves the ball: `kick` holds the mean travel distance of the ball and the
mean offset of its direction from the robot's heading.

Two sources fill the table: `analytic_effects` (a unicycle model with the
speeds documented in `PRIMITIVES`, for tests and for users without physics)
and the physics calibration in `nao_plan.envs`, which rolls each primitive out
in MJX and writes the same JSON format (`save` / `load`).

File format (JSON, ``"format": "nao_plan.effects/1"``)::

    {"format": "nao_plan.effects/1",
     "provenance": {"source": "...", ...},          # free-form strings
     "primitives": [
        {"name": "straight", "kind": "straight", "duration": 1.0,
         "mean": [dx, dy, dtheta], "cov": [[3x3]], "fall_rate": 0.0,
         "kick": [distance, direction], "kick_cov": [[2x2]]},   # kick: zeros unless kind == "kick"
        ...]}
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

FORMAT = "nao_plan.effects/1"

# The kinds of primitive the symbolic schema knows (one schema row per kind).
KINDS = ("straight", "backward", "side", "curve", "turn", "kick")


@dataclasses.dataclass(frozen=True)
class PrimitiveSpec:
    """An analytic primitive: a constant body twist held for `duration` seconds."""

    kind: str
    duration: float  # s
    forward: float  # m/s, robot frame x
    lateral: float  # m/s, robot frame y (left positive)
    turn: float  # rad/s, counter-clockwise positive


# Speeds of the analytic table.  The straight walk is the paper's 0.6 m per 1 s
# action (its Table II).  Curves keep the turn rate v / r below the turn in
# place and slow down on tighter radii, as the paper's Fig. 4 shows (its
# velocities fall with the radius); the turn in place is 1 rad/s, below the
# 1.27 rad/s a model-based walk reached on the NAO model (shared/nao-facts.md).
# Side and backward steps are slow, as on every NAO walk.
_CURVE_SPEED = {0.5: 0.30, 1.0: 0.40, 1.5: 0.50}  # radius m -> forward m/s
_TURN_RATE = 1.0  # rad/s
_KICK_DISTANCE = 8.0  # m, the 3D league's best keyframe kicks (8.5 m, nao-facts.md)


def _curve(side: int, radius: float, duration: float = 1.0) -> PrimitiveSpec:
    speed = _CURVE_SPEED[radius]
    return PrimitiveSpec("curve", duration, speed, 0.0, side * speed / radius)


PRIMITIVES: dict[str, PrimitiveSpec] = {
    "straight": PrimitiveSpec("straight", 1.0, 0.6, 0.0, 0.0),
    "straight_half": PrimitiveSpec("straight", 0.5, 0.6, 0.0, 0.0),
    "backward": PrimitiveSpec("backward", 1.0, -0.2, 0.0, 0.0),
    "side_left": PrimitiveSpec("side", 1.0, 0.0, 0.2, 0.0),
    "side_right": PrimitiveSpec("side", 1.0, 0.0, -0.2, 0.0),
    "curve_left_0.5": _curve(+1, 0.5),
    "curve_left_1.0": _curve(+1, 1.0),
    "curve_left_1.5": _curve(+1, 1.5),
    "curve_right_0.5": _curve(-1, 0.5),
    "curve_right_1.0": _curve(-1, 1.0),
    "curve_right_1.5": _curve(-1, 1.5),
    "turn_left": PrimitiveSpec("turn", 1.0, 0.0, 0.0, _TURN_RATE),
    "turn_right": PrimitiveSpec("turn", 1.0, 0.0, 0.0, -_TURN_RATE),
    "turn_left_half": PrimitiveSpec("turn", 0.5, 0.0, 0.0, _TURN_RATE),
    "turn_right_half": PrimitiveSpec("turn", 0.5, 0.0, 0.0, -_TURN_RATE),
    "kick": PrimitiveSpec("kick", 1.0, 0.0, 0.0, 0.0),
}

ACTION_SETS: dict[str, tuple[str, ...]] = {
    # The paper's b = 6: straight walk, three curve radii, turn in place, kick.
    # Its Table II curves and turns one way; we take left (counter-clockwise).
    "paper": ("straight", "curve_left_0.5", "curve_left_1.0", "curve_left_1.5", "turn_left", "kick"),
    # Both directions of every curve and turn, side and backward steps, and a
    # half quantum for the straight walk and the turns.
    "full": (
        "straight", "straight_half", "backward", "side_left", "side_right",
        "curve_left_0.5", "curve_left_1.0", "curve_left_1.5",
        "curve_right_0.5", "curve_right_1.0", "curve_right_1.5",
        "turn_left", "turn_right", "turn_left_half", "turn_right_half", "kick",
    ),
}


def twist_displacement(forward: float, lateral: float, turn: float, duration: float) -> np.ndarray:
    """SE(2) displacement [dx, dy, dtheta] after holding a body twist for `duration`."""
    dtheta = turn * duration
    vx, vy = forward * duration, lateral * duration
    if abs(dtheta) < 1e-9:
        return np.array([vx, vy, dtheta])
    # Exponential map of se(2): V(dtheta) @ (vx, vy).
    a = math.sin(dtheta) / dtheta
    b = (1.0 - math.cos(dtheta)) / dtheta
    return np.array([a * vx - b * vy, b * vx + a * vy, dtheta])


def displacement_twist(delta: np.ndarray) -> np.ndarray:
    """Inverse of `twist_displacement` for a unit duration (the log map of SE(2))."""
    dx, dy, dtheta = (float(v) for v in delta)
    if abs(dtheta) < 1e-9:
        return np.array([dx, dy, dtheta])
    a = math.sin(dtheta) / dtheta
    b = (1.0 - math.cos(dtheta)) / dtheta
    det = a * a + b * b
    return np.array([(a * dx + b * dy) / det, (-b * dx + a * dy) / det, dtheta])


def _check(condition: bool, field: str, allowed: str, got) -> None:
    if not condition:
        raise ValueError(f"{field}: must be {allowed} (got {got!r})")


@dataclasses.dataclass(frozen=True, eq=False)
class EffectModel:
    """Per-primitive effects, A primitives.  Arrays are numpy, read-only."""

    names: tuple[str, ...]  # [A]
    kinds: tuple[str, ...]  # [A], each in KINDS
    duration: np.ndarray  # [A] s
    mean: np.ndarray  # [A, 3] dx, dy (m), dtheta (rad) in the robot frame at the start
    cov: np.ndarray  # [A, 3, 3]
    fall_rate: np.ndarray  # [A] in [0, 1]
    kick: np.ndarray  # [A, 2] ball travel (m) and direction offset (rad); zero unless a kick
    kick_cov: np.ndarray  # [A, 2, 2]
    provenance: tuple[tuple[str, str], ...] = ()

    def __post_init__(self):
        a = len(self.names)
        _check(a >= 1, "effects.names", "at least one primitive", self.names)
        _check(len(set(self.names)) == a, "effects.names", "unique", self.names)
        _check(len(self.kinds) == a, "effects.kinds", f"one kind per primitive ({a})", len(self.kinds))
        for name, kind in zip(self.names, self.kinds):
            _check(kind in KINDS, f"effects.kinds[{name}]", f"one of {KINDS}", kind)
        _check("kick" in self.kinds, "effects.kinds", "holding at least one 'kick' (the goal needs one)", self.kinds)
        shapes = {"duration": (a,), "mean": (a, 3), "cov": (a, 3, 3), "fall_rate": (a,),
                  "kick": (a, 2), "kick_cov": (a, 2, 2)}
        for field, shape in shapes.items():
            value = np.array(getattr(self, field), dtype=np.float64)
            _check(value.shape == shape, f"effects.{field}", f"of shape {shape}", value.shape)
            _check(bool(np.all(np.isfinite(value))), f"effects.{field}", "finite", value)
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        _check(bool(np.all(self.duration > 0)), "effects.duration", "> 0 s", self.duration)
        _check(bool(np.all((self.fall_rate >= 0) & (self.fall_rate <= 1))), "effects.fall_rate", "in [0, 1]",
               self.fall_rate)
        _check(bool(np.all(np.abs(self.mean[:, 2]) < math.pi)), "effects.mean[:, 2]",
               "a heading change in (-pi, pi) per primitive", self.mean[:, 2])
        for field in ("cov", "kick_cov"):
            m = getattr(self, field)
            ok = np.allclose(m, np.swapaxes(m, -1, -2)) and bool(np.all(np.linalg.eigvalsh(m) >= -1e-9))
            _check(ok, f"effects.{field}", "symmetric positive semi-definite", m)
        is_kick = np.array([k == "kick" for k in self.kinds])
        _check(bool(np.all(self.kick[is_kick, 0] > 0)), "effects.kick[:, 0]", "> 0 m for every kick", self.kick)
        _check(bool(np.all(self.kick[~is_kick] == 0)), "effects.kick", "zero for primitives that are not kicks",
               self.kick)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "kinds", tuple(self.kinds))
        object.__setattr__(self, "provenance", tuple((str(k), str(v)) for k, v in self.provenance))

    @property
    def num_actions(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        if name not in self.names:
            raise ValueError(f"action: must be one of {self.names} (got {name!r})")
        return self.names.index(name)

    def select(self, names) -> "EffectModel":
        """The sub-table of the named primitives, in the given order."""
        names = tuple(names)
        idx = [self.index(n) for n in names]
        return EffectModel(
            names=names, kinds=tuple(self.kinds[i] for i in idx), duration=self.duration[idx],
            mean=self.mean[idx], cov=self.cov[idx], fall_rate=self.fall_rate[idx], kick=self.kick[idx],
            kick_cov=self.kick_cov[idx], provenance=self.provenance)

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "provenance": dict(self.provenance),
            "primitives": [
                {"name": n, "kind": k, "duration": float(self.duration[i]), "mean": self.mean[i].tolist(),
                 "cov": self.cov[i].tolist(), "fall_rate": float(self.fall_rate[i]),
                 "kick": self.kick[i].tolist(), "kick_cov": self.kick_cov[i].tolist()}
                for i, (n, k) in enumerate(zip(self.names, self.kinds))
            ],
        }

    @classmethod
    def from_json(cls, data: dict) -> "EffectModel":
        _check(isinstance(data, dict) and data.get("format") == FORMAT, "effects.format", repr(FORMAT),
               data.get("format") if isinstance(data, dict) else type(data).__name__)
        prims = data.get("primitives")
        _check(isinstance(prims, list) and len(prims) > 0, "effects.primitives", "a non-empty list", prims)
        fields = ("name", "kind", "duration", "mean", "cov", "fall_rate", "kick", "kick_cov")
        for i, p in enumerate(prims):
            missing = [f for f in fields if f not in p]
            _check(not missing, f"effects.primitives[{i}]", f"an object with the keys {fields}", missing)

        def column(field):
            try:
                return np.array([p[field] for p in prims], dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"effects.{field}: must be numbers of one shape per primitive ({err})") from None

        return cls(
            names=tuple(p["name"] for p in prims), kinds=tuple(p["kind"] for p in prims),
            duration=column("duration"), mean=column("mean"), cov=column("cov"), fall_rate=column("fall_rate"),
            kick=column("kick"), kick_cov=column("kick_cov"),
            provenance=tuple(sorted(data.get("provenance", {}).items())))

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "EffectModel":
        return cls.from_json(json.loads(Path(path).read_text()))


def action_set(name_or_names) -> tuple[str, ...]:
    """The primitive names of a named action set (see `ACTION_SETS`), or the given names as a tuple."""
    if isinstance(name_or_names, str):
        if name_or_names not in ACTION_SETS:
            raise ValueError(f"actions: must be one of {tuple(ACTION_SETS)} or a list of primitive names "
                             f"(got {name_or_names!r})")
        return ACTION_SETS[name_or_names]
    names = tuple(name_or_names)
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"actions: must be a non-empty list of primitive names (got {name_or_names!r})")
    return names


def analytic_effects(actions=tuple(PRIMITIVES)) -> EffectModel:
    """The unicycle effect table for an action set: exact displacements, zero covariance, no falls."""
    names = action_set(actions)
    for n in names:
        if n not in PRIMITIVES:
            raise ValueError(f"actions: unknown primitive {n!r}; known: {tuple(PRIMITIVES)}")
    specs = [PRIMITIVES[n] for n in names]
    a = len(names)
    kick = np.zeros((a, 2))
    for i, s in enumerate(specs):
        if s.kind == "kick":
            kick[i] = (_KICK_DISTANCE, 0.0)
    return EffectModel(
        names=names, kinds=tuple(s.kind for s in specs),
        duration=np.array([s.duration for s in specs]),
        mean=np.stack([twist_displacement(s.forward, s.lateral, s.turn, s.duration) for s in specs]),
        cov=np.zeros((a, 3, 3)), fall_rate=np.zeros(a), kick=kick, kick_cov=np.zeros((a, 2, 2)),
        provenance=(("source", "analytic unicycle table (nao_plan.effects.PRIMITIVES)"),))
