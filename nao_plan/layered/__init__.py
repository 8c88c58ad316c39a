"""Layer-by-layer vectorised iterative deepening (the paper's Fig. 2 and Fig. 7), generic over the successor model.

Layer d of the tree is an array of nodes.  Layer d+1 is built in one vectorised step: a successor model applies
every action to every node of layer d, the rules (the schema's preconditions and effects, obstacles, the bound)
judge the successors, and the best are written into the next layer.  The first layer that holds a goal is the
optimal depth, exactly as iterative deepening finds it; among the goals of that layer the shortest elapsed time
wins, then the smallest predicted distance of the ball from the target (times to the millisecond and distances to
the millimetre, `TIE_SECONDS` and `TIE_METRES`), then the first in pool order (slot, then action), which is the
order of the action sequences.

Pruning that keeps optimality: preconditions and effects of the schema (the model's semantics); an admissible
bound on the actions still needed (`bound`), plus the planning-graph level of the node's propositions and, for the
table model, the walks a tabulated cost-to-go counts (`cost_to_go`); and,
optionally, duplicates (`Pruning.dedup_cell`): successors of a scenario in one layer whose pose falls in the
same grid cell with the same propositions and ball cell; the fastest, then earliest, is kept.

The batch shares one pool of node slots per layer, the nodes of each scenario side by side.  A scenario keeps at
most `capacity` nodes per layer and the batch at most `pool`, those of smallest depth-plus-bound first.  Dropping a
node can lose a plan only if its bound admits a plan no longer than the one returned; the search records the
smallest bound it dropped (and among those the smallest bound on a plan's seconds: at its threshold a scenario keeps
the fastest first), and `SearchResult.exact` says whether the answer is still provably optimal and
`SearchResult.pool_exact` whether the shared pool was what cut it.

The stages, one file each: `types` (problem, layer, successors, tree, result), `rules` (what judges a successor),
`bound`, `cost_to_go` (the tabulated part of the bound), `table` (the effect-table successor model), `expand`,
`select` (goals, capacity, compaction) and `loop`.
A successor model gives `action_inputs()` (a pytree with a leading axis of actions, scanned over) and
`successors(layer, target, inputs, kick, options)` (a `Successors` of one action for every node), holds its
`rules`, and says whether its walks may move the ball (`walks_move_ball`), as mctx's search takes a
`recurrent_fn`.  `search` is a pure function: jit it (with `depth`, `pool` and `options` static, and `capacity`
static or an array argument) where you call it.
"""

from nao_plan.layered.bound import Bound, Reach, actions_to_go, make_bound, seconds_to_go
from nao_plan.layered.cost_to_go import CostToGo
from nao_plan.layered.loop import Carry, advance, expand_and_select, result, root, search
from nao_plan.layered.rules import Rules, applicable, make_rules
from nao_plan.layered.table import TableModel, make_model
from nao_plan.layered.types import BIG, MAX_DEPTH, NO_ACTION, NO_PARENT, NO_SCENARIO, TIE_METRES, TIE_SECONDS, \
    Layer, Problem, Pruning, SearchOptions, SearchResult, Successors, Tree

__all__ = [
    "BIG", "Bound", "Carry", "CostToGo", "Layer", "MAX_DEPTH", "NO_ACTION", "NO_PARENT", "NO_SCENARIO", "Problem",
    "Pruning", "Reach",
    "Rules", "SearchOptions", "SearchResult", "Successors", "TIE_METRES", "TIE_SECONDS", "TableModel", "Tree",
    "actions_to_go", "advance", "applicable", "expand_and_select", "make_bound", "make_model", "make_rules", "result",
    "root", "search", "seconds_to_go",
]
