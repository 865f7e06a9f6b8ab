"""Where an animation looks and what it shows: the :class:`Camera` (MuJoCo's free camera: azimuth, elevation,
distance, look-at point), the :class:`Frames` a renderer returns, which trajectory samples become frames
(:func:`frame_indices`: one every ``1 / fps`` s, the last always included), and the scene geometry both renderers
share, from ``mujoco.mj_kinematics`` on the host model: body and site positions for the camera fit (the look-at
point is the centre of their bounding box, the view a cube of half-size ``1.15 max(extent, 0.2) / 2`` m), the
camera's axes (forward ``(cos el cos az, cos el sin az, sin el)``, right ``forward x z``, up ``right x forward``),
a floor and a wall behind the scene, and the path a site traces over the frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["Camera", "Frames", "frame_indices"]

# mujoco's compiled bindings (MjModel, MjData, mj_*, the mjt* enums) ship no type stubs: pyright sees only the
# package's Python parts, hence the per-line `pyright: ignore[reportAttributeAccessIssue]` on them below.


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
    if not isinstance(native, mujoco.MjModel):  # pyright: ignore[reportAttributeAccessIssue]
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


# --------------------------------------------------------------------------- scene geometry


def _scene_points(m, qpos):
    """Body and site positions over the frames (for the camera fit)."""
    import mujoco

    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    pts = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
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

    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)  # pyright: ignore[reportAttributeAccessIssue]
    if sid < 0:
        return np.zeros((0, 3))
    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    out = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
        out.append(d.site_xpos[sid].copy())
    return np.array(out)
