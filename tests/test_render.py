"""Rollout animations: frame selection, joint angles from a tool path, every available backend, files."""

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
    im = Image.open(path)
    frames = []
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
    assert Image.open(path).info.get("loop") == 0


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
    frames = np.stack([np.full((48, 64, 3), 10 * i, np.uint8) for i in range(10)])
    out = render.write_animation(tmp_path / "a.mp4", frames, fps=10)
    assert out.stat().st_size > 100 and out.read_bytes()[4:8] == b"ftyp"
