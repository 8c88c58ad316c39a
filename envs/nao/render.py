"""A run rendered again from its recorded configurations: MuJoCo's off-screen renderer, frames to an animated GIF.

The renderer needs an OpenGL context (`MUJOCO_GL=egl` with libEGL, or `osmesa` with libOSMesa, on a machine without
a display); where none can be had, `render` raises `NoRenderer` with a line that says so.  It draws in a child
process: Mesa's software OpenGL (llvmpipe, what EGL gives on a machine without a GPU) loads an LLVM of its own
into the process beside the one XLA compiles with; in a child the two never meet, and a GL backend that aborts
kills only the child.  `Videos` keeps one child for many GIFs, drawing them while the caller goes on.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import warnings
from pathlib import Path

import mujoco
import numpy as np

from nao_plan.envs.nao import constants, model as nao_model

FRAME_TICKS = 5  # control ticks per frame: 10 frames a second
_ABORTED = "MuJoCo's off-screen renderer ended its process (the GL backend aborted)"


class NoRenderer(RuntimeError):
    """MuJoCo's off-screen renderer could not start (no OpenGL context)."""


class Videos:
    """Animated GIFs drawn one after another in one child process (see the module's docstring) while the caller goes
    on: `draw` hands a run over and returns at once, `written` waits for them all.  A context manager: the child
    ends with the block."""

    def __init__(self, ticks_per_frame: int = FRAME_TICKS, size=(360, 480)):
        self._settings = (ticks_per_frame, tuple(size))
        self._child = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
        self._jobs: list[tuple[Path, concurrent.futures.Future]] = []

    def __enter__(self) -> "Videos":
        return self

    def __exit__(self, *exc) -> None:
        self._child.shutdown(cancel_futures=True)

    def draw(self, path, qpos: np.ndarray) -> None:
        """The configurations `qpos` [T, nq] (one per control tick, as `Execution.qpos` holds them) as an animated GIF
        at `path`, a frame every `ticks_per_frame` ticks, seen by a camera that follows the torso."""
        qpos = np.asarray(qpos, np.float64)
        nq = nao_model.load_model().nq
        if qpos.ndim != 2 or qpos.shape[1] != nq or not len(qpos):
            raise ValueError(f"qpos: must be [T, {nq}] with T >= 1 (got shape {qpos.shape})")
        self._jobs.append((Path(path), self._child.submit(_draw, str(path), qpos, *self._settings)))

    def written(self) -> list[Path]:
        """The GIFs of every `draw` so far, in order, once all are written; `NoRenderer` where the renderer could not
        draw them (no OpenGL context, or the GL backend ended the child)."""
        for _, job in self._jobs:
            try:
                why = job.result()
            except concurrent.futures.process.BrokenProcessPool:
                why = _ABORTED
            if why is not None:
                raise NoRenderer(why)
        return [path for path, _ in self._jobs]


def render(path, qpos: np.ndarray, ticks_per_frame: int = FRAME_TICKS, size=(360, 480)) -> Path:
    """One run's GIF at `path` (`Videos.draw`), once it is written."""
    with Videos(ticks_per_frame, size) as videos:
        videos.draw(path, qpos)
        return videos.written()[0]


_failed: str | None = None  # in the child: why the renderer could not start (a second try aborted a process)


def _draw(path: str, qpos: np.ndarray, ticks_per_frame: int, size) -> str | None:
    """A GIF's drawing, in the child: None once the GIF is written, else why there is no OpenGL context."""
    global _failed
    from PIL import Image

    if _failed is not None:
        return _failed
    model = nao_model.load_model()
    try:
        with warnings.catch_warnings():  # GLFW warns of a missing display before it fails
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, *size)
    except Exception as err:  # the GL backends raise their own types
        _failed = (f"MuJoCo's off-screen renderer found no OpenGL context ({type(err).__name__}); set MUJOCO_GL=egl "
                   "(with libEGL) or MUJOCO_GL=osmesa (with libOSMesa)")
        return _failed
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
    frames[0].save(path, save_all=True, append_images=frames[1:], loop=0,
                   duration=round(1000 * ticks_per_frame * constants.CONTROL_DT))
    return None
