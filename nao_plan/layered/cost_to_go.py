"""A tabulated admissible bound: the fewest walking primitives, and their least time, from a pose to a kick pose,
over a grid of poses relative to the ball and the kick direction.

The robot's pose in the kick frame (origin at the ball, x axis from the ball to the target) is all that decides
how many walking primitives of a table still stand before a kick can start: the ball does not move while the
robot walks, and the kick needs the ball in the kick zone and the heading aligned.  Value iteration over a grid
of such poses (u, v, phi) counts them, and sums their durations.  To stay a lower bound for every pose of a cell,
not only its centre, each cell is a goal where any of its poses may be a kick pose, and a primitive takes a cell to
every cell its poses may reach: the successor of the centre, widened by the cell's half-diagonal plus the
primitive's chord times the cell's half-width in heading (the chord turns with the start heading).  A table with
`Sequels` gives a walk one displacement per predecessor: the iteration then runs over (row, cell), a row per
predecessor (the action that led to the node; standing), a walk taking a cell of row r by its displacement after r
to its own row, and the search looks a successor up in the row of the action that made it; a kick pose's seconds
are then the kick's after that row (or walking on to a quicker kick), not the shortest kick's.  The schema's rules
hold in the iteration too: a walk starts only from cells where some pose may meet its preconditions (the relaxed
schema walks straight only aligned with the kick direction and curves only off it, neither with the ball in the kick
zone) and lands only in cells where some pose may meet what it guarantees (a straight walk stays aligned).  The value
of a cell is then at most the fewest primitives (the least time) from any of its poses, so `lookup` never exceeds
the truth.

The geometric bound of `bound.actions_to_go` counts distance and turn apart; this table counts them together
(facing the ball before walking up, walking round it, aligning at the end), which is what separates a proven
answer from a truncated one with the full action set; and its seconds let the search prove that what it dropped
was no faster than what it found.  Off the grid `lookup` counts the kick alone (the geometric bound holds there).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import math
import os
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

try:
    import fcntl
except ImportError:  # not POSIX: processes that need the same table at once each build it
    fcntl = None

from nao_plan import geometry
from nao_plan.effects import EffectModel
from nao_plan.layered.types import MAX_DEPTH
from nao_plan.propositions import BALL_DIR, BALL_TARG, HA_BALL, NAMES, Tolerances
from nao_plan.schema import SET_FALSE, SET_TRUE, CompiledSchema, Schema

_EPS = 1e-4  # m, rad and s of slack for float32 arithmetic (the search's lookup, the tables' sums)


@dataclasses.dataclass(frozen=True)
class Grid:
    """The poses tabulated: a square of half-width `extent` around the ball, `cells` to a side, `headings` bins.

    Each walk's successors of a cell spread over the next heading bins, so the bins' width is slack that adds up along
    a plan: 2.5 degree bins (144) left the full set's searches half the nodes of 5 degree ones (2.06x the batch's
    scenarios/s on this project's CPU, 2.09x on an H200), the paper set's 14 % fewer (1.09x, 1.51x), for tables twice
    the size (the full set's 141 MB; `experiments/bound_resolution.py`, 2026-12-25)."""

    extent: float = 3.0  # m
    cells: int = 120
    headings: int = 144

    @property
    def cell(self) -> float:
        return 2 * self.extent / self.cells


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=("words", "seconds_unit", "kick_seconds", "row_of_action"),
                   meta_fields=("extent", "tolerances"))
@dataclasses.dataclass(frozen=True)
class CostToGo:
    """The tables: lower bounds on the walking primitives and their time before the kick, per cell, for a kick zone
    and heading tolerance (static: a search with other tolerances must not use it).

    Both bounds of a cell share one word, so that a lookup reads memory once: the tables outgrow a CPU's cache (the
    paper set's 11 rows took 54 MB as an int8 and a float32 table), and a second gather missed it again (a full
    layer's expansion 1.3x slower, 2026-12-23, this project's 2-core CPU)."""

    # [R, H, X, X] uint32: R rows, H heading bins from -pi, X cells from -extent (u, then v); in the high half the
    # walking primitives, in the low half the seconds in `seconds_unit`s rounded down (`pack`)
    words: jax.Array
    seconds_unit: jax.Array  # [] s, a power of two
    kick_seconds: jax.Array  # [] the shortest kick
    # [A] int32: the row of a node that an action led to (with sequels, the action's own; a kick's and standing's
    # the last row); without sequels one row, 0
    row_of_action: jax.Array
    extent: float  # m
    tolerances: Tolerances

    @property
    def steps(self) -> jax.Array:
        """[R, H, X, X] int32: the walking primitives still needed."""
        return (self.words >> _HALF).astype(jnp.int32)

    @property
    def seconds(self) -> jax.Array:
        """[R, H, X, X] float32: a lower bound on the walking time to a kick pose plus the kick's beyond the shortest
        (with sequels a kick's approach depends on the walk before it; the lookup adds `kick_seconds`)."""
        return (self.words & _LOW).astype(jnp.float32) * self.seconds_unit


_HALF, _LOW = 16, (1 << 16) - 1


def pack(steps: np.ndarray, seconds: np.ndarray) -> tuple[np.ndarray, float]:
    """The words of `CostToGo` for tables of `steps` (0 ... 2**16 - 1) and `seconds` (>= 0, inf where no kick pose
    is reached), and their seconds' unit: the least power of two in which the largest finite seconds take a code
    below the top one.  A code is its seconds rounded down (a lower bound still, lower by less than one unit: 0.24
    ms for the paper set); the top code stands for any seconds from its own on, inf among them."""
    finite = seconds[np.isfinite(seconds)]
    top = float(finite.max()) if finite.size else 0.0
    unit = 2.0 ** math.ceil(math.log2(max(top, 1e-3) / (_LOW - 1)))
    codes = np.where(np.isfinite(seconds), np.minimum(np.floor(seconds / unit), _LOW), _LOW).astype(np.uint32)
    return (np.asarray(steps, np.uint32) << _HALF) | codes, unit


def _widen(values, window: int, width: int):
    """[H, X, X] -> the least value over `window` cells either side in u and v (the grid's cells only) and over
    the `width` heading bins from each bin on (periodic)."""
    # The square's minimum as a minimum along u, then along v, each over shifted slices of the grid padded with inf:
    # the same values as one reduce_window over the square (a minimum is exact), 2 (2 w + 1) reads a cell instead of
    # (2 w + 1)^2.
    n = values.shape[1]
    padded = jnp.pad(values, ((0, 0), (window, window), (window, window)), constant_values=jnp.inf)
    along_u = functools.reduce(jnp.minimum, [padded[:, t:t + n, :] for t in range(2 * window + 1)])
    out = functools.reduce(jnp.minimum, [along_u[:, :, t:t + n] for t in range(2 * window + 1)])
    return functools.reduce(jnp.minimum, [jnp.roll(out, -shift, 0) for shift in range(width)])


def _iterate(walks: tuple, goal, allowed, landing, kick_extra, grid_arrays, shape, cap: int):
    """Value iteration from below over (row, cell): each iterate of a monotone Bellman operator started at 0 is a
    lower bound, so the tables are admissible wherever the loop stops; it stops when nothing changes (or after 4
    `cap` rounds).  `walks`: per walk (static window, width, successor row, duration, whether it guarantees a
    proposition) and its pairs' numbers [R]; `goal` [R, H, X, X]: the kick poses' cells; `allowed` [W, H, X, X]:
    where each walk may start; `landing` [W, H, X, X]: where its successors may meet its guarantees; `kick_extra` [R]:
    the seconds a kick from a node of each row takes beyond the shortest kick (a goal cell's seconds: that kick, or
    walking on to a quicker one)."""
    nh, n, _ = shape
    u, v, c, s, kick_centre, kick_disc, longest, top_speed, margin = grid_arrays
    cells = jnp.arange(n, dtype=jnp.int32)

    def successor(wide, dx, dy, lo, di, dj, reach, window):
        """Each cell's centre moved by (dx, dy) in its heading's frame: the `wide` values (padded by `margin` cells)
        of its cell, which in heading bin k lies `di[k]`, `dj[k]` cells away and `lo` bins on (cells off the grid
        take the nearest edge's), whether the window of `window` cells around it stays on the grid, and the off-grid
        bounds."""
        # A shifted [X, X] block per heading bin: slices of contiguous rows, where a gather per cell cost the
        # iteration twice its time (2026-12-24, this project's CPU: the full set's tables 86 s against 36 s).  Every
        # array of the iteration keeps its [H, X, X] shape: XLA's CPU code for these slices fused with a flattening
        # reshape ran about ten times slower than the slices alone (a throwaway benchmark, 2026-12-25).
        at = [jax.vmap(lambda k, a, b: jax.lax.dynamic_slice(values, ((k + lo) % nh, margin + a, margin + b),
                                                             (1, n, n))[0])(jnp.arange(nh), di, dj)
              for values in wide]
        i, j = cells[None, :, None] + di[:, None, None], cells[None, None, :] + dj[:, None, None]
        inside = (i >= window) & (i < n - window) & (j >= window) & (j < n - window)
        su, sv = u + c * dx - s * dy, v + s * dx + c * dy  # [H, X, X]
        gap = jnp.maximum(jnp.hypot(su + kick_centre, sv) - kick_disc - reach, 0.0)
        return at, inside, jnp.ceil(gap / longest - 1e-6), gap / top_speed

    def bellman(values):
        steps, seconds = values  # [R, H, X, X]
        best_steps, best_seconds = jnp.full_like(steps, jnp.inf), jnp.full_like(seconds, jnp.inf)
        pad = ((0, 0), (margin, margin), (margin, margin))
        for w, ((window, width, to_row, duration, guarantees), pairs) in enumerate(walks):
            landed = (lambda table: jnp.where(landing[w], table, jnp.inf)) if guarantees else (lambda table: table)
            wide = [jnp.pad(_widen(landed(table[to_row]), window, width), pad, mode="edge")
                    for table in (steps, seconds)]

            def one(best, pair):
                row, dx, dy, lo, di, dj, reach = pair
                (at_steps, at_seconds), inside, off_steps, off_seconds = successor(wide, dx, dy, lo, di, dj, reach,
                                                                                   window)
                new_steps = jnp.where(allowed[w], 1 + jnp.where(inside, at_steps, jnp.minimum(at_steps, off_steps)),
                                      jnp.inf)
                new_seconds = jnp.where(allowed[w], duration + jnp.where(inside, at_seconds,
                                                                         jnp.minimum(at_seconds, off_seconds)), jnp.inf)
                return (best[0].at[row].min(new_steps), best[1].at[row].min(new_seconds)), None

            (best_steps, best_seconds), _ = jax.lax.scan(one, (best_steps, best_seconds), pairs)
        return (jnp.where(goal, 0.0, jnp.minimum(best_steps, cap)),
                jnp.where(goal, jnp.minimum(kick_extra[:, None, None, None], best_seconds), best_seconds))

    def body(carry):
        values, _, rounds = carry
        updated = bellman(values)
        changed = jnp.any(updated[0] != values[0]) | jnp.any(updated[1] != values[1])
        return updated, changed, rounds + 1

    zeros = jnp.zeros(goal.shape, jnp.float32)
    (steps, seconds), _, _ = jax.lax.while_loop(lambda c: c[1] & (c[2] < 4 * cap), body,
                                                ((zeros, zeros), jnp.bool_(True), 0))
    return steps, seconds


def _propositions_possible(ahead, left, phi, spread, half_bin, tol: Tolerances) -> np.ndarray:
    """[P, 2, H, X, X] (`propositions.NAMES`; [p, 0]: may be false, [p, 1]: may be true): whether some pose of each cell
    may have each proposition false and true, the ball's coordinates in the robot frame (`ahead`, `left`) moving by at
    most `spread` within a cell and the heading `phi` [H] by `half_bin`.  Before the kick: the ball lies where it is,
    not in the target (a node whose ball is there needs no bound), so BallDir is the heading's alignment alone."""
    in_zone = lambda slack: ((ahead >= tol.kick_near - slack) & (ahead <= tol.kick_far + slack)
                             & (np.abs(left) <= tol.kick_half_width + slack))
    off = np.broadcast_to(np.abs(phi)[:, None, None], ahead.shape)
    may = {HA_BALL: (~in_zone(-spread), in_zone(spread)),
           BALL_DIR: (off + half_bin > tol.heading, off - half_bin <= tol.heading),
           BALL_TARG: (np.ones(ahead.shape, bool), np.zeros(ahead.shape, bool))}
    return np.stack([np.stack(may[p]) for p in range(len(NAMES))])


def _sides_possible(u, v, c, s, half_diagonal, half_bin, tol: Tolerances):
    """Whether some pose of each cell (centre (u, v), heading (c, s); [H, X, X]) may be asked to turn left, and
    whether right (`rules.towards_side` in the kick frame: the ball at the origin, the target along +u), with the
    cell's half-diagonal and half heading bin as slack."""
    kx, ky = -tol.kick_centre - u, -v  # from the pose to the centre of the disc of kick poses
    distance = np.hypot(kx, ky)
    margin = half_diagonal + (distance + half_diagonal) * half_bin + _EPS  # how far the cross product may move
    cross = c * ky - s * kx
    outside_left, outside_right = cross + margin >= 0, cross - margin < 0
    inside_left, inside_right = -s + half_bin + _EPS >= 0, -s - half_bin - _EPS < 0  # towards the kick direction
    may_be_outside, may_be_inside = distance + half_diagonal > tol.kick_disc, distance - half_diagonal <= tol.kick_disc
    left = (may_be_outside & outside_left) | (may_be_inside & inside_left)
    right = (may_be_outside & outside_right) | (may_be_inside & inside_right)
    return left, right


def build(displacements: np.ndarray, durations: np.ndarray, kick_seconds, tolerances: Tolerances,
          grid: Grid = Grid(), successor_rows=None, turn_sides=None, preconditions=None,
          guarantees=None) -> CostToGo:
    """The tables for walking primitives of these mean `displacements` [W, R, 3] (dx, dy, dtheta in the robot frame
    at the start; walk w after a node of row r, R rows: one per predecessor with sequels, else one) and `durations`
    [W] s, walk w leading to row `successor_rows[w]` (default all 0), and a kick of at least `kick_seconds` s from a
    node of each row ([R], or one for all: with sequels a kick's approach depends on the walk before it) that needs
    the ball in the zone of `tolerances` and the heading aligned: [R, H, X, X], a row's value the bound from a node
    of that row.  `turn_sides` [W] (`EffectModel.turn_sides`; None: every walk anywhere): the two-way reading,
    a walk that turns to a side counted only from cells where some pose may be asked to turn that way.
    `preconditions` and `guarantees` [W, P] (`schema_codes`; None: none): the value each proposition must have
    before each walk and the value its successor must have (-1: any), a walk counted only from cells where some
    pose may meet its preconditions and only to cells where some pose may meet its guarantees."""
    tol, h, n, nh = tolerances, grid.cell, grid.cells, grid.headings
    dh = 2 * math.pi / nh
    cap = MAX_DEPTH + 1  # "more than the deepest search"
    centre = -grid.extent + (np.arange(n) + 0.5) * h
    phi = -math.pi + (np.arange(nh) + 0.5) * dh
    u, v = centre[None, :, None], centre[None, None, :]  # [1, X, 1], [1, 1, X]
    c, s = np.cos(phi)[:, None, None], np.sin(phi)[:, None, None]  # [H, 1, 1]
    # Any pose of a cell lies within `half_diagonal` of its centre and `half_bin` of its heading (the lookup's
    # float32 slack included); the ball's coordinates in the robot frame then move by at most `spread`.
    half_diagonal, half_bin = h / math.sqrt(2) + _EPS, dh / 2 + _EPS + geometry.ATAN2_ERROR
    spread = half_diagonal + (np.hypot(u, v) + half_diagonal) * half_bin
    ahead, left = -(c * u + s * v), s * u - c * v
    may_turn = _sides_possible(u, v, c, s, half_diagonal, half_bin, tol)
    may = _propositions_possible(ahead, left, phi, spread, half_bin, tol)
    goal = may[HA_BALL, 1] & may[BALL_DIR, 1]  # the kick's preconditions
    codes = lambda given: np.full((len(displacements), len(may)), -1) if given is None else np.asarray(given, int)
    pre, guaranteed = codes(preconditions), codes(guarantees)

    # For each pair (row, walk): the successor of a cell's centre, the window around it that the successors of the
    # cell's poses may reach (one window per walk, the widest of its rows), and bounds for successors off the grid:
    # the distance to the disc of kick poses over the longest step (as `bound.actions_to_go` counts it) and over the
    # top speed.  The window takes a millimetre more (the slack of successor cells once computed in float32).
    walks = np.asarray(displacements, np.float64)  # [W, R, 3]
    durations = np.asarray(durations, np.float64)
    rows = walks.shape[1]
    successor_rows = np.zeros(len(walks), int) if successor_rows is None else np.asarray(successor_rows, int)
    length = np.hypot(walks[..., 0], walks[..., 1])  # [W, R]
    longest, top_speed = max(float(length.max()), 1e-6), max(float((length.max(1) / durations).max()), 1e-6)
    reach = half_diagonal + length * 2 * math.sin(half_bin / 2)  # [W, R]
    lo = np.floor((-half_bin + walks[..., 2]) / dh + 0.5).astype(np.int32)
    # The heading bins a pair's successors may fall in: k + lo ... k + lo + width - 1 for every bin k.
    width = (np.floor((half_bin + walks[..., 2]) / dh + 0.5).astype(np.int32) - lo + 1).max(1)
    window = np.ceil((reach.max(1) + 1e-3) / h).astype(int)
    # The cell of a centre's successor lies a whole number of cells away, the same for every cell of a heading bin:
    # centres sit at (i + 1/2) h - extent, so a move by d reaches cell i + floor(1/2 + d / h).  [W, R, H] each.
    du = c[:, 0, 0] * walks[..., 0:1] - s[:, 0, 0] * walks[..., 1:2]
    dv = s[:, 0, 0] * walks[..., 0:1] + c[:, 0, 0] * walks[..., 1:2]
    di, dj = np.floor(0.5 + du / h).astype(np.int32), np.floor(0.5 + dv / h).astype(np.int32)
    margin = int(max(np.abs(di).max(), np.abs(dj).max()))
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    per_walk = tuple(
        ((int(window[w]), int(width[w]), int(successor_rows[w]), float(durations[w]), bool((guaranteed[w] >= 0).any())),
         (jnp.arange(rows, dtype=jnp.int32), f32(walks[w, :, 0]), f32(walks[w, :, 1]), jnp.asarray(lo[w]),
          jnp.asarray(di[w]), jnp.asarray(dj[w]), f32(reach[w])))
        for w in range(len(walks)))
    grid_arrays = (f32(u), f32(v), f32(c), f32(s), float(tol.kick_centre), float(tol.kick_disc), longest, top_speed,
                   margin)
    sides = np.zeros(len(walks), int) if turn_sides is None else np.asarray(turn_sides, int)
    possible = lambda values: functools.reduce(np.logical_and, [may[p, value] for p, value in enumerate(values)
                                                                if value >= 0], np.ones(goal.shape, bool))
    allowed = np.stack([(True if side == 0 else may_turn[0 if side > 0 else 1]) & possible(pre[w])
                        for w, side in enumerate(sides)])
    # Where each walk's successors may land: cells that may meet its guarantees.
    landing = np.stack([possible(values) for values in guaranteed])
    goal = jnp.asarray(np.broadcast_to(goal, (rows,) + goal.shape))
    # Compiled with XLA's optimisations whatever XLA_FLAGS say (the tests turn them off to compile faster): a
    # one-off numerical precomputation, four times slower without them.
    statics, pairs = tuple(w for w, _ in per_walk), tuple(p for _, p in per_walk)
    # The table's seconds hold a kick's beyond the shortest, which the lookup adds (off the grid: the kick alone).
    kicks = np.broadcast_to(np.asarray(kick_seconds, np.float64), (rows,))
    kick_extra = f32(kicks - kicks.min())
    run = lambda pairs, goal, allowed, landing, kick_extra: _iterate(
        tuple(zip(statics, pairs)), goal, allowed, landing, kick_extra, grid_arrays, (nh, n, n), cap)
    allowed, landing = jnp.asarray(allowed), jnp.asarray(landing)
    steps, seconds = jax.jit(run).lower(pairs, goal, allowed, landing, kick_extra).compile(
        {"xla_backend_optimization_level": 3})(pairs, goal, allowed, landing, kick_extra)
    steps, seconds = np.asarray(steps).reshape(rows, nh, n, n), np.asarray(seconds).reshape(rows, nh, n, n)
    # _EPS s less: the float32 sums of the iteration may round up by a few ulp.
    words, unit = pack(steps, np.maximum(seconds - _EPS, 0))
    return CostToGo(words=jnp.asarray(words), seconds_unit=jnp.float32(unit),
                    kick_seconds=jnp.float32(kicks.min() - _EPS), row_of_action=jnp.zeros(0, jnp.int32),
                    extent=float(grid.extent), tolerances=tolerances)


def of_table(effects: EffectModel, tolerances: Tolerances, grid: Grid = Grid(), turn_towards: bool = False, *,
             schema: Schema) -> CostToGo | None:
    """`build` for an effect table's walking primitives (with sequels, after each predecessor: a row per
    predecessor) and its shortest kick after each (None if it has no walk), read two-way if `turn_towards`
    (`SearchOptions.turn_towards`), each walk under `schema`'s preconditions and guarantees, cached in the process
    and in `cache_dir()`: planners of one table, schema, tolerances and reading share it (seconds to build: with
    sequels 10 s for the paper set read two-way and 36 s for the full set on this project's 2-core CPU,
    2026-12-24)."""
    walking = np.array([k != "kick" for k in effects.kinds])
    if not walking.any():
        return None
    means = effects.means()[walking]  # [W, R, 3]
    walks = np.concatenate([means, np.broadcast_to(effects.duration[walking, None, None], means.shape[:2] + (1,))], 2)
    # The shortest kick from a node of each row: [R] (one row without sequels).
    kicks = (effects.duration[~walking].min(keepdims=True) if effects.after is None
             else effects.after.duration[:, ~walking].min(1))
    # A node's row: without sequels the one row; with them its action's (`EffectModel.row`: a kick's is standing's).
    rows = np.array([0 if effects.after is None else effects.row(n) for n in effects.names], np.int32)
    sides = effects.turn_sides()[walking] if turn_towards else np.zeros(int(walking.sum()), np.int32)
    pre, guaranteed = (np.ascontiguousarray(codes[walking], np.int32)
                       for codes in schema_codes(schema.compile(effects)))
    table = _cached(walks.tobytes(), walks.shape, rows[walking].tobytes(), sides.tobytes(),
                    np.asarray(kicks, np.float64).tobytes(), pre.tobytes(), guaranteed.tobytes(), tolerances, grid)
    return dataclasses.replace(table, row_of_action=jnp.asarray(rows))


def schema_codes(compiled: CompiledSchema) -> tuple[np.ndarray, np.ndarray]:
    """[A, P] each (-1: any, 0: false, 1: true): the value each action needs of each proposition before it, and the
    value it guarantees after it (`build`'s `preconditions` and `guarantees`).  A kept value (the frame axiom) ties a
    successor to its node's value, which a cell may hold either way: counted as any, the table stays a bound."""
    pre = np.where(compiled.pre_mask, compiled.pre_value.astype(int), -1)
    guaranteed = np.select([compiled.eff_code == SET_TRUE, compiled.eff_code == SET_FALSE], [1, 0], -1)
    return pre, guaranteed


def cache_dir() -> Path | None:
    """Where built tables are kept between processes: $NAO_PLAN_CACHE (empty: nowhere), else
    $XDG_CACHE_HOME/nao_plan or ~/.cache/nao_plan."""
    if "NAO_PLAN_CACHE" in os.environ:
        return Path(os.environ["NAO_PLAN_CACHE"]) if os.environ["NAO_PLAN_CACHE"] else None
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "nao_plan"


@functools.lru_cache(maxsize=8)
def _cached(data: bytes, shape, successor_rows: bytes, turn_sides: bytes, kick_seconds: bytes, preconditions: bytes,
            guarantees: bytes, tolerances: Tolerances, grid: Grid) -> CostToGo:
    walks = np.frombuffer(data, np.float64).reshape(shape)  # [W, R, 4]: displacements and durations
    rows, sides = np.frombuffer(successor_rows, np.int32), np.frombuffer(turn_sides, np.int32)
    kicks = np.frombuffer(kick_seconds, np.float64)  # [R] or [1]
    pre, guaranteed = (np.frombuffer(codes, np.int32).reshape(shape[0], -1) for codes in (preconditions, guarantees))
    # The key holds this module's source: a table built by other code is never read back.
    key = hashlib.sha256(b"".join([data, successor_rows, turn_sides, kick_seconds, preconditions, guarantees,
                                   repr((shape, tolerances, grid)).encode(),
                                   Path(__file__).read_bytes()])).hexdigest()[:32]
    folder = cache_dir()
    path = None if folder is None else folder / f"cost_to_go_{key}.npz"
    saved = _load(path, tolerances, grid)
    if saved is not None:
        return saved
    if folder is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            pass  # a read-only home: built, and kept in this process only
    with _building(path):
        # Another process may have built it while this one waited for the lock.
        saved = _load(path, tolerances, grid)
        if saved is not None:
            return saved
        table = build(walks[..., :3], walks[:, 0, 3], kicks, tolerances, grid, rows, sides, pre, guaranteed)
        if path is not None:
            try:
                # Written aside and renamed: a process that does not wait for the lock never reads half a file.
                with tempfile.NamedTemporaryFile(dir=folder, suffix=".npz", delete=False) as f:
                    np.savez(f, words=np.asarray(table.words), seconds_unit=np.asarray(table.seconds_unit),
                             kick_seconds=np.asarray(table.kick_seconds))
                os.replace(f.name, path)
            except OSError:
                pass  # not written (a read-only home, a full disk): the table is kept in this process only
    return table


def _load(path: Path | None, tolerances: Tolerances, grid: Grid) -> CostToGo | None:
    """The table saved at `path`; None where there is none, or it cannot be read (a partial copy, say: then it is
    built again and rewritten)."""
    if path is None or not path.exists():
        return None
    try:
        with np.load(path) as saved:
            return CostToGo(words=jnp.asarray(saved["words"]), seconds_unit=jnp.float32(saved["seconds_unit"]),
                            kick_seconds=jnp.float32(saved["kick_seconds"]), row_of_action=jnp.zeros(0, jnp.int32),
                            extent=float(grid.extent), tolerances=tolerances)
    except (OSError, KeyError, ValueError):
        return None


@contextlib.contextmanager
def _building(path: Path | None):
    """Held while this process builds the table for `path`: processes that need the same table at once (a sweep's,
    test workers) build it once, the others waiting for its file, where each built it before (the full set's: 36 s
    on this project's 2-core CPU).  Where no lock can be taken (no cache, a read-only folder, no `fcntl`), nothing
    is held."""
    lock = None
    if path is not None and fcntl is not None:
        try:
            lock = open(path.with_suffix(".lock"), "a")
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError:
            if lock is not None:
                lock.close()
            lock = None
    try:
        yield
    finally:
        if lock is not None:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()


def lookup(table: CostToGo, x, y, c, s, bx, by, ux, uy, row=None):
    """The tables' bounds for the robot at (x, y) heading (c, s), the ball at (bx, by) and (ux, uy) the unit vector
    from the ball to the target, the node in `row` (`CostToGo.row_of_action` of the action that led to it; None:
    the last row, standing): the actions (int32) and the seconds (float32) still needed, kick included; the kick
    alone off the grid."""
    rows, nh, n = table.words.shape[0], table.words.shape[1], table.words.shape[2]
    row = rows - 1 if row is None else row
    dx, dy = x - bx, y - by
    u, v = dx * ux + dy * uy, -dx * uy + dy * ux
    phi = geometry.atan2_fast(s * ux - c * uy, c * ux + s * uy)
    inv_cell = n / (2 * table.extent)
    i = jnp.floor((u + table.extent) * inv_cell).astype(jnp.int32)
    j = jnp.floor((v + table.extent) * inv_cell).astype(jnp.int32)
    k = jnp.floor((phi + jnp.pi) * (nh / (2 * jnp.pi))).astype(jnp.int32)
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    flat = ((row * nh + jnp.clip(k, 0, nh - 1)) * n + jnp.clip(i, 0, n - 1)) * n + jnp.clip(j, 0, n - 1)
    word = table.words.reshape(-1)[flat]
    steps = jnp.where(inside, (word >> _HALF).astype(jnp.int32), 0)
    seconds = jnp.where(inside, (word & _LOW).astype(jnp.float32) * table.seconds_unit, 0.0)
    return steps + 1, seconds + table.kick_seconds
