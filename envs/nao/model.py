"""Loading the soccer scene in MuJoCo's C engine and in MJX (the same XML)."""

from __future__ import annotations

import mujoco

from nao_plan.envs.nao import constants


def load_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(constants.SCENE_XML))


def load_mjx_model(model: mujoco.MjModel | None = None):
    from mujoco import mjx

    return mjx.put_model(model if model is not None else load_model())


def joint_qpos_index(model: mujoco.MjModel, names=constants.JOINTS) -> list[int]:
    """qpos addresses of the named hinge joints."""
    return [int(model.jnt_qposadr[model.joint(n).id]) for n in names]
