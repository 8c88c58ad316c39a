"""nao_plan.envs: the physics side (MuJoCo / MJX through Brax).

It will hold the NAO model, the walk engine, the kick, the calibration that
writes `nao_plan.EffectModel` tables and the full-physics execution of plans
(issue 2).  It imports the planner's types; the planner never imports it.
Nothing is implemented here yet.
"""
