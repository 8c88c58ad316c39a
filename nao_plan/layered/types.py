"""The search's types: its static options, a problem, a layer, one action's successors, the tree and the result.

Arrays carry their shapes in comments: B scenarios, N node slots of a layer (the pool), A actions, D the depth
limit, P = 3 propositions, K obstacles, S points along a primitive's path.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.propositions import Tolerances

NO_PARENT = -1
NO_ACTION = -1
NO_SCENARIO = -1
MAX_DEPTH = 24  # the layers are static arrays: [depth + 1, pool]
BIG = np.iinfo(np.int32).max // 2  # a bound that admits no plan
# Goals whose elapsed times round to the same millisecond, and then whose misses round to the same millimetre, tie
# (and go by pool order).  Plans that differ only in the order of the same primitives often end in the same pose:
# compared exactly, float32 rounding would pick among them (4 % of random scenarios).
TIE_SECONDS, TIE_METRES = 1e-3, 1e-3


def pytree_dataclass(cls):
    """A frozen dataclass whose fields are the leaves of a pytree (for `jit`, `vmap` and `device_put`)."""
    return jax.tree_util.register_dataclass(dataclasses.dataclass(frozen=True)(cls))


@dataclasses.dataclass(frozen=True)
class Pruning:
    """What the search prunes by: its admissible bounds and duplicate pruning (hashable, through `SearchOptions` part
    of the compiled function's key).  Checked as made: a bad value raises naming its field."""

    time_bound: bool = True  # prune by the distance to the kick poses and the heading error (`bound.actions_to_go`)
    cone_bound: bool = True  # with one-way turning, the full turn more when the travel cone misses the kick poses
    graphplan_bound: bool = True  # prune by the planning-graph level of the propositions
    table_bound: bool = True  # prune by the tabulated walks to a kick pose (`cost_to_go`), where the model has one
    # Duplicate pruning on a grid of (m, rad), e.g. (1e-3, 1e-3); None: none.  Off by default: on random scenarios
    # it removes 0.2 % (paper actions) to 1.3 % (full) of the nodes and doubles the time of a layer.
    dedup_cell: tuple[float, float] | None = None

    def __post_init__(self):
        for name in ("time_bound", "cone_bound", "graphplan_bound", "table_bound"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}: must be True or False (got {getattr(self, name)!r})")
        if self.dedup_cell is not None:
            cell = tuple(self.dedup_cell) if isinstance(self.dedup_cell, (tuple, list)) else ()
            if len(cell) != 2 or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                                         and c > 0 for c in cell):
                raise ValueError(f"dedup_cell: must be None or (metres > 0, radians > 0) (got {self.dedup_cell!r})")
            object.__setattr__(self, "dedup_cell", (float(cell[0]), float(cell[1])))


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    """Static choices of the search (hashable: part of the compiled function's key)."""

    tolerances: Tolerances = Tolerances()
    pruning: Pruning = Pruning()
    # Where a scenario's capacity cuts, keep the successors that `heuristic.actions_estimate` rates nearest a goal
    # rather than those of the smallest bound (a beam search guided by the estimate; what is dropped still counts by
    # its bound, so the result says `truncated`), at the cost of a sort in the capacity's branch.  The physics
    # planner's choice: its capacities cut deep into every layer.
    beam: bool = False
    # The paper's two-way reading (`nao_plan.effects.TURNING_TOWARDS`): a curve or a turn applies only towards the side
    # the geometry asks at its node (`rules.towards_side`); the others are masked, as a rule of the domain.
    turn_towards: bool = False


@pytree_dataclass
class Problem:
    """Scenarios as arrays."""

    robot: jax.Array  # [B, 3]
    ball: jax.Array  # [B, 2]
    target: jax.Array  # [B, 2]
    obstacles: jax.Array  # [B, K, 3] x, y, radius; radius 0: none
    # [B] int32: the action the robot is doing as the plan starts, whose sequel the first action is (a model with
    # `Sequels`); NO_ACTION: standing.  None: standing, every scenario.
    previous: jax.Array | None = None
    # [B] int32: the most actions a plan of each scenario may have, at most the search's depth (a plan of that length
    # is known, say: no node whose bound admits only longer ones is kept).  None: the depth, every scenario.
    limit: jax.Array | None = None
    # [B] s: with `limit`, a plan of `limit` actions is wanted only if it takes at most this, to TIE_SECONDS (a plan of
    # that length and time is known, say: no node whose bound on the seconds admits only plans of `limit` actions
    # slower than it is kept; a model without the tabulated bound keeps them all); inf: any.  None: inf, every
    # scenario.
    limit_seconds: jax.Array | None = None


class Layer(NamedTuple):
    """One depth layer of a batch's trees: N slots, the nodes first, grouped by scenario in scenario order."""

    scenario: jax.Array  # [N] int32, the scenario of each slot; NO_SCENARIO where invalid
    pose: jax.Array  # [N, 3] x, y, theta
    heading: jax.Array  # [N, 2] cos theta, sin theta (the successor models rotate by it)
    ball: jax.Array  # [N, 2]
    props: jax.Array  # [N, P] bool
    elapsed: jax.Array  # [N] s
    parent: jax.Array  # [N] int32, slot in the layer above; NO_PARENT at the root and where invalid
    action: jax.Array  # [N] int32, the action from the parent; NO_ACTION at the root and where invalid
    valid: jax.Array  # [N] bool


class Nodes(NamedTuple):
    """A layer's nodes split into [N] arrays, as the successor models and the rules read them (split once per
    layer, outside the loop over the actions)."""

    x: jax.Array
    y: jax.Array
    theta: jax.Array
    cos: jax.Array
    sin: jax.Array
    ball_x: jax.Array
    ball_y: jax.Array
    ha: jax.Array  # bool, HaBall
    dr: jax.Array  # bool, BallDir
    tg: jax.Array  # bool, BallTarg
    target_x: jax.Array  # the node's scenario's target
    target_y: jax.Array
    last: jax.Array  # int32: the action that led to the node (at the root its problem's `previous`); NO_ACTION: none

    @classmethod
    def of(cls, layer: Layer, target, previous) -> "Nodes":
        """`layer`'s nodes, `target` [N, 2] and `previous` [N] their scenarios' targets and actions before the
        plan."""
        return cls(x=layer.pose[:, 0], y=layer.pose[:, 1], theta=layer.pose[:, 2], cos=layer.heading[:, 0],
                   sin=layer.heading[:, 1], ball_x=layer.ball[:, 0], ball_y=layer.ball[:, 1], ha=layer.props[:, 0],
                   dr=layer.props[:, 1], tg=layer.props[:, 2], target_x=target[:, 0], target_y=target[:, 1],
                   last=jnp.where(layer.parent == NO_PARENT, previous, layer.action))


class Successors(NamedTuple):
    """What a successor model says of one action applied to each node of a layer ([N] each; [] where the same for
    every node): the robot's and the ball's state after it, whether the robot could do it, and the points its path
    passes (for the obstacles)."""

    x: jax.Array  # [N]
    y: jax.Array  # [N]
    theta: jax.Array  # [N] in [-pi, pi)
    turn_cos: jax.Array  # [N] or []: cosine of the heading change (the search rotates the node's heading by it)
    turn_sin: jax.Array  # [N] or []
    ball_x: jax.Array  # [N]
    ball_y: jax.Array  # [N]
    done: jax.Array  # [N] bool: the robot did it (did not fall, reached the ball for a kick)
    duration: jax.Array  # [N] or [] s
    path_x: jax.Array  # [N, S] the robot's centre along the primitive
    path_y: jax.Array  # [N, S]


@pytree_dataclass
class Tree:
    """The explored trees of a batch: the D + 1 layers stacked (see `Layer`)."""

    scenario: jax.Array  # [D+1, N] int32
    pose: jax.Array  # [D+1, N, 3]
    ball: jax.Array  # [D+1, N, 2]
    props: jax.Array  # [D+1, N, P] bool
    elapsed: jax.Array  # [D+1, N]
    parent: jax.Array  # [D+1, N] int32
    action: jax.Array  # [D+1, N] int32
    valid: jax.Array  # [D+1, N] bool


TREE_FIELDS = tuple(f.name for f in dataclasses.fields(Tree))


@pytree_dataclass
class SearchResult:
    """B scenarios' answers and their explored trees."""

    tree: Tree
    found: jax.Array  # [B] bool
    exact: jax.Array  # [B] bool: nothing dropped (capacity or pool) could have given a shorter or faster plan
    pool_exact: jax.Array  # [B] bool: nothing dropped for lack of pool room could have (see `search`)
    depth: jax.Array  # [B] int32: actions in the plan; the deepest layer searched if none
    actions: jax.Array  # [B, D] int32, NO_ACTION past the plan
    poses: jax.Array  # [B, D+1, 3] predicted pose after each action (index 0: the start)
    ball: jax.Array  # [B, D+1, 2]
    props: jax.Array  # [B, D+1, P] bool
    elapsed: jax.Array  # [B, D+1]
    min_dropped_bound: jax.Array  # [B] int32: smallest depth-plus-bound dropped (capacity or pool); BIG if none
    min_dropped_seconds: jax.Array  # [B] the least bound on a plan's seconds among those dropped of that bound
    nodes_expanded: jax.Array  # [B] int32: nodes whose successors were generated
    nodes_generated: jax.Array  # [B] int32: successors that passed preconditions, effects and obstacles
