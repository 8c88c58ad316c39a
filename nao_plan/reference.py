"""The paper's algorithm as it stands in its Fig. 2: recursive depth-limited search, deepened one level at a time.

Plain Python in float64 on the same model (effect table, schema, tolerances),
written apart from the vectorised search on purpose: it is the oracle of the
tests and the baseline of the benchmark.  No pruning but the model's own
(preconditions, effects, obstacles), so it visits every node of the tree up to
the optimal depth.  With a table's `Sequels` each action's effect is the one after
the action before it (the first: after the scenario's `previous`, standing by default).
A table whose robot aims its kicks (`EffectModel.kick_aim` 'target') has a kick's
direction and displacement in the frame facing from the ball to the target.  The
paper's two-way reading (`turn_towards`) applies a curve or a turn only towards the
side the geometry asks.
"""

from __future__ import annotations

import dataclasses
import math

from nao_plan import layered
from nao_plan.effects import EffectModel
from nao_plan.layered.table import path_poses
from nao_plan.propositions import Tolerances
from nao_plan.scenario import Scenario
from nao_plan.schema import ANY, Schema

PROPS = ("HaBall", "BallDir", "BallTarg")


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclasses.dataclass(frozen=True)
class State:
    pose: tuple[float, float, float]
    ball: tuple[float, float]
    props: dict  # proposition name -> bool
    elapsed: float
    row: int  # the sequels' row of the action that led here (the table's standing row at the start)


@dataclasses.dataclass(frozen=True)
class ReferencePlan:
    found: bool
    depth: int  # actions in the plan; the depth limit if none
    duration: float
    miss: float  # distance of the predicted ball from the target
    actions: tuple[str, ...]
    nodes: int  # nodes visited, over all the deepening iterations


class Reference:
    def __init__(self, effects: EffectModel, schema: Schema, tol: Tolerances = Tolerances(),
                 turn_towards: bool = False):
        """`turn_towards`: the paper's two-way reading (`nao_plan.effects.TURNING_TOWARDS`)."""
        self.effects, self.schema, self.tol, self.turn_towards = effects, schema, tol, turn_towards
        turning = [k in ("curve", "turn") for k in effects.kinds]
        self.turn_sides = [(1 if m > 0 else -1 if m < 0 else 0) if t else 0
                           for t, m in zip(turning, effects.mean[:, 2].tolist())]
        self.rows = [schema.row(k) for k in effects.kinds]
        # [R][A]: each action's mean, duration and path after each predecessor's row (one row without sequels).
        after = effects.after
        source = effects if after is None else after
        self.means = [effects.mean.tolist()] if after is None else after.mean.tolist()
        self.durations = [effects.duration.tolist()] if after is None else after.duration.tolist()
        self.kicks = [effects.kick.tolist()] if after is None else after.kick.tolist()  # travel, direction
        self.kick_sds = (source.kick_cov[..., 1, 1] ** 0.5).reshape(len(self.means), -1).tolist()
        self.paths = path_poses(self.means).tolist()

    def propositions(self, pose, ball, target) -> dict:
        t = self.tol
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = ball[0] - pose[0], ball[1] - pose[1]
        ahead, left = c * dx + s * dy, -s * dx + c * dy
        in_target = math.hypot(target[0] - ball[0], target[1] - ball[1]) <= t.target_radius
        aligned = abs(_wrap(pose[2] - math.atan2(target[1] - ball[1], target[0] - ball[0]))) <= t.heading
        return {"HaBall": t.kick_near <= ahead <= t.kick_far and abs(left) <= t.kick_half_width,
                "BallDir": in_target or aligned, "BallTarg": in_target}

    def successor(self, scenario: Scenario, state: State, a: int) -> State | None:
        """The state after action `a`, or None where the model forbids it."""
        row = self.rows[a]
        if any(state.props[p] != v for p, v in row.pre):
            return None
        if self.turn_towards and self.turn_sides[a] not in (0, self._side(scenario, state)):
            return None
        x, y, th = self._frame(scenario, state, a)
        kick = self.effects.kinds[a] == "kick"
        c, s = math.cos(th), math.sin(th)

        def moved(d):
            return (x + c * d[0] - s * d[1], y + s * d[0] + c * d[1], _wrap(th + d[2]))

        sequel = min(state.row, len(self.means) - 1)  # without sequels: the one row
        if not self._clear(scenario, state, a, (x, y, th)):
            return None
        pose = moved(self.means[sequel][a])
        ball = state.ball
        if kick:
            travel, offset = self.kicks[sequel][a]
            ball = self._kick(state.ball, th + offset, travel, scenario.target, self.kick_sds[sequel][a])
            if any(r > 0 and _segment_distance(state.ball, ball, (ox, oy)) <= r + self.tol.ball_radius
                   for ox, oy, r in scenario.obstacles):
                return None
        props = self.propositions(pose, ball, scenario.target)
        for p in PROPS:
            declared = dict(row.eff).get(p, state.props[p])  # absent: kept
            if declared is not ANY and props[p] != declared:
                return None
        return State(pose, ball, props, state.elapsed + self.durations[sequel][a],
                     self.effects.row(self.effects.names[a]))

    def _frame(self, scenario: Scenario, state: State, a: int) -> tuple[float, float, float]:
        """The frame action `a`'s effect is taken in from `state`: the robot's pose, facing from the ball to the
        target for the kick of a table whose robot aims its kicks."""
        x, y, th = state.pose
        to_target = (scenario.target[0] - state.ball[0], scenario.target[1] - state.ball[1])
        if self.effects.kinds[a] == "kick" and self.effects.kick_aim == "target" and to_target != (0.0, 0.0):
            th = math.atan2(to_target[1], to_target[0])
        return x, y, th

    def path_is_clear(self, scenario: Scenario, state: State, a: int) -> bool:
        """Whether action `a`'s path from `state` keeps off the obstacles and, for a walk, the ball (by
        `Tolerances.ball_clearance`; a walk that starts nearer may not come nearer)."""
        return self._clear(scenario, state, a, self._frame(scenario, state, a))

    def _clear(self, scenario: Scenario, state: State, a: int, frame: tuple[float, float, float]) -> bool:
        """`path_is_clear` with action `a`'s frame from `state` (`_frame`) given."""
        x, y, th = frame
        kick = self.effects.kinds[a] == "kick"
        c, s = math.cos(th), math.sin(th)
        sequel = min(state.row, len(self.means) - 1)  # without sequels: the one row
        points = [(x + c * px - s * py, y + s * px + c * py) for px, py, _ in self.paths[sequel][a]]
        for px, py in points:
            if any(r > 0 and math.hypot(px - ox, py - oy) <= r + self.tol.robot_radius
                   for ox, oy, r in scenario.obstacles):
                return False
        if not kick and self.tol.ball_clearance > 0:  # the walk keeps off the ball
            path = [(x, y)] + points
            gap = min(_segment_distance(p, q, state.ball) for p, q in zip(path, path[1:]))
            if gap < min(self.tol.ball_clearance, math.hypot(state.ball[0] - x, state.ball[1] - y)):
                return False
        return True

    def _side(self, scenario: Scenario, state: State) -> int:
        """Where the paper's two-way reading turns: left (+1) or right (-1) towards the centre of the disc of kick
        poses while outside it, towards the kick's direction inside it (left where straight ahead)."""
        (x, y, th), (bx, by), (tx, ty) = state.pose, state.ball, scenario.target
        gap = math.hypot(tx - bx, ty - by)
        ux, uy = ((tx - bx) / gap, (ty - by) / gap) if gap > 0 else (0.0, 0.0)
        kx, ky = bx - self.tol.kick_centre * ux - x, by - self.tol.kick_centre * uy - y
        wanted = (kx, ky) if math.hypot(kx, ky) > self.tol.kick_disc else (ux, uy)
        return 1 if math.cos(th) * wanted[1] - math.sin(th) * wanted[0] >= 0 else -1

    def _kick(self, ball, direction, distance, target, direction_sd):
        ux, uy = math.cos(direction), math.sin(direction)
        along = min(max((target[0] - ball[0]) * ux + (target[1] - ball[1]) * uy, 0.0), distance)
        closest = (ball[0] + along * ux, ball[1] + along * uy)
        if (math.hypot(closest[0] - target[0], closest[1] - target[1]) <= self.tol.target_radius
                and self._goal_probability(ball, direction, target, direction_sd) >= self.tol.goal_probability):
            return closest
        return (ball[0] + distance * ux, ball[1] + distance * uy)

    def _goal_probability(self, ball, direction, target, direction_sd) -> float:
        """P(|normal error of sd `direction_sd` + the bearing's offset| <= the target's half-angle)."""
        dx, dy = target[0] - ball[0], target[1] - ball[1]
        half = math.asin(min(self.tol.target_radius / max(math.hypot(dx, dy), 1e-9), 1.0))
        off = _wrap(math.atan2(dy, dx) - direction)
        if direction_sd == 0:
            return 1.0 if abs(off) < half else 0.5 if abs(off) == half else 0.0
        scale = 1.0 / (math.sqrt(2.0) * direction_sd)
        return 0.5 * (math.erf((half - off) * scale) - math.erf((-half - off) * scale))

    def root(self, scenario: Scenario, previous: str | None = None) -> State:
        """The start: `previous` the action the robot is doing (None: standing)."""
        pose = (scenario.robot[0], scenario.robot[1], _wrap(scenario.robot[2]))
        return State(pose, scenario.ball, self.propositions(pose, scenario.ball, scenario.target), 0.0,
                     self.effects.row(previous))

    def replay(self, scenario: Scenario, actions, previous: str | None = None) -> list[State] | None:
        """The states along a plan given by action names, or None if the model forbids a step."""
        states = [self.root(scenario, previous)]
        for name in actions:
            nxt = self.successor(scenario, states[-1], self.effects.index(name))
            if nxt is None:
                return None
            states.append(nxt)
        return states

    def plan(self, scenario: Scenario, max_depth: int, previous: str | None = None) -> ReferencePlan:
        """ITERATIVE-DEEPENING-SEARCH: depth-limited search for limits 0, 1, ..., max_depth."""
        nodes = 0
        root = self.root(scenario, previous)
        target = scenario.target

        def miss(state):
            return math.hypot(state.ball[0] - target[0], state.ball[1] - target[1])

        def depth_limited(state, limit, path):
            """The best goal at exactly `limit` actions below `state`: (time key, miss key, actions, elapsed, miss)
            or None."""
            nonlocal nodes
            nodes += 1
            if state.props["BallTarg"]:
                # The search's tie-break: time, then miss, at its resolution; then the first found.
                key = (round(state.elapsed / layered.TIE_SECONDS), round(miss(state) / layered.TIE_METRES))
                return key + (tuple(path), state.elapsed, miss(state))
            if limit == 0:
                return None
            best = None
            for a in range(self.effects.num_actions):
                nxt = self.successor(scenario, state, a)
                if nxt is None:
                    continue
                found = depth_limited(nxt, limit - 1, path + [self.effects.names[a]])
                if found is not None and (best is None or found[:2] < best[:2]):
                    best = found
            return best

        for limit in range(max_depth + 1):
            best = depth_limited(root, limit, [])
            if best is not None:
                return ReferencePlan(True, len(best[2]), best[3], best[4], best[2], nodes)
        return ReferencePlan(False, max_depth, math.inf, math.inf, (), nodes)


def _segment_distance(start, end, point) -> float:
    dx, dy = end[0] - start[0], end[1] - start[1]
    t = ((point[0] - start[0]) * dx + (point[1] - start[1]) * dy) / max(dx * dx + dy * dy, 1e-12)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(start[0] + t * dx - point[0], start[1] + t * dy - point[1])
