"""The renderer that always works: matplotlib 3-D, no OpenGL. For each frame it sets the host model's ``qpos``, runs
``mujoco.mj_kinematics`` and draws the geoms at their world poses (capsules and cylinders as segments ``c +- h z``
of half-length ``h`` along their axis ``z``, as wide as their radius, boxes as their 12 edges, other geoms as
dots), the hinge joints, the spatial tendons through their sites (the band), the target path and the traced site
path, over a floor grid. MuJoCo's camera looks along ``(azimuth, elevation)``; matplotlib places the viewer at
``(azimuth + 180, -elevation)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np

if TYPE_CHECKING:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from mpl_toolkits.mplot3d.art3d import Line3D
    from mpl_toolkits.mplot3d.axes3d import Axes3D

# mujoco's compiled bindings (MjData, mj_*, the mjt* enums) ship no type stubs: pyright sees only the package's
# Python parts, hence the per-line `pyright: ignore[reportAttributeAccessIssue]` on them below.


def _box_edges(center, mat, half):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    corners = corners @ mat.T + center
    segs = []
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") == 1:
                segs += [corners[i], corners[j], [np.nan] * 3]
    return np.array(segs)


def _line3d(ax: Axes3D, *args, **kwargs) -> Line3D:
    """``ax.plot`` of one 3-D line: Axes3D.plot turns its Line2D into a Line3D, which matplotlib's stubs don't say."""
    return cast("Line3D", ax.plot(*args, **kwargs)[0])


def _render_matplotlib(m, qpos, width, height, lookat, half, floor_z, camera, target, trace, cursor):
    import mujoco

    from ..plot import pyplot

    plt = pyplot()
    g = mujoco.mjtGeom  # pyright: ignore[reportAttributeAccessIssue]
    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = cast("Axes3D", fig.add_axes((0, 0, 1, 1), projection="3d"))  # add_axes is typed as returning 2-D Axes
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
    trace_line = _line3d(ax, [], [], [], color=(0.1, 0.35, 0.9), lw=1.8)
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
            artists.append(("seg", i, _line3d(ax, [], [], [], color=rgba[:3], alpha=max(rgba[3], 0.4), lw=lw,
                                              solid_capstyle="round")))
        elif kind == int(g.mjGEOM_BOX):
            artists.append(("box", i, _line3d(ax, [], [], [], color=rgba[:3], lw=0.8)))
        else:
            artists.append(("dot", i, _line3d(ax, [], [], [], "o", color=rgba[:3], ms=3)))
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)  # pyright: ignore[reportAttributeAccessIssue]
    chain = [b for b in range(1, m.nbody) if m.body_jntnum[b] > 0 and int(m.jnt_type[m.body_jntadr[b]]) == hinge]
    joints = _line3d(ax, [], [], [], "o", color="k", ms=2.5)
    tendons = []
    for t in range(m.ntendon):
        adr, num = m.tendon_adr[t], m.tendon_num[t]
        site_wrap = int(mujoco.mjtWrap.mjWRAP_SITE)  # pyright: ignore[reportAttributeAccessIssue]
        sites = [int(m.wrap_objid[k]) for k in range(adr, adr + num) if int(m.wrap_type[k]) == site_wrap]
        if len(sites) >= 2:
            tendons.append((sites, _line3d(ax, [], [], [], color=np.clip(m.tendon_rgba[t, :3], 0, 1), lw=1.5)))
    frames = np.empty((len(qpos), height, width, 3), np.uint8)
    for f, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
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
        img = np.asarray(cast("FigureCanvasAgg", fig.canvas).buffer_rgba())[..., :3]  # pyplot() is on Agg
        frames[f] = img[:height, :width] if img.shape[:2] == (height, width) else _resize(img, width, height)
    plt.close(fig)
    return frames


def _resize(img, width, height):
    from PIL import Image

    return np.asarray(Image.fromarray(np.ascontiguousarray(img)).resize((width, height)))
