"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

So far: the NAO model and scene (`nao/xmls`), its constants and the leg inverse
kinematics.  Still to come (issue 2): the walk engine, the kick, the Brax
environment, the calibration that writes `nao_plan.EffectModel` tables, and the
full-physics execution of plans.  It imports the planner's types; the planner
never imports it.
"""
