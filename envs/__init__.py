"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

The NAO model and scene (`nao/xmls`), its constants and leg inverse kinematics, the walk engine and the
kick in JAX (`nao/walk.py`, `nao/kick.py`, tuned parameters in `nao/walk_params.json` and
`nao/kick_params.json`), the motion controller that runs the planner's primitives (`nao/motion.py`),
runners for MuJoCo's C engine (`nao/c_engine.py`) and MJX batches (`nao/mjx_engine.py`), the Brax
environment (`nao/soccer.py`), the calibration of the planner's effect table (`nao/calibrate.py`,
shipped as the planner's `nao` table, `nao_plan/tables/nao.json`), the execution of plans in full physics with the monitor
(`nao/execute.py`: `execute`, `Monitor`, `Execution`), a batch of plans run open loop at once in the C engine or MJX
(`nao/batch_replay.py`: `replay_batch`, `BatchReplay`), the reactive behaviour RoboCup teams use instead of a
planner and its comparison with the planner's executions (`nao/reactive.py`: `run_reactive`, `ReactiveParams`;
`nao/comparison.py`: `compare`), and the cross-entropy method that tuned the motions (`cem.py`). It imports the
planner's types; the planner never imports it.
"""

# Imported on first use, so that importing the package loads no physics: name -> (module, its name there).
_LAZY = {"execute": ("execute", "execute"), "replay": ("execute", "replay"), "Monitor": ("execute", "Monitor"),
         "Execution": ("execute", "Execution"), "Replay": ("execute", "Replay"),
         "replay_batch": ("batch_replay", "replay_batch"), "BatchReplay": ("batch_replay", "BatchReplay"),
         "run_reactive": ("reactive", "run"), "ReactiveParams": ("reactive", "ReactiveParams"),
         "compare": ("comparison", "compare")}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attribute = _LAZY[name]
        return getattr(importlib.import_module(f"nao_plan.envs.nao.{module}"), attribute)
    raise AttributeError(f"module 'nao_plan.envs' has no attribute {name!r}")


__all__ = list(_LAZY)
