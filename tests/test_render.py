"""Rollout animations: frame selection, joint angles from a tool path, every available backend, files."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from jaxskill import render


@pytest.fixture(scope="module")
def band_scene():
    from jaxskill.sim import band

    scene = band.build()
    path = np.asarray(band.reference_path(band.BandGeometry(), 0.02))
    qpos, err = render.tool_path_qpos(scene, path)
    return scene, path, qpos, err


def _decode(path):
    frames = []
    with Image.open(path) as im:
        try:
            while True:
                frames.append(np.asarray(im.convert("RGB")))
                im.seek(im.tell() + 1)
        except EOFError:
            pass
    return np.stack(frames)


def test_frame_indices():
    idx = render.frame_indices(2501, 0.002, 10.0)  # 5 s at 10 fps
    assert idx[0] == 0 and idx[-1] == 2500 and len(idx) == 51
    np.testing.assert_array_equal(np.diff(idx), 50)
    idx = render.frame_indices(2501, 0.002, 30.0, max_frames=40)
    assert len(idx) == 40 and idx[-1] == 2500 and np.ptp(np.diff(idx)) <= 1
    assert render.frame_indices(1, 0.01, 10.0).tolist() == [0]
    with pytest.raises(ValueError, match="fps"):
        render.frame_indices(10, 0.01, 0.0)


def test_tool_path_qpos_reaches_the_path(band_scene):
    import mujoco

    scene, path, qpos, err = band_scene
    m = scene.native
    assert qpos.shape == (len(path), m.nq) and err.max() < 1e-4
    d = mujoco.MjData(m)
    sid = scene.ee_site
    d.qpos[:] = scene.home
    mujoco.mj_kinematics(m, d)
    rot0 = d.site_xmat[sid].copy()
    for q, p in zip(qpos[::10], path[::10]):  # independent check by MuJoCo's forward kinematics
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.site_xpos[sid], p, atol=1e-4)
        np.testing.assert_allclose(d.site_xmat[sid], rot0, atol=1e-4)  # home orientation held
    with pytest.raises(ValueError, match="pos must have shape"):
        render.tool_path_qpos(scene, path[:, :2])


def _check_animation(frames, path, n):
    assert frames.frames.shape == (n, 96, 128, 3) and frames.frames.dtype == np.uint8
    # the arm moves: consecutive frames differ, the first and the last a lot
    diffs = [np.abs(a.astype(int) - b).mean() for a, b in zip(frames.frames[:-1], frames.frames[1:])]
    assert min(diffs) > 0.05 and np.abs(frames.frames[0].astype(int) - frames.frames[-1]).mean() > 1.0
    decoded = _decode(path)
    assert decoded.shape == frames.frames.shape
    # GIF palettes are lossy; the decoded frames stay close to the rendered ones
    assert np.abs(decoded.astype(int) - frames.frames).mean() < 12
    with Image.open(path) as im:
        assert im.info.get("loop") == 0


def test_matplotlib_fallback_animates(band_scene, tmp_path):
    scene, path, qpos, _ = band_scene
    frames = render.animate(tmp_path / "band.gif", scene, qpos, 0.02, fps=2.0, backend="matplotlib", width=128,
                            height=96, target=path)
    assert frames.backend == "matplotlib" and frames.skipped == {}
    np.testing.assert_allclose(frames.times, np.arange(11) * 0.5, atol=0.02)
    _check_animation(frames, tmp_path / "band.gif", 11)


@pytest.mark.parametrize("backend", render.GL_BACKENDS)
def test_gl_backend_animates(band_scene, tmp_path, backend):
    why = render.probe_backend(backend)
    if why:
        pytest.skip(f"OpenGL backend {backend!r} cannot initialise here: {why}")
    scene, path, qpos, _ = band_scene
    frames = render.animate(tmp_path / "band.gif", scene, qpos, 0.02, fps=2.0, backend=backend, width=128, height=96,
                            target=path)
    assert frames.backend == backend
    _check_animation(frames, tmp_path / "band.gif", 11)
    # the GL picture is a render, not the stick figure: it has many distinct colours (shading)
    assert len(np.unique(frames.frames[5].reshape(-1, 3), axis=0)) > 200


def test_backend_choice_is_automatic_and_overridable(band_scene, monkeypatch):
    scene, _, qpos, _ = band_scene
    monkeypatch.setenv(render.ENV_VAR, "matplotlib")
    assert render.backend_order() == ["matplotlib"]
    out = render.render_frames(scene, qpos[:3], 0.02, fps=50.0, width=64, height=48)
    assert out.backend == "matplotlib"
    monkeypatch.delenv(render.ENV_VAR)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert render.backend_order() == ["osmesa", "egl", "matplotlib"]
    monkeypatch.setenv(render.ENV_VAR, "vulkan")
    with pytest.raises(ValueError, match="JAXSKILL_RENDER_BACKEND"):
        render.backend_order()
    with pytest.raises(ValueError, match="backend must be"):
        render.backend_order("opengl")


def test_bad_inputs(band_scene, tmp_path):
    scene, _, qpos, _ = band_scene
    with pytest.raises(ValueError, match=r"qpos must have shape \(T, 6\)"):
        render.render_frames(scene, qpos[:, :3], 0.02)
    with pytest.raises(ValueError, match="width"):
        render.render_frames(scene, qpos, 0.02, width=4)
    with pytest.raises(TypeError, match="model must be"):
        render.render_frames("ur5", qpos, 0.02)
    with pytest.raises(ValueError, match=".gif or .mp4"):
        render.write_animation(tmp_path / "a.avi", np.zeros((2, 16, 16, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        render.write_animation(tmp_path / "a.gif", np.zeros((2, 16, 16, 3)))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(render.ffmpeg_path() is None, reason="ffmpeg not on PATH (apt-get install ffmpeg for MP4)")
def test_mp4(tmp_path):
    """An H.264 MP4 that ffmpeg decodes back to the same ten frames (an odd size cropped to even, as yuv420p
    needs), with no temporary file left."""
    import subprocess

    frames = np.stack([np.full((47, 63, 3), 20 * i, np.uint8) for i in range(10)])
    frames[:, :10, :10] = [255, 0, 0]  # a red corner, to check the channel order
    out = render.write_animation(tmp_path / "a.mp4", frames, fps=10)
    assert out.read_bytes()[4:8] == b"ftyp" and [p.name for p in tmp_path.iterdir()] == ["a.mp4"]
    raw = subprocess.run([render.ffmpeg_path(), "-loglevel", "error", "-i", str(out), "-f", "rawvideo", "-pix_fmt",
                          "rgb24", "-"], capture_output=True, check=True).stdout
    back = np.frombuffer(raw, np.uint8).reshape(-1, 46, 62, 3).astype(float)
    assert back.shape[0] == 10
    np.testing.assert_allclose(back[:, 20:, 20:].mean(axis=(1, 2, 3)), 20.0 * np.arange(10), atol=3.0)
    np.testing.assert_allclose(back[:, 2:8, 2:8].mean(axis=(1, 2)), np.tile([255.0, 0.0, 0.0], (10, 1)), atol=40.0)


# --------------------------------------------------------------------------- the pushing and lifting tasks


def _scripted_push(dt=0.002, duration=3.0):
    """A push-push tip path (press the button 25 mm, move over, push the bottle 60 mm) and the bottle's
    slide: what a successful rollout looks like, without running MJX."""
    from jaxskill.sim import pushing

    t = np.arange(int(round(duration / dt)) + 1) * dt
    knots = np.array([0.0, 0.6, 1.0, 1.4, 1.9, 2.6, 3.0]) * duration / 3.0
    u = np.interp(t, knots, [0.10, 0.225, 0.10, 0.10, 0.30, 0.41, 0.41])
    v = np.interp(t, knots, [0.0, 0.0, 0.0, 0.15, 0.15, 0.15, 0.15])
    bottle = np.maximum(u - pushing.PushScene().bottle_contact.item(), 0.0)
    zero = jnp.zeros(len(t))  # what pushing.animate does not draw
    return pushing.PushRollout(uv=jnp.asarray(np.stack([u, v], axis=1)), force=zero, bottle=jnp.asarray(bottle),
                               depth=zero, k=zero, f_ff=zero, margins=jnp.zeros(2), pushed=jnp.zeros(2, bool))


def _check_follows(scene, anim, tool_pos, extra_qpos):
    """Independent check by MuJoCo's forward kinematics: each frame's tool on the path, the other joints
    (bottle) at the rollout's values, and frames that change."""
    import mujoco

    m = scene.native
    d = mujoco.MjData(m)
    assert anim.qpos.shape == (len(anim.index), m.nq) and anim.ik_error.max() < 1e-4
    for q, i in zip(anim.qpos, anim.index):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.site_xpos[scene.ee_site], tool_pos[i], atol=1e-4)
    np.testing.assert_allclose(anim.qpos[:, scene.n_arm:], extra_qpos[anim.index].reshape(len(anim.index), -1),
                               atol=1e-12)
    f = anim.frames.frames.astype(int)
    assert np.abs(f[0] - f[-1]).mean() > 1.0
    assert np.mean([np.abs(a - b).mean() > 0.05 for a, b in zip(f[:-1], f[1:])]) > 0.8  # the arm keeps moving
    return d


def test_pushing_animation_follows_the_tool_path(tmp_path):
    import mujoco

    from jaxskill.sim import pushing

    run = _scripted_push()
    scene = pushing.build()
    anim = pushing.animate(tmp_path / "pushing.gif", run, arm=scene, reference_uv=run.uv, max_frames=10, width=128,
                           height=96, backend="matplotlib")
    assert len(anim.index) == 10 and anim.index[-1] == len(run.uv) - 1
    np.testing.assert_allclose(anim.frames.times, anim.index * 0.002)
    d = _check_follows(scene, anim, np.asarray(pushing.to_world(run.uv)), run.bottle)
    # the drawn bottle moved along the push by the rollout's travel
    bid = mujoco.mj_name2id(scene.native, mujoco.mjtObj.mjOBJ_BODY, "bottle")
    start = scene.native.body_pos[bid]
    np.testing.assert_allclose(d.xpos[bid] - start, run.bottle[-1] * pushing.PUSH, atol=1e-9)
    assert run.bottle[-1] > 0.05
    assert _decode(tmp_path / "pushing.gif").shape == (10, 96, 128, 3)
    with pytest.raises(ValueError, match="one reproduction"):
        pushing.animate(None, jax.tree.map(lambda a: a[None], run), arm=scene)


def test_lifting_animation_carries_the_bottle(tmp_path):
    import mujoco

    from jaxskill.sim import lifting

    g = lifting.LiftGeometry()
    path = np.asarray(lifting.reference_path(g))
    anim = lifting.animate(tmp_path / "lifting.gif", path, geometry=g, target=path, max_frames=8, width=128,
                           height=96, backend="matplotlib")
    scene = lifting.render_scene(g)
    assert scene.native.nq == scene.n_arm + 3
    d = _check_follows(scene, anim, path, path)
    # the drawn bottle's bottom is where the rollout puts it: hang below the tool
    m = scene.native
    bottle = [i for i in range(m.ngeom) if m.geom_bodyid[i] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bottle")
              and int(m.geom_type[i]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER)][0]
    for q, i in zip(anim.qpos, anim.index):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.geom_xpos[bottle][2] - m.geom_size[bottle, 1], path[i, 2] - g.hang, atol=1e-6)
    assert _decode(tmp_path / "lifting.gif").shape == (8, 96, 128, 3)
    with pytest.raises(ValueError, match=r"pos must have shape \(T, 3\)"):
        lifting.animate(None, path[:, :2])


@pytest.mark.slow
def test_task_animations_follow_mjx_rollouts(tmp_path):
    """The fast tests above with real MJX rollouts (~1-2 min on 2 CPU cores)."""
    import jax
    import jax.numpy as jnp

    from jaxskill import signals
    from jaxskill.sim import engine, lifting, pushing
    from jaxskill.synth.pushing import pushing_demonstrations

    g = lifting.LiftGeometry()
    arm = lifting.build()
    path = lifting.reference_path(g)
    q_ref, _ = jax.jit(lambda p: engine.ik_path(arm, p))(path)
    lift = jax.jit(lambda k: lifting.rollout(arm, arm.model, path, k, lifting.PAYLOADS["full"], geometry=g,
                                             q_ref=q_ref))(jnp.asarray(400.0))
    pos = np.asarray(lift.pos)
    anim = lifting.animate(tmp_path / "lifting.gif", pos, geometry=g, target=np.asarray(path))
    assert anim.frames.frames.shape == (60, 240, 320, 3)
    _check_follows(lifting.render_scene(g), anim, pos, pos)

    dm = pushing_demonstrations(jax.random.PRNGKey(0), 1)
    n = int(dm.mask[0].sum())
    up = lambda x: signals.resample(x, 100.0, 500.0, axis=0)  # noqa: E731
    uv, k, f = up(dm.position[0, :n]), up(dm.stiffness[0, :n])[:, 0], up(dm.force[0, :n])[:, 0]
    scene = pushing.build()
    q_ref, _ = jax.jit(lambda p: engine.ik_path(scene, pushing.to_world(p)))(uv)
    push = jax.jit(lambda kk, ff: pushing.rollout(scene, scene.model, uv, kk, ff, q_ref=q_ref))(k, f)
    assert bool(jnp.all(push.pushed))
    anim = pushing.animate(tmp_path / "pushing.gif", push, arm=scene, reference_uv=uv)
    assert 40 <= anim.frames.frames.shape[0] <= 60
    _check_follows(scene, anim, np.asarray(pushing.to_world(push.uv)), np.asarray(push.bottle))
