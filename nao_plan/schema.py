"""The symbolic model as data: preconditions and effects of each kind of action.

A `Schema` has one row per kind of primitive (straight, curve, turn, kick, ...).
A row's preconditions are required truth values of the propositions at the
node the action starts from.  Its effects say, per proposition, one of

- ``True`` / ``False``: the action guarantees this value;
- ``ANY``: the geometry decides (the paper's "cannot determine");
- absent: the action keeps the value (the STRIPS frame axiom).

The search evaluates the propositions of every successor geometrically on its
predicted pose; a successor that breaks a guarantee of its action is not a
state the action can reach in this model and is dropped.  So the schema is a
filter over the geometry, and every geometric transition the search keeps is a
transition of the symbolic model -- which is what makes the planning graph of
`nao_plan.graphplan` a lower bound on the search's depth.

`PAPER` is the paper's Table I taken literally.  `RELAXED`, the default,
changes it minimally so that it is consistent with fixed-quantum primitives and
with the paper's own Table II; every change is listed in `RELAXATIONS`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nao_plan import propositions
from nao_plan.effects import KINDS, EffectModel

ANY = "any"

# Codes of the compiled effect table.
KEEP, SET_FALSE, SET_TRUE, FREE = 0, 1, 2, 3


def _literals(name: str, mapping, allowed_values) -> tuple[tuple[str, object], ...]:
    items = tuple(sorted(dict(mapping).items()))
    for prop, value in items:
        if prop not in propositions.NAMES:
            raise ValueError(f"{name}: unknown proposition {prop!r}; known: {propositions.NAMES}")
        if not any(value is v for v in allowed_values):
            raise ValueError(f"{name}[{prop}]: must be one of {allowed_values} (got {value!r})")
    return items


@dataclasses.dataclass(frozen=True)
class ActionSchema:
    """Preconditions and effects of one kind of action."""

    kind: str
    pre: tuple[tuple[str, bool], ...]  # (proposition, required value)
    eff: tuple[tuple[str, object], ...]  # (proposition, True | False | ANY); absent: kept

    @classmethod
    def of(cls, kind: str, pre: dict, eff: dict) -> "ActionSchema":
        if kind not in KINDS:
            raise ValueError(f"schema.kind: must be one of {KINDS} (got {kind!r})")
        return cls(kind, _literals(f"schema[{kind}].pre", pre, (True, False)),
                   _literals(f"schema[{kind}].eff", eff, (True, False, ANY)))


@dataclasses.dataclass(frozen=True)
class Schema:
    name: str
    rows: tuple[ActionSchema, ...]

    def __post_init__(self):
        kinds = [r.kind for r in self.rows]
        if len(set(kinds)) != len(kinds):
            raise ValueError(f"schema {self.name!r}: one row per kind (got {kinds})")

    def row(self, kind: str) -> ActionSchema:
        for r in self.rows:
            if r.kind == kind:
                return r
        raise ValueError(f"schema {self.name!r}: has no row for kind {kind!r}; it covers "
                         f"{tuple(r.kind for r in self.rows)}")

    def compile(self, effects: EffectModel) -> "CompiledSchema":
        """Per-action arrays for the search, in the effect model's action order."""
        a, p = effects.num_actions, len(propositions.NAMES)
        pre_mask = np.zeros((a, p), bool)
        pre_value = np.zeros((a, p), bool)
        eff_code = np.full((a, p), KEEP, np.int32)
        for i, kind in enumerate(effects.kinds):
            try:
                r = self.row(kind)
            except ValueError as err:
                raise ValueError(f"{err} (used by action {effects.names[i]!r})") from None
            for prop, value in r.pre:
                j = propositions.NAMES.index(prop)
                pre_mask[i, j], pre_value[i, j] = True, value
            for prop, value in r.eff:
                j = propositions.NAMES.index(prop)
                eff_code[i, j] = FREE if value is ANY else (SET_TRUE if value else SET_FALSE)
        return CompiledSchema(pre_mask, pre_value, eff_code)


@dataclasses.dataclass(frozen=True, eq=False)
class CompiledSchema:
    pre_mask: np.ndarray  # [A, P] bool: the precondition constrains this proposition
    pre_value: np.ndarray  # [A, P] bool: to this value
    eff_code: np.ndarray  # [A, P] int32: KEEP, SET_FALSE, SET_TRUE or FREE


F, T = False, True

PAPER = Schema("paper", (
    ActionSchema.of("straight", pre={"HaBall": F, "BallDir": T, "BallTarg": F},
                    eff={"HaBall": T, "BallDir": T, "BallTarg": F}),
    ActionSchema.of("curve", pre={"HaBall": F, "BallDir": F, "BallTarg": F},
                    eff={"HaBall": ANY, "BallDir": T, "BallTarg": F}),
    ActionSchema.of("turn", pre={"BallDir": F, "BallTarg": F},
                    eff={"BallDir": T, "BallTarg": F}),
    ActionSchema.of("kick", pre={"HaBall": T, "BallDir": T, "BallTarg": F},
                    eff={"HaBall": F, "BallDir": T, "BallTarg": T}),
))

RELAXATIONS = (
    "straight: HaBall left to the geometry (Table I: HaBall).  A 1 s straight walk covers a fixed 0.6 m, so it "
    "reaches the ball only from the right distance; Table II walks straight twice in a row, which Table I forbids.",
    "turn: no precondition on BallDir (Table I: not BallDir).  Table II turns in place while aligned; without "
    "this an aligned robot beside the kick line has no action but walking past the ball (a dead end).",
    "turn: BallDir and HaBall left to the geometry (Table I: BallDir, HaBall kept).  A fixed-angle 1 s turn "
    "aligns only from the right heading, and turning moves the kick zone away from the ball.",
    "curve: BallDir left to the geometry (Table I: BallDir), for the reason of the turn.",
    "side, backward: not in Table I (the fuller action set); they need not BallTarg and leave HaBall and "
    "BallDir to the geometry.",
)

RELAXED = Schema("relaxed", (
    ActionSchema.of("straight", pre={"HaBall": F, "BallDir": T, "BallTarg": F},
                    eff={"HaBall": ANY, "BallDir": T, "BallTarg": F}),
    ActionSchema.of("curve", pre={"HaBall": F, "BallDir": F, "BallTarg": F},
                    eff={"HaBall": ANY, "BallDir": ANY, "BallTarg": F}),
    ActionSchema.of("turn", pre={"BallTarg": F},
                    eff={"HaBall": ANY, "BallDir": ANY, "BallTarg": F}),
    ActionSchema.of("kick", pre={"HaBall": T, "BallDir": T, "BallTarg": F},
                    eff={"HaBall": F, "BallDir": T, "BallTarg": T}),
    ActionSchema.of("side", pre={"BallTarg": F}, eff={"HaBall": ANY, "BallDir": ANY, "BallTarg": F}),
    ActionSchema.of("backward", pre={"BallTarg": F}, eff={"HaBall": ANY, "BallDir": ANY, "BallTarg": F}),
))

SCHEMAS = {"paper": PAPER, "relaxed": RELAXED}


def get(name_or_schema) -> Schema:
    if isinstance(name_or_schema, Schema):
        return name_or_schema
    if name_or_schema not in SCHEMAS:
        raise ValueError(f"schema: must be one of {tuple(SCHEMAS)} or a Schema (got {name_or_schema!r})")
    return SCHEMAS[name_or_schema]
