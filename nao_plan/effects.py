"""Motion primitives and their effects: the table the planner plans with.

An `EffectModel` holds, for each primitive the planner may use, the mean SE(2)
displacement of the robot in its own frame at the start of the primitive
(x forward, y left, theta counter-clockwise), the covariance of that
displacement, the fraction of executions that fell, and the duration.  A kick
also moves the ball: `kick` holds the mean travel distance of the ball and the
mean offset of its direction from the kick's reference direction (`kick_aim`):
the robot's heading at the kick's start ('heading', the paper's kick), or the
line from the ball to the target ('target': the robot turns to aim during its
approach, and the robot's displacement over the kick is then in the frame of
its start position facing along that line).

Two sources fill the table: `analytic_effects` (a unicycle model with the
speeds documented in `PRIMITIVES`) and the physics calibration in
`nao_plan.envs`, which rolls each primitive out in physics and writes the same
JSON format (`save` / `load`).  Named tables (`TABLES`, `named_table`): 'nao',
the calibration of the shipped NAO model, walk and kick (`tables/nao.json`,
loaded without the physics), the planner's default; 'analytic'.

A walk's rate limits carry one primitive's motion into the next, so a calibrated
table may also hold each primitive's effect after each predecessor (`Sequels`):
the planner then composes a plan from the effects of its pairs, the first from
standing.  The marginal fields stay what the primitive does after any predecessor.

File format (JSON, ``"format": "nao_plan.effects/3"``; ``/1`` files, without
``after``, and ``/2`` files, without ``kick_aim``, still load: their kicks are 'heading')::

    {"format": "nao_plan.effects/3",
     "provenance": {"source": "...", ...},          # free-form strings
     "kick_aim": "heading" | "target",
     "primitives": [
        {"name": "straight", "kind": "straight", "duration": 1.0,
         "mean": [dx, dy, dtheta], "cov": [[3x3]], "fall_rate": 0.0,
         "kick": [distance, direction], "kick_cov": [[2x2]],   # kick: zeros unless kind == "kick"
         "after": {"standing": {"mean": [3], "cov": [[3x3]], "duration": s,    # optional, in every
                                "kick": [2], "kick_cov": [[2x2]]},      # primitive or in none: each walk
                   "straight": {...}, ...}},                  # and standing; "kick*" for kicks only
        ...]}
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np

FORMAT = "nao_plan.effects/3"
READABLE_FORMATS = ("nao_plan.effects/1", "nao_plan.effects/2", FORMAT)
KICK_AIMS = ("heading", "target")  # what a kick's direction (and its displacement) is relative to
STANDING = "standing"  # the predecessor of a plan's first primitive: the robot starts standing
TABLES_DIR = Path(__file__).parent / "tables"
# The named effect tables: the calibration of the shipped NAO (written by experiments/calibrate_effects.py), the
# default of the planner; and the analytic table of every primitive.
TABLES = ("nao", "analytic")
DEFAULT_TABLE = "nao"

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
    # Between and beyond the tabulated radii the speed follows the line through them (0.26 m/s at 0.3 m), up to
    # the widest curve's 0.5 m/s (below the straight walk's 0.6).
    radii = sorted(_CURVE_SPEED)
    slope = (_CURVE_SPEED[radii[1]] - _CURVE_SPEED[radii[0]]) / (radii[1] - radii[0])
    speed = min(_CURVE_SPEED[radii[0]] + slope * (radius - radii[0]), max(_CURVE_SPEED.values()))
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

# Primitives beyond `PRIMITIVES`, by name (`primitive`), for sweeps over the primitives themselves: a curve of
# another radius, ``curve_left_0.8`` (radius in CURVE_RADII m), and any walk held for another time, its name and
# ``_<seconds>s``, ``straight_0.5s`` (seconds in HOLD_SECONDS; the twist is the walk's, so it goes proportionally
# less far).  A kick's time is its own (walking up to the ball, then kicking), so it has no variant.
CURVE_RADII = (0.3, 3.0)  # m
HOLD_SECONDS = (0.1, 4.0)  # s
_SIDES = {"left": 1, "right": -1}


def _decimal(value: float) -> str:
    """A number as a primitive's name writes it: at most three decimals, at least one (1.0, 0.25)."""
    text = f"{value:.3f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def curve_name(side: str, radius: float) -> str:
    return f"curve_{side}_{_decimal(radius)}"


def held_name(name: str, seconds: float) -> str:
    """The name of the walk `name` held for `seconds`."""
    return f"{name}_{_decimal(seconds)}s"


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) and text.replace(".", "", 1).isdigit() else None


def primitive(name: str) -> PrimitiveSpec:
    """What the primitive `name` is: one of `PRIMITIVES`, a curve of another radius or a walk held for another
    time (see `CURVE_RADII`); anything else is refused, naming what is known."""
    if not isinstance(name, str):
        raise ValueError(f"primitive: must be a name (got {name!r})")
    if name in PRIMITIVES:
        return PRIMITIVES[name]
    known = (f"one of {tuple(PRIMITIVES)}, curve_<left|right>_<radius m in [{CURVE_RADII[0]:g}, "
             f"{CURVE_RADII[1]:g}]> or a walk's name and _<seconds in [{HOLD_SECONDS[0]:g}, {HOLD_SECONDS[1]:g}]>s")
    base, _, last = name.rpartition("_")
    held = _number(last[:-1]) if last.endswith("s") else None
    if base and held is not None:
        spec = primitive(base)
        if spec.kind == "kick":
            raise ValueError(f"primitive: {name!r}: a kick is not held for a time (its time is its own)")
        if not HOLD_SECONDS[0] <= held <= HOLD_SECONDS[1]:
            raise ValueError(f"primitive: {name!r}: a walk is held for seconds in [{HOLD_SECONDS[0]:g}, "
                             f"{HOLD_SECONDS[1]:g}] (got {held:g})")
        return dataclasses.replace(spec, duration=held)
    parts = name.split("_")
    radius = _number(parts[2]) if len(parts) == 3 else None
    if parts[0] == "curve" and len(parts) == 3 and parts[1] in _SIDES and radius is not None and (
            CURVE_RADII[0] <= radius <= CURVE_RADII[1]):
        return _curve(_SIDES[parts[1]], radius)
    raise ValueError(f"primitive: unknown name {name!r}; must be {known}")


def check_primitives(names, field: str) -> None:
    """Refuse, naming `field`, a name `primitive` does not know (one the motion controller cannot run)."""
    for n in names:
        try:
            primitive(n)
        except ValueError as err:
            raise ValueError(f"{field}: {err}") from None


def vary(names, curve_radii=None, quantum=None) -> tuple[str, ...]:
    """The primitives `names` with their curves of the radii `curve_radii` (m; each side the names curve to, every
    radius, in place of their curves) and every walk held `quantum` times as long (None: as they are)."""
    names = tuple(names)
    if curve_radii is None and quantum in (None, 1):
        return names  # names a table of one's own may define, which `primitive` need not know
    check_primitives(names, "actions")
    if curve_radii is not None:
        curves = [i for i, n in enumerate(names) if primitive(n).kind == "curve"]
        if not curves:
            raise ValueError(f"curve_radii: the actions {names} have no curve to give other radii")
        sides = list(dict.fromkeys("left" if primitive(names[i]).turn > 0 else "right" for i in curves))
        block = tuple(curve_name(side, r) for r in curve_radii for side in sides)
        names = names[:curves[0]] + block + tuple(n for i, n in enumerate(names[curves[0]:], curves[0])
                                                 if i not in curves)
    if quantum is not None and quantum != 1:
        names = tuple(n if primitive(n).kind == "kick" else held_name(n, primitive(n).duration * quantum)
                      for n in names)
        check_primitives(names, "quantum")  # a time beyond HOLD_SECONDS
    return names


ACTION_SETS: dict[str, tuple[str, ...]] = {
    # The paper's b = 6: straight walk, three curve radii, turn in place, kick.  It says nothing that makes them turn
    # one way only, and its own plans need both: each curve and the turn turns towards the side the geometry asks
    # (`TURNING_TOWARDS`), so that at every node six of these ten apply.
    "paper": ("straight", "curve_left_0.5", "curve_right_0.5", "curve_left_1.0", "curve_right_1.0", "curve_left_1.5",
              "curve_right_1.5", "turn_left", "turn_right", "kick"),
    # The one-way reading: every curve and the turn counter-clockwise, b = 6 everywhere.
    "paper_left": ("straight", "curve_left_0.5", "curve_left_1.0", "curve_left_1.5", "turn_left", "kick"),
    # Both directions of every curve and turn, side and backward steps, and a
    # half quantum for the straight walk and the turns.
    "full": (
        "straight", "straight_half", "backward", "side_left", "side_right",
        "curve_left_0.5", "curve_left_1.0", "curve_left_1.5",
        "curve_right_0.5", "curve_right_1.0", "curve_right_1.5",
        "turn_left", "turn_right", "turn_left_half", "turn_right_half", "kick",
    ),
}


# The action sets whose turning primitives (curves and turns) apply only towards the side the geometry asks
# (`nao_plan.layered.rules.towards_side`): the paper's two-way reading.
TURNING_TOWARDS = frozenset({"paper"})


def turns_towards(actions) -> bool:
    """Whether the action set `actions` (a name, names or None) is read with `TURNING_TOWARDS`."""
    return isinstance(actions, str) and actions in TURNING_TOWARDS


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


MAX_FILE_BYTES = 64 << 20  # an effect table's file: the full set's with sequels takes 0.3 MB


def _check(condition: bool, field: str, allowed: str, got) -> None:
    if not condition:
        shown = " ".join(repr(got).split())  # one line: an array's repr breaks its rows
        shown = shown if len(shown) <= 200 else shown[:200] + f"... ({len(shown)} characters)"
        raise ValueError(f"{field}: must be {allowed} (got {shown})")


def _freeze_arrays(table, prefix: str, shapes: dict) -> None:
    """Each named field of the frozen `table` as a read-only float64 array of its shape, finite (else ValueError)."""
    for field, shape in shapes.items():
        value = np.array(getattr(table, field), dtype=np.float64)
        _check(value.shape == shape, f"{prefix}.{field}", f"of shape {shape}", value.shape)
        _check(bool(np.all(np.isfinite(value))), f"{prefix}.{field}", "finite", value)
        value.setflags(write=False)
        object.__setattr__(table, field, value)


# The largest numbers a table may hold: they are searched in float32, and beyond these they mean nothing for a robot
# on the 21 m x 14 m field (whose diagonal is 25 m) or a motion primitive of a plan of seconds.
MAX_DURATION = 60.0  # s, of one primitive (the monitor's default time for a whole run)
MAX_TRAVEL = 25.0  # m, a primitive's displacement or a kick's travel


def _check_ranges(table, prefix: str) -> None:
    """Durations in (0, MAX_DURATION] s, displacements and kick travels within MAX_TRAVEL m, heading changes in
    (-pi, pi), variances below MAX_TRAVEL ** 2 (a table's `duration`, `mean`, `kick` and covariances)."""
    _check(bool(np.all((table.duration > 0) & (table.duration <= MAX_DURATION))), f"{prefix}.duration",
           f"in (0, {MAX_DURATION:g}] s", table.duration)
    _check(bool(np.all(np.abs(table.mean[..., :2]) <= MAX_TRAVEL)), f"{prefix}.mean[..., :2]",
           f"within {MAX_TRAVEL:g} m", table.mean[..., :2])
    _check(bool(np.all(np.abs(table.mean[..., 2]) < math.pi)), f"{prefix}.mean[..., 2]",
           "a heading change in (-pi, pi)", table.mean[..., 2])
    _check(bool(np.all(np.abs(table.kick[..., 0]) <= MAX_TRAVEL)), f"{prefix}.kick[..., 0]",
           f"a travel within {MAX_TRAVEL:g} m", table.kick[..., 0])
    for field in ("cov", "kick_cov"):
        _check(bool(np.all(np.abs(getattr(table, field)) <= MAX_TRAVEL ** 2)), f"{prefix}.{field}",
               f"entries within {MAX_TRAVEL ** 2:g}", getattr(table, field))


def _check_covariances(table, prefix: str) -> None:
    for field in ("cov", "kick_cov"):
        m = getattr(table, field)
        ok = np.allclose(m, np.swapaxes(m, -1, -2)) and bool(np.all(np.linalg.eigvalsh(m) >= -1e-9))
        _check(ok, f"{prefix}.{field}", "symmetric positive semi-definite", m)


@dataclasses.dataclass(frozen=True, eq=False)
class Sequels:
    """Each of A primitives' effect after each predecessor: row p < A after primitive p, row A (`standing_row`)
    from standing.  A kick ends standing, so a kick's row is the standing row (`of_rows` copies it there)."""

    mean: np.ndarray  # [A + 1, A, 3] dx, dy (m), dtheta (rad) in the robot frame at the primitive's start
    cov: np.ndarray  # [A + 1, A, 3, 3]
    duration: np.ndarray  # [A + 1, A] s (a kick's approach depends on how the robot arrives)
    # A kick's ball travel (m) and direction offset (rad), zero for the walks: a robot that was turning kicks
    # towards that side.
    kick: np.ndarray  # [A + 1, A, 2]
    kick_cov: np.ndarray  # [A + 1, A, 2, 2]

    def __post_init__(self):
        a = self.mean.shape[1] if np.ndim(self.mean) == 3 else -1
        _freeze_arrays(self, "effects.after", {"mean": (a + 1, a, 3), "cov": (a + 1, a, 3, 3), "duration": (a + 1, a),
                                               "kick": (a + 1, a, 2), "kick_cov": (a + 1, a, 2, 2)})
        _check_ranges(self, "effects.after")
        _check_covariances(self, "effects.after")

    @classmethod
    def of_rows(cls, fields: dict, kinds) -> "Sequels":
        """The sequels of arrays [A + 1, A, ...] by field whose kicks' rows are yet unfilled: they get the standing
        row's (a kick ends standing)."""
        a = len(kinds)
        for k in [i for i in range(a) if kinds[i] == "kick"]:
            for values in fields.values():
                values[k] = values[a]
        return cls(**fields)

    @property
    def standing_row(self) -> int:
        return self.mean.shape[1]

    def select(self, idx) -> "Sequels":
        """The sequels of the primitives `idx` after each other and after standing."""
        rows = list(idx) + [self.standing_row]
        pick = lambda v: v[rows][:, idx]
        return Sequels(**{f.name: pick(getattr(self, f.name)) for f in dataclasses.fields(self)})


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
    after: Sequels | None = None  # the effects of pairs; None: a primitive does the same whatever came before
    kick_aim: str = "heading"  # one of KICK_AIMS: the kick's reference direction (see the module's docstring)

    def __post_init__(self):
        a = len(self.names)
        _check(self.kick_aim in KICK_AIMS, "effects.kick_aim", f"one of {KICK_AIMS}", self.kick_aim)
        _check(a >= 1, "effects.names", "at least one primitive", self.names)
        _check(all(isinstance(n, str) for n in self.names), "effects.names", "strings", self.names)
        _check(all(isinstance(k, str) for k in self.kinds), "effects.kinds", "strings", self.kinds)
        _check(len(set(self.names)) == a, "effects.names", "unique", self.names)
        _check(len(self.kinds) == a, "effects.kinds", f"one kind per primitive ({a})", len(self.kinds))
        for name, kind in zip(self.names, self.kinds):
            _check(kind in KINDS, f"effects.kinds[{name}]", f"one of {KINDS}", kind)
        _check("kick" in self.kinds, "effects.kinds", "holding at least one 'kick' (the goal needs one)", self.kinds)
        _freeze_arrays(self, "effects", {"duration": (a,), "mean": (a, 3), "cov": (a, 3, 3), "fall_rate": (a,),
                                         "kick": (a, 2), "kick_cov": (a, 2, 2)})
        _check_ranges(self, "effects")
        _check(bool(np.all((self.fall_rate >= 0) & (self.fall_rate <= 1))), "effects.fall_rate", "in [0, 1]",
               self.fall_rate)
        _check_covariances(self, "effects")
        is_kick = np.array([k == "kick" for k in self.kinds])
        _check(bool(np.all(self.kick[is_kick, 0] > 0)), "effects.kick[:, 0]", "> 0 m for every kick", self.kick)
        _check(bool(np.all(self.kick[~is_kick] == 0)), "effects.kick", "zero for primitives that are not kicks",
               self.kick)
        if self.after is not None:
            _check(isinstance(self.after, Sequels) and self.after.mean.shape[1] == a, "effects.after",
                   f"None or the Sequels of the {a} primitives", type(self.after).__name__)
            kicks = [i for i in range(a) if is_kick[i]]
            fields = [f.name for f in dataclasses.fields(Sequels)]
            same = all(np.array_equal(getattr(self.after, f)[kicks], np.broadcast_to(
                getattr(self.after, f)[a], getattr(self.after, f)[kicks].shape)) for f in fields)
            _check(same, "effects.after", "the standing row for a kick's row (a kick ends standing)", kicks)
            _check(bool(np.all(self.after.kick[:, ~is_kick] == 0) and np.all(self.after.kick[:, is_kick, 0] > 0)),
                   "effects.after.kick", "zero for the walks and a travel > 0 m for every kick", self.after.kick)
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
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise ValueError(f"actions: the effect table has no primitive {unknown[0]!r}; it has {self.names}")
        idx = [self.index(n) for n in names]
        return EffectModel(
            names=names, kinds=tuple(self.kinds[i] for i in idx), duration=self.duration[idx],
            mean=self.mean[idx], cov=self.cov[idx], fall_rate=self.fall_rate[idx], kick=self.kick[idx],
            kick_cov=self.kick_cov[idx], provenance=self.provenance,
            after=None if self.after is None else self.after.select(idx), kick_aim=self.kick_aim)

    def means(self) -> np.ndarray:
        """[A, R, 3] every mean displacement of each primitive: after each predecessor (R = A + 1) with sequels,
        else its one mean (R = 1)."""
        return self.mean[:, None] if self.after is None else np.swapaxes(self.after.mean, 0, 1)

    def turn_sides(self) -> np.ndarray:
        """[A] int: which way each action turns, +1 a curve or turn to the left (its mean heading change > 0), -1 to
        the right, 0 any other action (what the two-way reading, `TURNING_TOWARDS`, constrains)."""
        turning = np.array([k in ("curve", "turn") for k in self.kinds])
        return np.where(turning, np.sign(self.mean[:, 2]), 0).astype(np.int32)

    def predecessors(self) -> tuple[str, ...]:
        """The rows of `after` a file names: every walking primitive, then `STANDING` (a kick's row is standing's)."""
        return tuple(n for n, k in zip(self.names, self.kinds) if k != "kick") + (STANDING,)

    def row(self, predecessor: str | None) -> int:
        """The row of `after` for the primitive that came before (None or `STANDING`: the robot stood)."""
        if predecessor is None or predecessor == STANDING:
            return self.num_actions
        i = self.index(predecessor)
        return self.num_actions if self.kinds[i] == "kick" else i

    def to_json(self) -> dict:
        prims = []
        for i, (n, k) in enumerate(zip(self.names, self.kinds)):
            p = {"name": n, "kind": k, "duration": float(self.duration[i]), "mean": self.mean[i].tolist(),
                 "cov": self.cov[i].tolist(), "fall_rate": float(self.fall_rate[i]),
                 "kick": self.kick[i].tolist(), "kick_cov": self.kick_cov[i].tolist()}
            if self.after is not None:
                fields = ("mean", "cov", "duration") + (("kick", "kick_cov") if k == "kick" else ())
                p["after"] = {pred: {f: np.asarray(getattr(self.after, f)[self.row(pred), i]).tolist() for f in fields}
                              for pred in self.predecessors()}
            prims.append(p)
        return {"format": FORMAT, "provenance": dict(self.provenance), "kick_aim": self.kick_aim, "primitives": prims}

    @classmethod
    def from_json(cls, data: dict) -> "EffectModel":
        _check(isinstance(data, dict) and data.get("format") in READABLE_FORMATS, "effects.format",
               f"one of {READABLE_FORMATS}", data.get("format") if isinstance(data, dict) else type(data).__name__)
        prims = data.get("primitives")
        _check(isinstance(prims, list) and len(prims) > 0, "effects.primitives", "a non-empty list", prims)
        fields = ("name", "kind", "duration", "mean", "cov", "fall_rate", "kick", "kick_cov")
        for i, p in enumerate(prims):
            _check(isinstance(p, dict), f"effects.primitives[{i}]", "an object", p)
            missing = [f for f in fields if f not in p]
            _check(not missing, f"effects.primitives[{i}]", f"an object with the keys {fields}", missing)
        provenance = data.get("provenance", {})
        _check(isinstance(provenance, dict), "effects.provenance", "an object of strings", provenance)

        def column(field):
            try:
                return np.array([p[field] for p in prims], dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"effects.{field}: must be numbers of one shape per primitive ({err})") from None

        marginal = cls(
            names=tuple(p["name"] for p in prims), kinds=tuple(p["kind"] for p in prims),
            duration=column("duration"), mean=column("mean"), cov=column("cov"), fall_rate=column("fall_rate"),
            kick=column("kick"), kick_cov=column("kick_cov"),
            provenance=tuple(sorted(provenance.items())),
            kick_aim=data.get("kick_aim") if data["format"] == FORMAT else "heading")
        with_after = [isinstance(p, dict) and "after" in p for p in prims]
        if not any(with_after):
            return marginal
        _check(all(with_after), "effects.primitives[].after", "in every primitive or in none", with_after)
        return dataclasses.replace(marginal, after=_sequels_of_json(marginal, prims))

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "EffectModel":
        """The table in the JSON file `path` (at most `MAX_FILE_BYTES`), checked as `from_json` checks it."""
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        _check(len(raw) <= MAX_FILE_BYTES, "effects", f"a file of at most {MAX_FILE_BYTES >> 20} MB", str(path))
        try:
            data = json.loads(raw)
        except RecursionError:
            raise ValueError(f"effects: {path} nests its JSON too deeply to be an effect table") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"effects: {path} is not JSON ({err})") from None
        return cls.from_json(data)


def _sequels_of_json(marginal: EffectModel, prims: list) -> Sequels:
    a, preds = marginal.num_actions, marginal.predecessors()
    fields = {"mean": np.zeros((a + 1, a, 3)), "cov": np.zeros((a + 1, a, 3, 3)), "duration": np.zeros((a + 1, a)),
              "kick": np.zeros((a + 1, a, 2)), "kick_cov": np.zeros((a + 1, a, 2, 2))}
    for i, p in enumerate(prims):
        after = p["after"]
        _check(isinstance(after, dict) and set(after) == set(preds), f"effects.primitives[{i}].after",
               f"an object with the keys {preds}", sorted(after) if isinstance(after, dict) else after)
        needed = tuple(fields) if marginal.kinds[i] == "kick" else ("mean", "cov", "duration")
        for pred in preds:
            entry = after[pred]
            _check(isinstance(entry, dict) and set(entry) >= set(needed), f"effects.primitives[{i}].after.{pred}",
                   f"an object with the keys {needed}", entry)
            for field in needed:
                values = fields[field]
                try:
                    values[marginal.row(pred), i] = np.asarray(entry[field], np.float64)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"effects.primitives[{i}].after.{pred}.{field}: must be numbers of shape "
                                     f"{values.shape[2:]} ({err})") from None
    return Sequels.of_rows(fields, marginal.kinds)


def action_set(name_or_names) -> tuple[str, ...]:
    """The primitive names of a named action set (see `ACTION_SETS`), or the given names as a tuple."""
    if isinstance(name_or_names, str):
        if name_or_names not in ACTION_SETS:
            raise ValueError(f"actions: must be one of {tuple(ACTION_SETS)} or a list of primitive names "
                             f"(got {name_or_names!r})")
        return ACTION_SETS[name_or_names]
    try:
        names = tuple(name_or_names)
    except TypeError:
        names = ()
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"actions: must be a non-empty list of primitive names (got {name_or_names!r})")
    return names


def analytic_effects(actions=tuple(PRIMITIVES)) -> EffectModel:
    """The unicycle effect table for an action set (any primitive `primitive` knows): exact displacements, zero
    covariance, no falls."""
    names = action_set(actions)
    check_primitives(names, "actions")
    specs = [primitive(n) for n in names]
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


@functools.lru_cache(maxsize=len(TABLES))
def named_table(name: str) -> EffectModel:
    """The effect table named `name` (one of `TABLES`): 'nao' from `TABLES_DIR`, 'analytic' every primitive's."""
    if name not in TABLES:
        raise ValueError(f"effects: must be an EffectModel or one of {TABLES} (got {name!r})")
    if name == "analytic":
        return analytic_effects(tuple(PRIMITIVES))
    return EffectModel.load(TABLES_DIR / f"{name}.json")


def table_or_file(value, field: str = "effects") -> EffectModel:
    """The table named `value` (`TABLES`) or the one in the JSON file at `value`; `field` names it in the error."""
    if isinstance(value, str) and value in TABLES:
        return named_table(value)
    if not (isinstance(value, str) and Path(value).is_file()):
        raise ValueError(f"{field}: must be one of {TABLES} or an effect table's JSON file (got {value!r})")
    return EffectModel.load(value)


def table_for(effects, names) -> EffectModel:
    """The table `effects` (as `effect_table` takes it) narrowed to the primitives `names` in their order (None: the
    whole table); the named analytic table is made for the names, whatever primitives they are."""
    library = effect_table(effects)
    if names is not None and library is named_table("analytic"):
        return analytic_effects(names)
    missing = [] if names is None else [n for n in names if n not in library.names]
    if missing:
        raise ValueError(f"actions: the effect table has no primitive {missing[0]!r} (it has {library.names}); "
                         f"calibrate one that has (nao-plan calibrate, with --curve-radii and --quantum for varied "
                         f"primitives) or plan with the 'analytic' table")
    return library if names is None else library.select(names)


def effect_table(effects) -> EffectModel:
    """An `EffectModel` as given, a named table by its name (`TABLES`), or the default (None)."""
    if effects is None:
        return named_table(DEFAULT_TABLE)
    if isinstance(effects, EffectModel):
        return effects
    if isinstance(effects, str):
        return named_table(effects)
    raise ValueError(f"effects: must be an EffectModel, one of {TABLES} or None (got {type(effects).__name__})")
