"""MuJoCo's OpenGL renderer, and which backend draws. MuJoCo fixes its GL backend from ``MUJOCO_GL`` when it is
imported, so GL frames are drawn by a short-lived worker interpreter with that variable set (:func:`_run_gl`: the
model as ``.mjb`` and the job as ``.npz`` in a temporary folder; a GL driver that crashes then costs a fallback,
not the caller's process). :func:`probe_backend` checks once per process that a backend draws a non-blank image;
:func:`backend_order` is the order ``backend="auto"`` tries (``$JAXSKILL_RENDER_BACKEND`` alone if set, else
``$MUJOCO_GL`` if it names a GL backend, then ``egl``, ``osmesa``, ``matplotlib``); :func:`ffmpeg_path` finds the
encoder that MP4 files need.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["BACKENDS", "GL_BACKENDS", "ENV_VAR", "probe_backend", "backend_order", "ffmpeg_path"]

GL_BACKENDS = ("egl", "osmesa")
BACKENDS = GL_BACKENDS + ("matplotlib",)
ENV_VAR = "JAXSKILL_RENDER_BACKEND"

# mujoco's compiled bindings (MjModel, mj_*) ship no type stubs: pyright sees only the package's Python parts,
# hence the per-line `pyright: ignore[reportAttributeAccessIssue]` on them below.


# Runs in a fresh interpreter with MUJOCO_GL set; only mujoco and numpy, so it starts quickly.
_GL_WORKER = r"""
import sys
import numpy as np
import mujoco
job = np.load(sys.argv[1])
m = mujoco.MjModel.from_binary_path(sys.argv[2])
h, w = int(job["height"]), int(job["width"])
m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
d = mujoco.MjData(m)
r = mujoco.Renderer(m, h, w)
cam = mujoco.MjvCamera()
cam.type = mujoco.mjtCamera.mjCAMERA_FREE
cam.lookat[:] = job["lookat"]
cam.distance, cam.azimuth, cam.elevation = (float(v) for v in job["view"])
target, trace, cursor = job["target"], job["trace"], job["cursor"]
eye = np.eye(3).ravel()
m.vis.headlight.ambient[:] = 0.35
m.vis.headlight.diffuse[:] = 0.65

def strip(scene, pts, rgba, width):
    for a, b in zip(pts[:-1], pts[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), eye, rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
        scene.ngeom += 1

frames = np.empty((len(job["qpos"]), h, w, 3), np.uint8)
for i, q in enumerate(job["qpos"]):
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    r.update_scene(d, camera=cam)
    for row in job["backdrop"]:
        if r.scene.ngeom < r.scene.maxgeom:
            mujoco.mjv_initGeom(r.scene.geoms[r.scene.ngeom], int(row[0]), row[1:4], row[4:7], row[7:16],
                                row[16:20].astype(np.float32))
            r.scene.ngeom += 1
    if len(target) > 1:
        strip(r.scene, target, np.array([0.1, 0.1, 0.1, 1.0], np.float32), 2.0)
    if len(trace) > 1 and cursor[i] > 0:
        strip(r.scene, trace[: cursor[i] + 1], np.array([0.1, 0.35, 0.9, 1.0], np.float32), 3.0)
    frames[i] = r.render()
r.close()
np.save(sys.argv[3], frames)
"""

_PROBE_XML = """<mujoco><worldbody><light pos="0 0 2"/>
<geom type="box" size="0.1 0.1 0.1" rgba="1 0 0 1"/></worldbody></mujoco>"""


def _gl_env(backend: str) -> dict:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    if backend == "osmesa":
        env.pop("DISPLAY", None)
    return env


def _run_gl(backend, m, qpos, width, height, lookat, view, target, trace, cursor, backdrop=None, timeout=None):
    """Draw the frames in a subprocess with ``MUJOCO_GL=backend``; return ``(frames or None, reason)``."""
    import mujoco

    with tempfile.TemporaryDirectory(prefix="jaxskill-render-") as tmp:
        tmp = Path(tmp)
        mujoco.mj_saveModel(m, str(tmp / "model.mjb"), None)  # pyright: ignore[reportAttributeAccessIssue]
        np.savez(tmp / "job.npz", qpos=qpos, width=width, height=height, lookat=lookat, view=view,
                 target=target, trace=trace, cursor=cursor,
                 backdrop=np.zeros((0, 20)) if backdrop is None else backdrop)
        timeout = timeout or 60 + 0.5 * len(qpos)
        try:
            proc = subprocess.run([sys.executable, "-c", _GL_WORKER, str(tmp / "job.npz"), str(tmp / "model.mjb"),
                                   str(tmp / "frames.npy")], env=_gl_env(backend), capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            return None, f"MUJOCO_GL={backend}: no frames within {timeout:.0f} s"
        if proc.returncode != 0 or not (tmp / "frames.npy").exists():
            lines = [ln for ln in (proc.stderr or "").strip().splitlines() if ln.strip()]
            return None, f"MUJOCO_GL={backend} failed (exit {proc.returncode}): {lines[-1] if lines else 'no message'}"
        return np.load(tmp / "frames.npy"), ""


@lru_cache(maxsize=None)
def probe_backend(backend: str) -> str:
    """Whether a GL ``backend`` draws here: ``""`` if it renders a red box (a non-blank image), else why
    not. ``"matplotlib"`` always works. Cached per process."""
    if backend == "matplotlib":
        return ""
    if backend not in GL_BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}.")
    import mujoco

    m = mujoco.MjModel.from_xml_string(_PROBE_XML)  # pyright: ignore[reportAttributeAccessIssue]
    frames, why = _run_gl(backend, m, np.zeros((1, 0)), 32, 32, np.zeros(3), (1.0, 90.0, -30.0), np.zeros((0, 3)),
                          np.zeros((0, 3)), np.zeros(1, int), timeout=60)
    if frames is None:
        return why
    if frames.std() == 0:
        return f"MUJOCO_GL={backend} renders a blank image"
    return ""


def backend_order(backend: str = "auto") -> list[str]:
    """The backends to try, in order, for ``backend`` (``"auto"`` or one of :data:`BACKENDS`)."""
    if backend != "auto":
        if backend not in BACKENDS:
            raise ValueError(f"backend must be 'auto' or one of {BACKENDS}, got {backend!r}.")
        return [backend]
    order = []
    forced = os.environ.get(ENV_VAR, "").strip().lower()
    if forced:
        if forced not in BACKENDS:
            raise ValueError(f"${ENV_VAR} must be one of {BACKENDS}, got {forced!r}.")
        return [forced]
    user_gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user_gl in GL_BACKENDS:
        order.append(user_gl)
    order += [b for b in BACKENDS if b not in order]
    return order


def ffmpeg_path() -> str | None:
    """The ``ffmpeg`` executable on ``PATH``, or None."""
    return shutil.which("ffmpeg")
