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

Modules, one idea each:

* :mod:`~jaxskill.render.camera`: ``Camera``, ``Frames``, ``frame_indices`` and the scene geometry both renderers
  share (camera fit and axes, backdrop, site traces);
* :mod:`~jaxskill.render.tool_path`: ``tool_path_qpos``, joint angles from a tool path;
* :mod:`~jaxskill.render.gl`: MuJoCo's GL renderer in a subprocess, ``probe_backend``, ``backend_order``,
  ``BACKENDS``, ``GL_BACKENDS``, ``ENV_VAR``, ``ffmpeg_path``;
* :mod:`~jaxskill.render.software`: the matplotlib fallback;
* :mod:`~jaxskill.render.animation`: ``render_frames``, ``write_animation``, ``animate``, ``PathAnimation``,
  ``animate_tool_path``.
"""

from .animation import PathAnimation as PathAnimation
from .animation import animate as animate
from .animation import animate_tool_path as animate_tool_path
from .animation import render_frames as render_frames
from .animation import write_animation as write_animation
from .camera import Camera as Camera
from .camera import Frames as Frames
from .camera import frame_indices as frame_indices
from .gl import BACKENDS as BACKENDS
from .gl import ENV_VAR as ENV_VAR
from .gl import GL_BACKENDS as GL_BACKENDS
from .gl import backend_order as backend_order
from .gl import ffmpeg_path as ffmpeg_path
from .gl import probe_backend as probe_backend
from .tool_path import tool_path_qpos as tool_path_qpos

__all__ = ["BACKENDS", "GL_BACKENDS", "ENV_VAR", "Camera", "Frames", "frame_indices", "tool_path_qpos",
           "probe_backend", "backend_order", "render_frames", "write_animation", "animate", "ffmpeg_path",
           "PathAnimation", "animate_tool_path"]
