"""The renderer that always works: matplotlib 3-D, no OpenGL. For each frame it sets the host model's ``qpos``, runs
``mujoco.mj_kinematics`` and draws the geoms at their world poses (capsules and cylinders as segments ``c +- h z``
of half-length ``h`` along their axis ``z``, as wide as their radius, boxes as their 12 edges, other geoms as
dots), the hinge joints, the spatial tendons through their sites (the band), the target path and the traced site
path, over a floor grid. MuJoCo's camera looks along ``(azimuth, elevation)``; matplotlib places the viewer at
``(azimuth + 180, -elevation)``.
"""

from __future__ import annotations

import numpy as np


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

    from ..plot import pyplot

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
