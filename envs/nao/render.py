"""A run rendered again from its recorded configurations: MuJoCo's off-screen renderer, frames to an animated GIF.

The renderer needs an OpenGL context (`MUJOCO_GL=egl` with libEGL, or `osmesa` with libOSMesa, on a machine without
a display); where none can be had, `render` raises `NoRenderer` with a line that says so.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np

from nao_plan.envs.nao import constants, model as nao_model

FRAME_TICKS = 5  # control ticks per frame: 10 frames a second


class NoRenderer(RuntimeError):
    """MuJoCo's off-screen renderer could not start (no OpenGL context)."""


_no_context: str | None = None  # why the renderer could not start, once it could not


def render(path, qpos: np.ndarray, ticks_per_frame: int = FRAME_TICKS, size=(360, 480)) -> Path:
    """The configurations `qpos` [T, nq] (one per control tick, as `Execution.qpos` holds them) as an animated GIF
    at `path`, a frame every `ticks_per_frame` ticks, seen by a camera that follows the torso."""
    from PIL import Image

    model = nao_model.load_model()
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq or not len(qpos):
        raise ValueError(f"qpos: must be [T, {model.nq}] with T >= 1 (got shape {qpos.shape})")
    global _no_context
    if _no_context is not None:  # a second try in the same process can abort it (GLFW), so it is not made
        raise NoRenderer(_no_context)
    try:
        with warnings.catch_warnings():  # GLFW warns of a missing display before it fails
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, *size)
    except Exception as err:  # the GL backends raise their own types
        _no_context = (f"MuJoCo's off-screen renderer found no OpenGL context ({type(err).__name__}); set "
                       "MUJOCO_GL=egl (with libEGL) or MUJOCO_GL=osmesa (with libOSMesa)")
        raise NoRenderer(_no_context) from None
    data, camera = mujoco.MjData(model), mujoco.MjvCamera()
    camera.distance, camera.elevation, camera.azimuth = 2.5, -25.0, 135.0
    frames = []
    with renderer:
        for q in qpos[::ticks_per_frame]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            camera.lookat[:] = (q[0], q[1], 0.2)
            renderer.update_scene(data, camera)
            frames.append(Image.fromarray(renderer.render()))
    path = Path(path)
    frames[0].save(path, save_all=True, append_images=frames[1:], loop=0,
                   duration=round(1000 * ticks_per_frame * constants.CONTROL_DT))
    return path
