"""Figures: the explored tree with the chosen plan (the paper's Fig. 8), sweep histograms, and a run in physics from
above (its Fig. 9)."""

from __future__ import annotations

import numpy as np

from nao_plan.scenario import Scenario


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


ARC_POINTS = 12  # points along each drawn edge
STRAIGHT_BEYOND = np.pi / 3  # rad: an edge whose chord leaves the heading this far or farther (a side or backward
# step) is drawn straight


def edge_paths(start, end):
    """The paths [E, ARC_POINTS, 2] from poses `start` [E, 3] (x, y, heading) to points `end` [E, 2]: the circular
    arc that leaves along the start's heading (the path of a curve walk at its constant turn rate; a straight walk's
    is a line), or a straight segment where the chord leaves the heading by `STRAIGHT_BEYOND` or more."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    chord = end - start[:, :2]
    length = np.hypot(chord[:, 0], chord[:, 1])
    off = np.remainder(np.arctan2(chord[:, 1], chord[:, 0]) - start[:, 2] + np.pi, 2 * np.pi) - np.pi
    arc = (np.abs(off) > 1e-6) & (np.abs(off) < STRAIGHT_BEYOND)
    s = np.linspace(0.0, 1.0, ARC_POINTS)
    line = start[:, None, :2] + s[None, :, None] * chord[:, None, :]
    # The arc turns by 2 * off along its length; its radius is length / (2 sin off).
    radius = np.where(arc, length / (2 * np.sin(np.where(arc, off, 1.0))), 0.0)
    heading = start[:, None, 2] + 2 * off[:, None] * s[None, :]
    curve = start[:, None, :2] + radius[:, None, None] * np.stack(
        [np.sin(heading) - np.sin(start[:, None, 2]), np.cos(start[:, None, 2]) - np.cos(heading)], axis=-1)
    return np.where(arc[:, None, None], curve, line)


def plot_tree(path, scenario: Scenario, result, action_names, title: str = "") -> None:
    """Every explored node as the path from its parent (an arc where the walk curves, `edge_paths`), the chosen plan
    on top (`result`: one `SearchResult`)."""
    from matplotlib.collections import LineCollection

    plt = _pyplot()
    tree = result.tree
    fig, ax = plt.subplots(figsize=(8, 6))
    segments = 0
    for d in range(1, tree.valid.shape[0]):
        valid = np.flatnonzero(tree.valid[d])
        if not len(valid):
            continue
        parents = tree.parent[d, valid]
        paths = edge_paths(tree.pose[d - 1, parents], tree.pose[d, valid, :2])
        ax.add_collection(LineCollection(paths, colors="0.75", linewidths=0.4, zorder=1))
        segments += len(valid)
    if bool(result.found):
        n = int(result.depth)
        poses = np.asarray(result.poses[: n + 1])
        plan_path = edge_paths(poses[:-1], poses[1:, :2]).reshape(-1, 2) if n else poses[:, :2]
        ax.plot(plan_path[:, 0], plan_path[:, 1], color="tab:red", lw=1.5, zorder=3, label="plan")
        ax.plot(poses[:, 0], poses[:, 1], "o", color="tab:red", ms=3, zorder=3)
        for k in range(n):
            ax.annotate(action_names[int(result.actions[k])], poses[k + 1, :2], fontsize=6, color="tab:red",
                        xytext=(3, 3), textcoords="offset points")
        ball = result.ball[n]
        ax.plot([scenario.ball[0], ball[0]], [scenario.ball[1], ball[1]], "--", color="tab:orange", lw=1,
                label="predicted ball path")
    x, y, th = scenario.robot
    ax.arrow(x, y, 0.3 * np.cos(th), 0.3 * np.sin(th), width=0.02, color="tab:blue", zorder=4)
    ax.plot(*scenario.ball, "o", color="tab:orange", ms=8, label="ball", zorder=4)
    ax.plot(*scenario.target, "x", color="k", ms=10, mew=2, label="target", zorder=4)
    for ox, oy, r in scenario.obstacles:
        ax.add_patch(plt.Circle((ox, oy), r, color="tab:purple", alpha=0.5))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"explored tree: {segments} nodes")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_sweep(path, variants: dict, title: str) -> None:
    """A sweep's success and plan length against the robot's distance from the ball and its angle around the ball
    (0 behind it on the kick line), a line per variant (`variants`: name -> `nao_plan.sweep.summarise`'s figures)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex="col")
    for name, v in variants.items():
        for col, key in enumerate(("by_distance", "by_angle")):
            edges = np.asarray(v[key]["edges"])
            centres = (edges[:-1] + edges[1:]) / 2
            for row, figure in enumerate(("solved_rate", "mean_actions")):
                values = np.array([np.nan if x is None else x for x in v[key][figure]], float)
                axes[row, col].plot(centres, values, "o-", label=name)
    axes[0, 0].set_ylabel("a plan found (share)")
    axes[1, 0].set_ylabel("actions in the plan (mean)")
    axes[1, 0].set_xlabel("robot's distance from the ball (m)")
    axes[1, 1].set_xlabel("robot's angle around the ball, 0 behind it on the kick line (rad)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_execution(path, scenario: Scenario, run, target_radius: float, title: str = "") -> None:
    """A run in physics from above (the paper's Fig. 9): the torso's and the ball's paths, the target's radius, and
    the first plan's predicted path and where each re-plan started (`run`: an `nao_plan.envs.Execution`; a run
    without plans, the reactive baseline's, shows the paths alone)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 6))
    if run.plans and run.plans[0].found:  # the first plan's predicted path, for the drift the monitor saw
        plan = run.plans[0]
        poses = np.array([plan.start] + [s.pose for s in plan.steps])
        predicted = edge_paths(poses[:-1], poses[1:, :2]).reshape(-1, 2)
        ax.plot(predicted[:, 0], predicted[:, 1], "--", color="tab:red", lw=1, label="first plan (predicted)")
    ax.plot(run.base[:, 0], run.base[:, 1], color="tab:blue", lw=1.2, label="robot (torso)")
    ax.plot(run.ball[:, 0], run.ball[:, 1], color="tab:orange", lw=1.2, label="ball")
    starts = np.array([p.start[:2] for p in run.plans[1:]]).reshape(-1, 2)
    if len(starts):
        ax.plot(starts[:, 0], starts[:, 1], "x", color="tab:red", ms=8, label="re-plan")
    ax.add_patch(plt.Circle(scenario.target, target_radius, fill=False, color="tab:green", label="target"))
    for x, y, r in scenario.obstacles:
        ax.add_patch(plt.Circle((x, y), r, color="0.5", alpha=0.5))
    ax.plot(*scenario.robot[:2], "o", color="tab:blue")
    ax.plot(*scenario.ball, "o", color="tab:orange")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
