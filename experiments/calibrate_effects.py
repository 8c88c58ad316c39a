"""Calibrate the planner's effect table from physics: every primitive of an action set rolled out after every
predecessor in MuJoCo's C engine (`nao_plan.envs.nao.calibrate`), written in the `nao_plan.effects` format with
its sequels and provenance.

    python experiments/calibrate_effects.py [--actions full] [--rollouts 32] [--seed 0] [--out FILE]

Writes the table (default nao_plan/tables/nao.json, the planner's default table `nao`: `named_table("nao")`, the
command line's `--effects nao`) and experiments/results/calibrate_effects/effects.md: each primitive's
calibrated effect against the analytic table's, and what each walk does after each predecessor.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from nao_plan.effects import action_set, analytic_effects
from nao_plan.envs.nao import calibrate

OUT = Path(__file__).parent / "results" / "calibrate_effects"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--actions", default="full", help="an action set of nao_plan.effects.ACTION_SETS")
    ap.add_argument("--rollouts", type=int, default=32, help="rollouts per primitive and predecessor")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=calibrate.EFFECTS_FILE)
    args = ap.parse_args(argv)
    names = action_set(args.actions)

    effects, jobs, results = calibrate.calibrated_table(
        names, args.rollouts, args.seed, "experiments/calibrate_effects.py", provenance={"action_set": args.actions})
    provenance = dict(effects.provenance)
    by_name = {n: [r for j, r in zip(jobs, results) if j.name == n] for n in names}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    effects.save(args.out)

    analytic = analytic_effects(names)
    lines = [f"# Calibrated effects ({args.rollouts} rollouts per primitive and predecessor, MuJoCo C engine, "
             f"{provenance['machine']}, {provenance['date']}, {provenance['seconds']} s)", "",
             "Mean displacement over the primitive in the robot frame at its start, pooled over the predecessors "
             "(analytic table in brackets), its standard deviations, the fall rate and the duration; for the kick "
             "the ball's travel and direction from the line from the ball to the target it aimed at, and the "
             "robot's displacement in the frame facing along that line.", "",
             "| primitive | dx m | dy m | dtheta rad | sd (dx, dy, dtheta) | fall rate | duration s | ball m | "
             "ball dir rad |",
             "|---|---|---|---|---|---|---|---|---|"]
    for i, name in enumerate(names):
        m, a, sd = effects.mean[i], analytic.mean[i], np.sqrt(np.diag(effects.cov[i]))
        kick_cells = ["", ""]
        if effects.kinds[i] == "kick":
            ksd = np.sqrt(np.diag(effects.kick_cov[i]))
            missed = sum(r.get("missed", False) for r in by_name[name])
            kick_cells = [f"{effects.kick[i, 0]:.2f} ± {ksd[0]:.2f} ({analytic.kick[i, 0]:.1f}; {missed} missed)",
                          f"{effects.kick[i, 1]:+.3f} ± {ksd[1]:.3f}"]
        lines.append(f"| {name} | {m[0]:+.3f} ({a[0]:+.3f}) | {m[1]:+.3f} ({a[1]:+.3f}) | {m[2]:+.3f} ({a[2]:+.3f}) | "
                     f"{sd[0]:.3f}, {sd[1]:.3f}, {sd[2]:.3f} | {effects.fall_rate[i]:.0%} | "
                     f"{effects.duration[i]:.2f} ({analytic.duration[i]:.2f}) | " + " | ".join(kick_cells) + " |")
    preds = effects.predecessors()
    lines += ["", "## After each predecessor", "",
              "Each primitive's mean displacement after each predecessor, as `dx, dy, dtheta` (m, m, rad; the kick: "
              "its duration in s, approach included, and the ball's direction from the line to its target, mean ± "
              "sd). Rows: the primitive; columns: what came before it.", "",
              "| primitive | " + " | ".join(preds) + " |", "|---|" + "---|" * len(preds)]
    for i, name in enumerate(names):
        cells = []
        for pred in preds:
            r = effects.row(pred)
            m = effects.after.mean[r, i]
            ksd = np.sqrt(effects.after.kick_cov[r, i, 1, 1])
            cells.append(f"{effects.after.duration[r, i]:.2f} s, {effects.after.kick[r, i, 1]:+.2f} ± {ksd:.2f} rad"
                         if effects.kinds[i] == "kick" else f"{m[0]:+.2f}, {m[1]:+.2f}, {m[2]:+.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "effects.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
