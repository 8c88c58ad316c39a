"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

The NAO model and scene (`nao/xmls`), its constants and leg inverse kinematics, the walk engine in JAX
(`nao/walk.py`, tuned parameters in `nao/walk_params.json`), runners for MuJoCo's C engine
(`nao/c_engine.py`) and MJX batches (`nao/mjx_engine.py`), and the Brax environment (`nao/soccer.py`).
Still to come (issue 2): the kick, the calibration that writes `nao_plan.EffectModel` tables, and the
full-physics execution of plans. It imports the planner's types; the planner never imports it.
"""
