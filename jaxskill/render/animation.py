"""Animations: draw a rollout's frames with the first backend that works (:func:`render_frames`), write them as
GIF or MP4 (:func:`write_animation`), both at once (:func:`animate`), and the same from a task's tool path
(:func:`animate_tool_path`: frames picked by :func:`~jaxskill.render.camera.frame_indices`, their joint angles
by :func:`~jaxskill.render.tool_path.tool_path_qpos`). Frames play back in real time, at ``(N - 1) / (t_N -
t_1)`` frames per second of the simulated times ``t`` they show; a GIF stores that delay in 10 ms units.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .camera import Camera, Frames, _backdrop, _fit_camera, _native, _scene_points, _site_trace, frame_indices
from .gl import _run_gl, backend_order, ffmpeg_path, probe_backend
from .software import _render_matplotlib
from .tool_path import tool_path_qpos

__all__ = ["render_frames", "write_animation", "animate", "PathAnimation", "animate_tool_path"]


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
    from ..io import atomic_write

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
