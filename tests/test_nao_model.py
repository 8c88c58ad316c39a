"""The NAO model: the published figures, the leg kinematics against MuJoCo's, standing in physics, MJX vs C."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from nao_plan.envs.nao import constants, kinematics, model as nao_model

@pytest.fixture(scope="module")
def mj_model():
    return nao_model.load_model()


def test_joints_and_actuators_follow_the_facts(mj_model):
    hinges = [mj_model.joint(i).name for i in range(mj_model.njnt)
              if mj_model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert sorted(hinges) == sorted(constants.JOINTS) and len(hinges) == 22
    assert [mj_model.actuator(i).name for i in range(mj_model.nu)] == list(constants.JOINTS)
    deg = lambda name: tuple(round(math.degrees(v)) for v in mj_model.jnt_range[mj_model.joint(name).id])
    assert deg("LHipPitch") == (-25, 100) and deg("LKneePitch") == (-130, 1) and deg("LAnklePitch") == (-45, 75)
    assert deg("LHipRoll") == (-25, 45) and deg("RHipRoll") == (-45, 25) and deg("LHipYawPitch") == (-90, 1)
    assert deg("LShoulderRoll") == (-1, 95) and deg("RElbowRoll") == (-1, 90) and deg("HeadYaw") == (-120, 120)


def test_masses_and_ball(mj_model):
    torso = mj_model.body("torso").id
    assert math.isclose(mj_model.body_subtreemass[torso], constants.TOTAL_MASS, abs_tol=1e-3)
    ball = mj_model.geom("ball")
    assert math.isclose(mj_model.geom_size[ball.id][0], 0.042)
    assert math.isclose(mj_model.body_mass[ball.bodyid[0]], 0.026)


def test_only_the_contact_pairs_that_matter(mj_model):
    assert (mj_model.geom_contype == 0).all() and (mj_model.geom_conaffinity == 0).all()
    pairs = {frozenset((mj_model.geom(int(a)).name, mj_model.geom(int(b)).name))
             for a, b in zip(mj_model.pair_geom1, mj_model.pair_geom2)}
    assert pairs == {frozenset(p) for p in [("floor", "l_foot"), ("floor", "r_foot"), ("floor", "ball"),
                                            ("ball", "l_foot"), ("ball", "r_foot"), ("ball", "l_shank"),
                                            ("ball", "r_shank")]}


def test_a_rolled_ball_stops_like_a_ball_on_grass(mj_model):
    """Rolling friction stops the ball: 1 m/s rolls about 1.6 m (0.32 m/s^2). The ball's free joint must
    not take the robot's joint defaults (armature 0.01 would be 500 times its rotational inertia)."""

    dof = mj_model.jnt_dofadr[mj_model.joint("ball").id]
    assert np.all(mj_model.dof_armature[dof:dof + 6] == 0) and np.all(mj_model.dof_damping[dof:dof + 6] == 0)
    data = nao_model.standing_data(mj_model)
    adr = mj_model.jnt_qposadr[mj_model.joint("ball").id]
    data.qpos[adr:adr + 2] = (1.0, 0.0)
    data.qvel[dof], data.qvel[dof + 4] = 1.0, 1.0 / constants.BALL_RADIUS  # rolling along +x
    for _ in range(round(6.0 / mj_model.opt.timestep)):
        mujoco.mj_step(mj_model, data)
    assert abs(data.qvel[dof]) < 0.01
    assert 1.2 < data.qpos[adr] - 1.0 < 2.2


def _set_leg(m, d, side: str, angles):
    names = constants.LEFT_LEG if side == "l" else constants.RIGHT_LEG
    for name, value in zip(names, np.asarray(angles)):
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = value


@pytest.mark.parametrize("side", ["l", "r"])
def test_leg_ik_matches_mujoco_forward_kinematics(mj_model, side):
    """Ankle positions and foot yaws within reach (yaws toes-in, the way the hip yaw-pitch turns)."""
    rng = np.random.default_rng(0)
    d = mujoco.MjData(mj_model)
    targets = np.column_stack([rng.uniform(-0.08, 0.08, 200), rng.uniform(-0.06, 0.06, 200),
                               rng.uniform(-0.21, -0.14, 200)])
    targets = targets[np.linalg.norm(targets, axis=1) < constants.THIGH + constants.TIBIA - 0.005][:50]
    yaws = rng.uniform(0.0, 0.6, len(targets)) * (-1 if side == "l" else 1)
    angles = jax.vmap(lambda p, yaw: kinematics.leg_ik(p, yaw, side))(jnp.asarray(targets), jnp.asarray(yaws))
    for target, yaw, q in zip(targets, yaws, np.asarray(angles)):
        d.qpos[:] = mj_model.qpos0
        _set_leg(mj_model, d, side, q)
        mujoco.mj_kinematics(mj_model, d)
        hip = d.xpos[mj_model.body(f"{side}_hip1").id]
        ankle = d.xpos[mj_model.body(f"{side}_ankle").id]
        np.testing.assert_allclose(ankle - hip, target, atol=1e-5)
        foot = d.xmat[mj_model.body(f"{side}_foot").id].reshape(3, 3)
        turned = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        np.testing.assert_allclose(foot, turned, atol=1e-5)  # the sole flat, turned by the yaw
    # Beyond reach: the stretched leg along the same line, never NaN.
    far = np.asarray(kinematics.leg_ik(jnp.array([0.1, 0.05, -0.3])))
    assert np.all(np.isfinite(far))


def test_stands_for_ten_seconds_in_the_c_engine(mj_model):
    d = nao_model.standing_data(mj_model)
    z0 = d.qpos[2]
    for _ in range(int(10 / mj_model.opt.timestep)):
        mujoco.mj_step(mj_model, d)
    assert np.all(np.isfinite(d.qpos))
    up = d.xmat[mj_model.body("torso").id].reshape(3, 3)[:, 2]
    assert abs(d.qpos[2] - z0) < 0.02 and up[2] > math.cos(math.radians(5)), (d.qpos[:3], up)


# Slow for MJX's own compile: the fast selection compares the engines walking (test_soccer_env, test_physics_search).
@pytest.mark.slow
def test_mjx_matches_the_c_engine_while_standing(mj_model):
    """0.5 s from the same state: MJX and the C engine agree on the torso within 2 mm.

    The two engines differ in contact solving details (MJX's solver settings and float32 on a CPU), so
    the trajectories are not bit-equal; 2 mm over 0.5 s of settling is what an equal model must give.
    """
    from mujoco import mjx

    steps = 250
    d = nao_model.standing_data(mj_model)
    mx = mjx.put_model(mj_model)
    dx = mjx.put_data(mj_model, d)
    rollout = jax.jit(lambda dx: jax.lax.fori_loop(0, steps, lambda _, s: mjx.step(mx, s), dx))
    out = rollout(dx)
    for _ in range(steps):
        mujoco.mj_step(mj_model, d)
    assert np.all(np.isfinite(np.asarray(out.qpos)))
    np.testing.assert_allclose(np.asarray(out.qpos[:3]), d.qpos[:3], atol=2e-3)
