"""The table successor model: each node's pose composed with an effect table's mean displacement.

Microseconds a node, so that a plan fits into a 20 ms control cycle.  A table with `Sequels` gives each action's
effect after the node's last action (the root: the problem's `previous`, standing by default): a gather from the
action's [P] row of numbers, where a table without them gives the scan's step scalars.  Between the nodes' poses
the robot is taken to hold the constant twist that produces the mean displacement (the path the obstacles and the
ball's clearance are checked against).  A kick moves the robot by its displacement and sends the ball along its
reference direction plus the kick's direction offset, for its travel distance: the reference is the robot's
heading, or, for a table whose robot aims its kicks (`EffectModel.kick_aim` 'target'), the line from the ball to the
target, which is then the frame of the robot's displacement too; a ball whose path passes within the target's
radius, with `Tolerances.goal_probability` under the kick's direction spread, stops there.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import geometry, propositions
from nao_plan.effects import EffectModel, displacement_twist, twist_displacement
from nao_plan.propositions import Tolerances
from nao_plan.layered import cost_to_go
from nao_plan.layered.bound import Reach
from nao_plan.layered.rules import Rules, make_rules
from nao_plan.layered.types import Nodes, SearchOptions, Successors, pytree_dataclass
from nao_plan.schema import Schema

PATH_SAMPLES = 4  # points along each primitive's path checked against obstacles


@pytree_dataclass
class TableModel:
    """An effect table of A actions as device arrays, and the rules its successors are judged by.  [A, P, ...]: with
    `Sequels`, each action after each of P = A + 1 predecessors (the last: standing); [A, ...] without."""

    rules: Rules
    delta: jax.Array  # [A, (P,) 3] mean displacement in the robot frame
    turn_cs: jax.Array  # [A, (P,) 2] cosine and sine of each primitive's heading change
    kick_cs: jax.Array  # [A, (P,) 2] cosine and sine of each kick's direction offset
    duration: jax.Array  # [A, (P)] s
    kick_distance: jax.Array  # [A, (P)] m, each kick's ball travel
    kick_sd: jax.Array  # [A, (P)] rad, the spread of each kick's direction (`Tolerances.goal_probability`)
    path: jax.Array  # [A, (P,) S, 3] poses along the primitive, in the robot frame at its start
    # Static: a kick's direction and displacement are relative to the line from the ball to the target (the robot
    # aims during its approach), not to the heading.
    kick_aimed: bool = dataclasses.field(default=False, metadata=dict(static=True))

    walks_move_ball = False  # only a kick moves the ball (the search then reuses a node's ball terms for its walks)

    def action_inputs(self) -> dict:
        """Per-action numbers, [A] each (and [A, S] paths; [A, P] and [A, P, S] with sequels), scanned over by the
        search: each action's numbers are then scalars (rows) of the scan's step."""
        return dict(dx=self.delta[..., 0], dy=self.delta[..., 1], dth=self.delta[..., 2], turn_c=self.turn_cs[..., 0],
                    turn_s=self.turn_cs[..., 1], kick_c=self.kick_cs[..., 0], kick_s=self.kick_cs[..., 1],
                    kick_distance=self.kick_distance, kick_sd=self.kick_sd, duration=self.duration,
                    path_x=self.path[..., 0], path_y=self.path[..., 1])

    def successors(self, nodes: Nodes, act: dict, kick: bool, options: SearchOptions) -> Successors:
        """One action (`act`: its numbers from `action_inputs`) applied to every node; `kick`: the action is a kick
        (static)."""
        if act["dx"].ndim == 1:  # sequels: each node's row, by the action before it (none: standing, the last row)
            row = jnp.where(nodes.last < 0, act["dx"].shape[0] - 1, nodes.last)
            act = {k: v[row] for k, v in act.items()}
        x, y, c, s = nodes.x, nodes.y, nodes.cos, nodes.sin
        turn_c, turn_s = act["turn_c"], act["turn_s"]
        if kick and self.kick_aimed:
            # The frame of the aimed kick: the robot's position, facing from the ball to the target (its heading
            # where the ball lies on the target, which BallTarg has then reached already).
            distance, ux, uy = propositions.ball_to_target(nodes.ball_x, nodes.ball_y, nodes.target_x, nodes.target_y)
            c, s = jnp.where(distance > 0, ux, c), jnp.where(distance > 0, uy, s)
            heading_c, heading_s = c * turn_c - s * turn_s, s * turn_c + c * turn_s
            turn_c = nodes.cos * heading_c + nodes.sin * heading_s  # the heading change from the node's heading
            turn_s = nodes.cos * heading_s - nodes.sin * heading_c
            theta = jnp.arctan2(heading_s, heading_c)
        else:
            theta = geometry.wrap_near(nodes.theta + act["dth"])
            if self.kick_aimed:  # a walk's heading change per node, as the aimed kick's (one shape for both branches)
                turn_c, turn_s = (jnp.broadcast_to(v, x.shape) for v in (turn_c, turn_s))
        nx, ny = x + c * act["dx"] - s * act["dy"], y + s * act["dx"] + c * act["dy"]
        if kick:
            nbx, nby = propositions.kicked_ball(nodes.ball_x, nodes.ball_y, c * act["kick_c"] - s * act["kick_s"],
                                                s * act["kick_c"] + c * act["kick_s"], act["kick_distance"],
                                                nodes.target_x, nodes.target_y, options.tolerances, act["kick_sd"])
        else:
            nbx, nby = nodes.ball_x, nodes.ball_y
        px = x[:, None] + c[:, None] * act["path_x"] - s[:, None] * act["path_y"]  # [N, S]
        py = y[:, None] + s[:, None] * act["path_x"] + c[:, None] * act["path_y"]
        return Successors(x=nx, y=ny, theta=theta, turn_cos=turn_c, turn_sin=turn_s, ball_x=nbx, ball_y=nby,
                          done=jnp.ones_like(nodes.ha), duration=act["duration"], path_x=px, path_y=py)


def make_model(effects: EffectModel, schema: Schema, tolerances: Tolerances | None = None,
               turn_towards: bool = False) -> TableModel:
    """The table model of an effect table under a schema, built once per table and schema; with the `tolerances`
    it will be searched with, its bound has the table of `cost_to_go` too (built once per table, tolerances and
    reading: `turn_towards`, `SearchOptions.turn_towards`)."""
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    cos_sin = lambda angle: f32(np.stack([np.cos(angle), np.sin(angle)], -1))
    # [A, (P,) ...]: action-major, as the search scans the actions.
    source = effects if effects.after is None else effects.after
    mean, duration, kick, kick_cov = (np.asarray(getattr(source, f)) for f in ("mean", "duration", "kick", "kick_cov"))
    if effects.after is not None:
        mean, duration, kick, kick_cov = (np.swapaxes(v, 0, 1) for v in (mean, duration, kick, kick_cov))
    cost = None if tolerances is None else cost_to_go.of_table(effects, tolerances, turn_towards=turn_towards,
                                                               schema=schema)
    return TableModel(rules=make_rules(effects, schema, Reach.of_table(effects), cost), delta=f32(mean),
                      turn_cs=cos_sin(mean[..., 2]), kick_cs=cos_sin(kick[..., 1]), duration=f32(duration),
                      kick_distance=f32(kick[..., 0]), kick_sd=f32(np.sqrt(kick_cov[..., 1, 1])),
                      path=f32(path_poses(mean)), kick_aimed=effects.kick_aim == "target")


def path_poses(mean) -> np.ndarray:
    """[..., S, 3] intermediate poses of displacements [..., 3]: the constant twist that produces each, held for
    part of the time."""
    mean = np.asarray(mean, np.float64)
    fractions = np.arange(1, PATH_SAMPLES + 1) / PATH_SAMPLES
    flat = [[twist_displacement(*displacement_twist(d), f) for f in fractions] for d in mean.reshape(-1, 3)]
    return np.asarray(flat).reshape(mean.shape[:-1] + (PATH_SAMPLES, 3))
