"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

The NAO model and scene (`nao/xmls`), its constants and leg inverse kinematics, the walk engine and the
kick in JAX (`nao/walk.py`, `nao/kick.py`, tuned parameters in `nao/walk_params.json` and
`nao/kick_params.json`), the motion controller that runs the planner's primitives (`nao/motion.py`),
runners for MuJoCo's C engine (`nao/c_engine.py`) and MJX batches (`nao/mjx_engine.py`), the Brax
environment (`nao/soccer.py`), the calibration of the planner's effect table (`nao/calibrate.py`,
shipped as the planner's `nao` table, `nao_plan/tables/nao.json`), the execution of plans in full physics with the monitor
(`nao/execute.py`: `execute`, `Monitor`, `Execution`), and the cross-entropy method that tuned the
motions (`cem.py`). It imports the planner's types; the planner never imports it.
"""

_EXECUTE = ("execute", "replay", "Monitor", "Execution", "Replay")


def __getattr__(name):
    # Imported on first use, so that importing the package loads no physics.
    if name in _EXECUTE:
        from nao_plan.envs.nao import execute as module

        return getattr(module, name)
    raise AttributeError(f"module 'nao_plan.envs' has no attribute {name!r}")


__all__ = list(_EXECUTE)
