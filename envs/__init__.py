"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

The NAO model and scene (`nao/xmls`), its constants and leg inverse kinematics, the walk engine and the
kick in JAX (`nao/walk.py`, `nao/kick.py`, tuned parameters in `nao/walk_params.json` and
`nao/kick_params.json`), runners for MuJoCo's C engine (`nao/c_engine.py`) and MJX batches
(`nao/mjx_engine.py`), the Brax environment (`nao/soccer.py`), and the cross-entropy method that tuned
the motions (`cem.py`). Still to come (issue 2): the approach to the kick spot, the calibration that
writes `nao_plan.EffectModel` tables, and the full-physics execution of plans. It imports the planner's types; the planner never imports it.
"""
