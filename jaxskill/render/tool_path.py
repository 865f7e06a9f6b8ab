"""Joint angles from a tool path. The task rollouts return where the tool went (``BandRollout.pos``,
``LiftRollout.pos``, ``PushRollout.uv``); :func:`tool_path_qpos` turns that back into ``qpos`` for drawing by
warm-started damped least-squares IK on the host model (float64), holding one orientation as the task controllers
do: per sample, ``q += J^T (J J^T + d I)^-1 e`` until ``|e| < tol``, with the 6-D pose error ``e = [p_des - p,
0.5 sum_i r_i x rd_i]`` (the position error, then the small-angle rotation taking the columns ``r_i`` of the site's
orientation to those ``rd_i`` of the held one).
"""

from __future__ import annotations

import numpy as np

from .camera import _native

__all__ = ["tool_path_qpos"]

# mujoco's compiled bindings (MjData, mj_*, the mjt* enums) ship no type stubs: pyright sees only the package's
# Python parts, hence the per-line `pyright: ignore[reportAttributeAccessIssue]` on them below.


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
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)  # pyright: ignore[reportAttributeAccessIssue]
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
    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    d.qpos[:] = q0
    mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
    rot_des = d.site_xmat[sid].reshape(3, 3).copy() if rot is None else np.asarray(rot, dtype=float)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    out, err = np.empty((n, m.nq)), np.empty(n)
    q = q0.copy()
    for t in range(n):
        if extra is not None:
            q[n_arm:] = extra[t]
        for _ in range(iterations):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
            mujoco.mj_comPos(m, d)  # pyright: ignore[reportAttributeAccessIssue]
            e = np.concatenate([pos[t] - d.site_xpos[sid],
                                _orientation_error(d.site_xmat[sid].reshape(3, 3), rot_des)])
            if np.linalg.norm(e) < tol:
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)  # pyright: ignore[reportAttributeAccessIssue]
            jac = np.concatenate([jacp, jacr])[:, :n_arm]
            q[:n_arm] += jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), e)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)  # pyright: ignore[reportAttributeAccessIssue]
        err[t] = np.linalg.norm(np.concatenate([pos[t] - d.site_xpos[sid],
                                                _orientation_error(d.site_xmat[sid].reshape(3, 3), rot_des)]))
        out[t] = q
    return out, err
