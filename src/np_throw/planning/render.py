"""``plan --video``: an offscreen MuJoCo rendering of the planned throw (MP4 or GIF).

Rendering needs an OpenGL context without a display: EGL (Mesa's software llvmpipe driver
is enough) or OSMesa. The backend is ``MUJOCO_GL`` when that is ``egl`` or ``osmesa``,
else EGL, then OSMesa. On Debian/Ubuntu: ``apt-get install libegl1 libgl1-mesa-dri``
(EGL) or ``libosmesa6`` (OSMesa); MP4 needs ``imageio-ffmpeg`` (a pip dependency that
ships ffmpeg), GIF only Pillow. Each frame poses the model at the commanded joint angles
and the simulated object pose and draws the basket at the target.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from np_throw.ur5e import ur_to_planar

BACKENDS = ("egl", "osmesa")
INSTALL_HINT = ("install an offscreen OpenGL driver: apt-get install libegl1 libgl1-mesa-dri (EGL) or "
                "libosmesa6 (OSMesa, with MUJOCO_GL=osmesa)")
BASKET_RGBA = np.array([0.1, 0.3, 0.9, 0.6], dtype=np.float32)
VIDEO_SUFFIXES = (".mp4", ".gif")  # what render_throw writes
WRITERS = {".mp4": (("imageio", "imageio_ffmpeg"), "MP4 needs imageio and imageio-ffmpeg (pip install imageio "
                    "imageio-ffmpeg), or write a .gif"),
           ".gif": (("PIL",), "GIF needs Pillow (pip install pillow)")}


class RenderError(RuntimeError):
    """No offscreen OpenGL context or no video writer; the message says what to install."""


def _context(width: int, height: int) -> Any:
    """An offscreen GL context, made current."""
    wanted = os.environ.get("MUJOCO_GL", "").lower()
    order = [wanted] if wanted in BACKENDS else list(BACKENDS)
    errors = []
    for name in order:
        try:
            mod = importlib.import_module(f"mujoco.{name}")
            ctx = mod.GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as err:  # noqa: BLE001 - every backend failure is reported together
            errors.append(f"{name}: {type(err).__name__}: {err}")
    raise RenderError("no offscreen OpenGL context (" + "; ".join(errors) + "); " + INSTALL_HINT)


def _add_box(scene: mujoco.MjvScene, pos: list[float], half: list[float], rgba: np.ndarray) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_BOX, np.asarray(half, dtype=np.float64),
                        np.asarray(pos, dtype=np.float64), np.eye(3).reshape(-1), rgba)
    scene.ngeom += 1


class Renderer:
    """Offscreen RGB frames of the throwing model from its side camera, with the basket drawn
    at the target; one GL context for all frames of models of the same shape (``close`` frees it)."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 360):
        self.model, self.data = model, mujoco.MjData(model)
        self.width, self.height = width, height
        model.vis.global_.offwidth, model.vis.global_.offheight = width, height
        self._ctx = _context(width, height)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=200)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = int(model.camera("side").id)
        self._opt = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)

    def render(self, model: mujoco.MjModel, data: mujoco.MjData, target: tuple[float, float] | np.ndarray,
               radius: float) -> np.ndarray:
        """The frame [H, W, 3] of ``data`` (its positions; kinematics are recomputed), with the
        basket of ``radius`` at ``target`` (r, z)."""
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)  # camera and light poses (not part of mj_kinematics)
        scene = self._scene
        mujoco.mjv_updateScene(model, data, self._opt, None, self._cam, int(mujoco.mjtCatBit.mjCAT_ALL), scene)
        r_t, z_t = float(target[0]), float(target[1])
        wall = 0.01
        for x in (r_t - radius, r_t + radius):  # basket walls up to the rim at the target height
            _add_box(scene, [x, 0.0, max(z_t, wall) / 2], [wall, 0.2, max(z_t, wall) / 2], BASKET_RGBA)
        _add_box(scene, [r_t, 0.0, wall], [radius, 0.2, wall], BASKET_RGBA)
        mujoco.mjr_render(self._rect, scene, self._con)
        rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.flipud(rgb).copy()

    def close(self) -> None:
        """Free the GL context."""
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


def frames(result: Any, fps: float = 30.0, width: int = 640, height: int = 360) -> list[np.ndarray]:
    """RGB frames [H, W, 3] of ``result.best`` (a :class:`~np_throw.planning.plan.PlanResult`) at ``fps``."""
    from np_throw.planning.geometry import ThrowGeometry

    c, plan, env = result.best, result.plan_cfg, result.env_cfg
    geom = ThrowGeometry(env, [])
    geom.set_object(float(c.obj[1]), float(c.obj[2]))
    model, data, idx = geom.model, geom.data, geom.idx
    renderer = Renderer(model, width, height)
    try:
        q = ur_to_planar(c.trajectory.q, plan)
        t_end = float(c.trajectory.time[-1])
        out = []
        for t in np.arange(0.0, t_end, 1.0 / fps):
            data.qpos[idx.arm_qpos] = [np.interp(t, c.trajectory.time, q[:, j]) for j in range(3)]
            data.qpos[idx.obj_qpos] = [np.interp(t, c.sim_time, c.obj_pose[:, j]) for j in range(3)]
            out.append(renderer.render(model, data, result.target, env.task.success_radius))
        return out
    finally:
        renderer.close()


def check_video(path: str | Path) -> Path:
    """``--video`` checked before anything is simulated: a ``.mp4`` or ``.gif`` name, its writer
    installed and an offscreen OpenGL context available; raises RenderError saying what is missing
    (the output path itself: ``np_throw.paths.check_output_file``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise RenderError(f"--video {path}: expected a file ending in {' or '.join(VIDEO_SUFFIXES)}")
    modules, hint = WRITERS[suffix]
    if any(importlib.util.find_spec(m) is None for m in modules):
        raise RenderError(f"--video {path}: {hint}")
    try:
        _context(16, 16).free()
    except RenderError as err:
        raise RenderError(f"--video {path}: {err}") from None
    return path


def render_throw(result: Any, path: str | Path, fps: float = 30.0, width: int = 640, height: int = 360) -> Path:
    """Write the throw to ``path``: ``.mp4`` (imageio-ffmpeg) or ``.gif`` (Pillow)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise RenderError(f"--video: expected a .mp4 or .gif path, got {path}")
    imgs = frames(result, fps, width, height)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        from PIL import Image

        pics = [Image.fromarray(f) for f in imgs]
        pics[0].save(path, save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0)
        return path
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise RenderError("MP4 needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg), "
                          "or write a .gif") from err
    try:
        with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=8) as w:
            for f in imgs:
                w.append_data(f)
    except Exception as err:  # noqa: BLE001 - the writer's backend errors vary
        raise RenderError(f"could not write {path} ({err}); pip install imageio-ffmpeg, or write a .gif") from err
    return path
