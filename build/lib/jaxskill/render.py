"""Animations of arm rollouts (elastic band, pushing, lifting) as GIF or MP4.

Two ways to draw a frame, chosen automatically and reported:

* **MuJoCo's renderer** (``mujoco.Renderer``) where an OpenGL backend initialises: ``egl`` (GPU machines,
  or Mesa's software EGL), ``osmesa`` (Debian's ``libosmesa6``, CPU only). MuJoCo fixes its GL backend
  from ``MUJOCO_GL`` when it is imported, so GL frames are drawn in a short-lived subprocess with that
  variable set (a GL driver that crashes then costs a fallback, not the caller's process).
* **matplotlib 3-D** (always available): the arm's geoms as a stick figure from the body poses of
  ``mujoco.mj_kinematics`` on the host model, its spatial tendons (the band) and the target path.

``backend="auto"`` tries ``$JAXSKILL_RENDER_BACKEND`` (if set), then ``$MUJOCO_GL`` (if it names a GL
backend), then ``egl``, ``osmesa`` and finally ``matplotlib``; :class:`Frames` says which one drew the
frames and why the others were passed over. Pass ``backend=`` to force one (an error if it fails).

The task rollouts return the tool path, not joint angles (``BandRollout.pos``, ``LiftRollout.pos``,
``PushRollout.uv``); :func:`tool_path_qpos` turns a tool path back into joint angles by damped
least-squares IK on the host model, holding the home orientation as the task controllers do, and
:func:`animate_tool_path` does that for the frames of a rollout and writes the animation.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["BACKENDS", "GL_BACKENDS", "ENV_VAR", "Camera", "Frames", "frame_indices", "tool_path_qpos",
           "probe_backend", "backend_order", "render_frames", "write_animation", "animate", "ffmpeg_path",
           "PathAnimation", "animate_tool_path"]

GL_BACKENDS = ("egl", "osmesa")
BACKENDS = GL_BACKENDS + ("matplotlib",)
ENV_VAR = "JAXSKILL_RENDER_BACKEND"


@dataclass(frozen=True)
class Camera:
    """A free camera in MuJoCo's convention: ``azimuth`` and ``elevation`` in degrees (negative elevation
    looks down), ``distance`` m from ``lookat`` (3,) m. ``None`` fields are fitted to the scene."""

    azimuth: float = 90.0
    elevation: float = -20.0
    distance: float | None = None
    lookat: tuple | None = None


class Frames(NamedTuple):
    """Rendered frames ``(N, H, W, 3)`` uint8 at simulation ``times (N,)`` s, shown at ``fps``; the
    ``backend`` that drew them and, per backend passed over, the reason (``skipped``)."""

    frames: np.ndarray
    times: np.ndarray
    fps: float
    backend: str
    skipped: dict


def _native(model):
    """The host ``mujoco.MjModel`` of a model or a :class:`jaxskill.sim.engine.Arm`."""
    import mujoco

    native = getattr(model, "native", model)
    if not isinstance(native, mujoco.MjModel):
        raise TypeError(f"model must be a mujoco.MjModel or a jaxskill.sim.engine.Arm, got {type(model).__name__}.")
    return native


def frame_indices(n_steps: int, dt: float, fps: float, max_frames: int | None = None) -> np.ndarray:
    """Indices into a trajectory of ``n_steps`` samples ``dt`` s apart, one every ``1 / fps`` s (fewer,
    evenly spread, when that exceeds ``max_frames``); the last sample is always included."""
    if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}.")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}.")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}.")
    duration = (n_steps - 1) * dt
    n = int(np.floor(duration * fps + 1e-9)) + 1
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames!r}.")
    if max_frames is not None and n > max_frames:
        idx = np.round(np.linspace(0, n_steps - 1, int(max_frames))).astype(int)
    else:
        idx = np.round(np.arange(n) / fps / dt).astype(int)
    return np.unique(np.append(np.minimum(idx, n_steps - 1), n_steps - 1))


# --------------------------------------------------------------------------- joint angles from a tool path


def _orientation_error(rot, rot_des):
    """Rotation vector (small-angle) taking ``rot`` to ``rot_des``: ``0.5 sum_i r_i x rd_i``."""
    return 0.5 * np.cross(rot.T, rot_des.T).sum(0)


def tool_path_qpos(model, pos, *, site: str = "ee", n_arm: int | None = None, q0=None, rot=None, extra=None,
                   iterations: int = 50, damping: float = 1e-6, tol: float = 1e-5):
    """Joint angles ``(T, nq)`` that put ``site`` on the tool path ``pos (T, 3)`` (m) with orientation
    ``rot (3, 3)`` (default: the orientation at ``q0``), by warm-started damped least squares on the host
    model (float64). ``q0``: the starting ``qpos (nq,)`` (default: ``arm.home`` for an Arm, else
    ``qpos0``). ``extra``: ``(T, nq - n_arm)`` values of the scene's other joints (the pushing task's
    bottle slide), else they stay at ``q0``.

    Returns ``(qpos (T, nq), error (T,))``: the remaining pose error per sample (m and rad together);
    a path out of reach shows up there (it is not hidden).
    """
    import mujoco

    m = _native(model)
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise ValueError(f"pos must have shape (T, 3) with T >= 1, got {pos.shape}.")
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos must be finite; it has NaN or inf entries.")
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"site: the model has no site named {site!r}.")
    n_arm = int(m.nu) if n_arm is None else int(n_arm)
    if not 0 < n_arm <= m.nv or m.nq != m.nv:
        raise ValueError(f"n_arm must be in [1, {m.nv}] on a model of hinge/slide joints (nq == nv), got "
                         f"n_arm={n_arm}, nq={m.nq}, nv={m.nv}.")
    if q0 is None:
        q0 = getattr(model, "home", None)
    q0 = np.array(m.qpos0 if q0 is None else q0, dtype=float)
    if q0.shape != (m.nq,):
        raise ValueError(f"q0 must have shape ({m.nq},), got {q0.shape}.")
    n = pos.shape[0]
    if extra is not None:
        extra = np.asarray(extra, dtype=float).reshape(n, -1)
        if extra.shape[1] != m.nq - n_arm:
            raise ValueError(f"extra must have shape ({n}, {m.nq - n_arm}), got {extra.shape}.")
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_kinematics(m, d)
    rot_des = d.site_xmat[sid].reshape(3, 3).copy() if rot is None else np.asarray(rot, dtype=float)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    out, err = np.empty((n, m.nq)), np.empty(n)
    q = q0.copy()
    for t in range(n):
        if extra is not None:
            q[n_arm:] = extra[t]
        for _ in range(iterations):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e = np.concatenate([pos[t] - d.site_xpos[sid],
                                _orientation_error(d.site_xmat[sid].reshape(3, 3), rot_des)])
            if np.linalg.norm(e) < tol:
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            jac = np.concatenate([jacp, jacr])[:, :n_arm]
            q[:n_arm] += jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), e)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        err[t] = np.linalg.norm(np.concatenate([pos[t] - d.site_xpos[sid],
                                                _orientation_error(d.site_xmat[sid].reshape(3, 3), rot_des)]))
        out[t] = q
    return out, err


# --------------------------------------------------------------------------- backends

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
        mujoco.mj_saveModel(m, str(tmp / "model.mjb"), None)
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

    m = mujoco.MjModel.from_xml_string(_PROBE_XML)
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


# --------------------------------------------------------------------------- scene geometry


def _scene_points(m, qpos):
    """Body and site positions over the frames (for the camera fit)."""
    import mujoco

    d = mujoco.MjData(m)
    pts = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pts.append(d.xpos[1:])
        pts.append(d.site_xpos)
    return np.concatenate(pts)


def _fit_camera(camera: Camera, pts):
    """``(lookat (3,), half)``: the point looked at and the half-size (m) of the cube that frames the scene."""
    lo, hi = pts.min(0), pts.max(0)
    lookat = 0.5 * (lo + hi) if camera.lookat is None else np.asarray(camera.lookat, float)
    half = 0.5 * max(float(np.max(hi - lo)), 0.2) * 1.15
    return lookat, half


def _camera_axes(camera: Camera):
    """Forward, right and up unit vectors of MuJoCo's free camera (world frame)."""
    az, el = np.deg2rad(camera.azimuth), np.deg2rad(camera.elevation)
    fwd = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return fwd, right, np.cross(right, fwd)


def _backdrop(camera: Camera, lookat, half, floor_z):
    """A light floor and a wall behind the scene (MuJoCo draws a black void without a skybox): rows of
    ``type, size (3), pos (3), mat (9), rgba (4)`` for the GL worker."""
    fwd, right, up = _camera_axes(camera)
    wall_pos = lookat + fwd * 6 * half
    wall = np.concatenate([[6], [20 * half, 20 * half, 0.01], wall_pos,
                           np.column_stack([right, up, fwd]).ravel(), [0.93, 0.94, 0.96, 1.0]])
    floor = np.concatenate([[6], [6 * half, 6 * half, 0.005], [lookat[0], lookat[1], floor_z - 0.005],
                            np.eye(3).ravel(), [0.78, 0.80, 0.84, 1.0]])
    return np.stack([wall, floor])


def _site_trace(m, qpos, site):
    import mujoco

    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        return np.zeros((0, 3))
    d = mujoco.MjData(m)
    out = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out.append(d.site_xpos[sid].copy())
    return np.array(out)


# --------------------------------------------------------------------------- the matplotlib fallback


def _box_edges(center, mat, half):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    corners = corners @ mat.T + center
    segs = []
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") == 1:
                segs += [corners[i], corners[j], [np.nan] * 3]
    return np.array(segs)


def _render_matplotlib(m, qpos, width, height, lookat, half, floor_z, camera, target, trace, cursor):
    import mujoco

    from .plot import pyplot

    plt = pyplot()
    g = mujoco.mjtGeom
    d = mujoco.MjData(m)
    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1), projection="3d")
    for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lookat):
        set_lim(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    # MuJoCo's camera looks along (cos el cos az, cos el sin az, sin el); matplotlib places the viewer at
    # (azim, elev) from the centre, the opposite direction.
    ax.view_init(elev=-camera.elevation, azim=camera.azimuth + 180.0)
    ax.set_axis_off()  # ticks and panes cost most of a 3-D draw; a floor grid shows the ground instead
    grid = np.linspace(-half, half, 9)
    for v in grid:
        ax.plot(lookat[0] + v + 0 * grid, lookat[1] + grid, floor_z + 0 * grid, color="0.8", lw=0.6)
        ax.plot(lookat[0] + grid, lookat[1] + v + 0 * grid, floor_z + 0 * grid, color="0.8", lw=0.6)
    if len(target) > 1:
        ax.plot(*target.T, color="0.15", lw=1.0, ls="--")
    trace_line = ax.plot([], [], [], color=(0.1, 0.35, 0.9), lw=1.8)[0]
    # one line per capsule/cylinder/box geom (colour = its rgba), markers for spheres, one per tendon
    px_per_m = height / (2 * half)
    artists = []
    for i in range(m.ngeom):
        rgba = np.clip(m.geom_rgba[i], 0, 1)
        kind = int(m.geom_type[i])
        if rgba[3] == 0 or kind == int(g.mjGEOM_PLANE):
            continue
        if kind in (int(g.mjGEOM_CAPSULE), int(g.mjGEOM_CYLINDER)):
            lw = float(np.clip(2 * m.geom_size[i, 0] * px_per_m * 0.72, 1.0, 14.0))
            artists.append(("seg", i, ax.plot([], [], [], color=rgba[:3], alpha=max(rgba[3], 0.4), lw=lw,
                                              solid_capstyle="round")[0]))
        elif kind == int(g.mjGEOM_BOX):
            artists.append(("box", i, ax.plot([], [], [], color=rgba[:3], lw=0.8)[0]))
        else:
            artists.append(("dot", i, ax.plot([], [], [], "o", color=rgba[:3], ms=3)[0]))
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    chain = [b for b in range(1, m.nbody) if m.body_jntnum[b] > 0 and int(m.jnt_type[m.body_jntadr[b]]) == hinge]
    joints = ax.plot([], [], [], "o", color="k", ms=2.5)[0]
    tendons = []
    for t in range(m.ntendon):
        adr, num = m.tendon_adr[t], m.tendon_num[t]
        site_wrap = int(mujoco.mjtWrap.mjWRAP_SITE)
        sites = [int(m.wrap_objid[k]) for k in range(adr, adr + num) if int(m.wrap_type[k]) == site_wrap]
        if len(sites) >= 2:
            tendons.append((sites, ax.plot([], [], [], color=np.clip(m.tendon_rgba[t, :3], 0, 1), lw=1.5)[0]))
    frames = np.empty((len(qpos), height, width, 3), np.uint8)
    for f, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for kind, i, line in artists:
            c, mat = d.geom_xpos[i], d.geom_xmat[i].reshape(3, 3)
            if kind == "seg":
                a = mat[:, 2] * m.geom_size[i, 1]
                pts = np.stack([c - a, c + a])
            elif kind == "box":
                pts = _box_edges(c, mat, m.geom_size[i])
            else:
                pts = c[None]
            line.set_data_3d(*pts.T)
        jp = d.xpos[chain]
        joints.set_data_3d(*jp.T)
        for sites, line in tendons:
            line.set_data_3d(*d.site_xpos[sites].T)
        if len(trace) > 1:
            trace_line.set_data_3d(*trace[: cursor[f] + 1].T)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        frames[f] = img[:height, :width] if img.shape[:2] == (height, width) else _resize(img, width, height)
    plt.close(fig)
    return frames


def _resize(img, width, height):
    from PIL import Image

    return np.asarray(Image.fromarray(np.ascontiguousarray(img)).resize((width, height)))


def _stamp(frames, times):
    """Write ``t = ... s`` in the top-left corner of every frame (PIL's default font)."""
    from PIL import Image, ImageDraw

    out = np.empty_like(frames)
    for i, (fr, t) in enumerate(zip(frames, times)):
        img = Image.fromarray(fr)
        ImageDraw.Draw(img).text((4, 3), f"t = {t:.2f} s", fill=(0, 0, 0))
        out[i] = np.asarray(img)
    return out


def render_frames(model, qpos, dt: float, *, fps: float = 15.0, max_frames: int | None = 60,
                  backend: str = "auto", width: int = 320, height: int = 240, camera: Camera | None = None,
                  target=None, trace_site: str | None = "ee", timestamp: bool = True) -> Frames:
    """Draw a rollout's joint trajectory ``qpos (T, nq)`` (one sample every ``dt`` s) at ``fps`` frames
    per second of simulated time (at most ``max_frames``, spread evenly).

    Args:
        model: the host ``mujoco.MjModel`` or a :class:`jaxskill.sim.engine.Arm` (its ``native``).
        qpos: ``(T, nq)`` joint positions (rad, m).
        dt: sample period of ``qpos`` (s).
        backend: ``"auto"`` (see the module docstring) or one of :data:`BACKENDS`; a named backend that
            fails raises ``RuntimeError``.
        width, height: frame size in pixels.
        camera: the view (default: from the side of the task plane, fitted to the scene).
        target: optional ``(P, 3)`` target path (m), drawn as a dark line.
        trace_site: a site whose path so far is drawn in red (None: none).
        timestamp: write the simulated time on each frame.

    Returns:
        :class:`Frames` (which backend drew them, and why others were skipped).
    """
    m = _native(model)
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] != m.nq or qpos.shape[0] < 1:
        raise ValueError(f"qpos must have shape (T, {m.nq}) with T >= 1, got {qpos.shape}.")
    if not np.all(np.isfinite(qpos)):
        raise ValueError("qpos must be finite; it has NaN or inf entries.")
    for name, v in (("width", width), ("height", height)):
        if not (isinstance(v, (int, np.integer)) and 16 <= v <= 4096):
            raise ValueError(f"{name} must be an integer in [16, 4096] pixels, got {v!r}.")
    camera = Camera() if camera is None else camera
    target = np.zeros((0, 3)) if target is None else np.asarray(target, dtype=float)
    if target.ndim != 2 or target.shape[1] != 3:
        raise ValueError(f"target must have shape (P, 3), got {target.shape}.")
    order = backend_order(backend)
    idx = frame_indices(qpos.shape[0], dt, fps, max_frames)
    q = qpos[idx]
    times = idx * dt
    # play back in real time (the frames are ~evenly spaced in simulated time)
    show_fps = (len(idx) - 1) / (times[-1] - times[0]) if len(idx) > 1 else float(fps)
    target_draw = target[np.unique(np.linspace(0, len(target) - 1, min(len(target), 200)).astype(int))] \
        if len(target) else target
    # the trace follows every sample between frames, thinned to <= 400 points
    if trace_site is not None:
        sub = np.unique(np.append(np.linspace(0, qpos.shape[0] - 1, min(qpos.shape[0], 400)).astype(int), idx))
        trace = _site_trace(m, qpos[sub], trace_site)
        cursor = np.searchsorted(sub, idx) if len(trace) else np.zeros(len(idx), int)
    else:
        trace, cursor = np.zeros((0, 3)), np.zeros(len(idx), int)
    pts = np.concatenate([_scene_points(m, q)] + ([target] if len(target) else []))
    lookat, half = _fit_camera(camera, pts)
    floor_z = float(pts[:, 2].min()) - 0.02
    skipped = {}
    for name in order:
        if name == "matplotlib":
            frames = _render_matplotlib(m, q, width, height, lookat, half, floor_z, camera, target_draw, trace,
                                        cursor)
        else:
            if len(order) > 1 and (why := probe_backend(name)):
                skipped[name] = why
                continue
            fovy = float(m.vis.global_.fovy)
            distance = camera.distance or 1.1 * half / np.tan(np.deg2rad(fovy / 2)) + half
            frames, why = _run_gl(name, m, q, width, height, lookat, (distance, camera.azimuth, camera.elevation),
                                  target_draw, trace, cursor, _backdrop(camera, lookat, half, floor_z))
            if frames is None:
                if len(order) == 1:
                    raise RuntimeError(f"backend {name!r} could not render: {why}")
                skipped[name] = why
                continue
        if timestamp:
            frames = _stamp(frames, times)
        return Frames(frames, times, float(show_fps), name, skipped)
    raise RuntimeError(f"no backend could render: {skipped}")  # unreachable: matplotlib is last


def write_animation(path, frames, fps: float | None = None) -> Path:
    """Write frames (a :class:`Frames` or ``(N, H, W, 3)`` uint8) as an animated GIF (``.gif``, Pillow) or
    H.264 MP4 (``.mp4``, needs ``ffmpeg`` on PATH), atomically. Returns the path."""
    from .io import atomic_write

    if isinstance(frames, Frames):
        fps = frames.fps if fps is None else fps
        frames = frames.frames
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or frames.shape[0] < 1:
        raise ValueError(f"frames must be (N, H, W, 3) uint8 with N >= 1, got {frames.shape} {frames.dtype}.")
    fps = 15.0 if fps is None else float(fps)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}.")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        # GIF stores delays in 10 ms units
        duration = max(2, int(round(100.0 / fps))) * 10

        def write(tmp):
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0,
                           optimize=False)

    elif suffix == ".mp4":
        exe = ffmpeg_path()
        if exe is None:
            raise RuntimeError(f"path: writing {path.name} needs ffmpeg on PATH; none found (write a .gif instead).")
        n, h, w, _ = frames.shape
        even = frames[:, : h - h % 2, : w - w % 2]  # yuv420p needs even sizes

        def write(tmp):
            cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s",
                   f"{even.shape[2]}x{even.shape[1]}", "-r", f"{fps:g}", "-i", "-", "-an", "-c:v", "libx264",
                   "-pix_fmt", "yuv420p", "-f", "mp4", tmp]
            proc = subprocess.run(cmd, input=np.ascontiguousarray(even).tobytes(), capture_output=True)
            if proc.returncode != 0:
                raise RuntimeError(f"ffmpeg failed writing {path}: {proc.stderr.decode(errors='replace')[-500:]}")
    else:
        raise ValueError(f"path must end in .gif or .mp4, got {path.name!r}.")
    return atomic_write(path, write)


def animate(path, model, qpos, dt: float, **kwargs) -> Frames:
    """:func:`render_frames` then :func:`write_animation` to ``path`` (``.gif`` / ``.mp4``)."""
    frames = render_frames(model, qpos, dt, **kwargs)
    write_animation(path, frames)
    return frames


class PathAnimation(NamedTuple):
    """What :func:`animate_tool_path` drew: the :class:`Frames`, the joint angles ``qpos (N, nq)`` of
    each frame, the tool-path samples ``index (N,)`` they show and the IK residual ``ik_error (N,)``
    (m and rad together)."""

    frames: Frames
    qpos: np.ndarray
    index: np.ndarray
    ik_error: np.ndarray


def animate_tool_path(path, model, pos, dt: float, *, extra=None, fps: float = 15.0, max_frames: int | None = 60,
                      site: str = "ee", n_arm: int | None = None, timestamp: bool = True, **kwargs) -> PathAnimation:
    """Animate a task rollout from its tool path: pick the frames (:func:`frame_indices`), solve their
    joint angles (:func:`tool_path_qpos`), draw them (:func:`render_frames`) and write ``path``
    (``.gif`` / ``.mp4``; ``None``: draw only).

    Args:
        path: the animation file, or None.
        model: the scene (a :class:`jaxskill.sim.engine.Arm` or ``mujoco.MjModel``) to draw.
        pos: ``(T, 3)`` tool path (m), one sample every ``dt`` s.
        dt: sample period of ``pos`` (s).
        extra: ``(T, nq - n_arm)`` (or ``(T,)`` for one) positions of the scene's other joints over the
            rollout (the pushed bottle's slide), sampled with the frames.
        fps, max_frames: frames per second of simulated time, at most ``max_frames`` (spread evenly).
        site, n_arm: passed to :func:`tool_path_qpos`.
        timestamp: write the simulated time of each frame on it.
        **kwargs: :func:`render_frames` options (``backend``, ``width``, ``height``, ``camera``,
            ``target``, ``trace_site``).

    Returns:
        :class:`PathAnimation`.
    """
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise ValueError(f"pos must have shape (T, 3) with T >= 1, got {pos.shape}.")
    n = pos.shape[0]
    if extra is not None:
        extra = np.asarray(extra, dtype=float)
        if extra.shape[0] != n:
            raise ValueError(f"extra must have {n} samples (one per sample of pos), got shape {extra.shape}.")
        extra = extra.reshape(n, -1)
    idx = frame_indices(n, dt, fps, max_frames)
    qpos, ik_err = tool_path_qpos(model, pos[idx], site=site, n_arm=n_arm,
                                  extra=None if extra is None else extra[idx])
    # the chosen samples are ~evenly spaced: render them as one frame each, then label the true times
    step = (idx[-1] - idx[0]) * dt / max(len(idx) - 1, 1) if len(idx) > 1 else dt
    shown = render_frames(model, qpos, step, fps=1.0 / step, max_frames=None, timestamp=False, **kwargs)
    times = idx * dt
    frames = _stamp(shown.frames, times) if timestamp else shown.frames
    shown = shown._replace(frames=frames, times=times)
    if path is not None:
        write_animation(path, shown)
    return PathAnimation(shown, qpos, idx, ik_err)
