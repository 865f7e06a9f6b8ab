"""The self-contained HTML report: structure, no external references, and what headless Chromium shows."""

import base64
import re
import shutil
import subprocess
from html.parser import HTMLParser

import numpy as np
import pytest

from jaxskill import plot, report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (Debian package "
                                                             "'chromium', /usr/bin/chromium); apt-get install chromium")
# a flat colour that appears in the page only where an image of it is shown
MARKER = (230, 20, 200)


class _Checker(HTMLParser):
    """Collects tags and attributes, and checks that every opened tag is closed in order."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__()
        self.stack, self.tags, self.attrs, self.errors = [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [(tag, k, v) for k, v in attrs]
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1] if self.stack else 'nothing'}")
        else:
            self.stack.pop()


def _png(path, color, size=(120, 80)):
    plt = plot.pyplot()
    fig = plt.figure(figsize=(size[0] / 40, size[1] / 40), dpi=40)
    fig.patch.set_facecolor(np.asarray(color) / 255)
    fig.savefig(path, dpi=40, facecolor=fig.get_facecolor())
    plt.close(fig)
    return path


def _gif(path, n=4):
    from PIL import Image

    frames = [Image.fromarray(np.full((40, 60, 3), (20 * i, 200, 40), np.uint8)) for i in range(n)]
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], duration=100, loop=0)
    return path


def _page(tmp_path):
    images = {"a magenta figure": _png(tmp_path / "marker.png", MARKER, (480, 320)),
              "a plot": _png(tmp_path / "grey.png", (90, 90, 90))}
    tables = {"Identification": ([{"level": "10%", "K_x": 123.456, "ok": True}, {"level": "30%", "K_x": float("nan")}],
                                 "a note <with> markup"),
              "Tasks": {"reproduction": {"success": "100%", "margin mm": 3.2}}}
    results = {"seed": 0, "url_like": "no links here", "nested": {"x": [1.0, 2.0]}}
    return report.write_html(tmp_path, results, images=images, tables=tables,
                             animation=(_gif(tmp_path / "anim.gif"), "rollout"), title="test report")


def test_page_is_valid_and_self_contained(tmp_path):
    path = _page(tmp_path)
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>")
    checker = _Checker()
    checker.feed(text)
    checker.close()
    assert checker.errors == [] and checker.stack == []
    assert not re.search(r"https?://", text)
    assert "<link" not in text and "@import" not in text and "url(" not in text
    srcs = [v for tag, k, v in checker.attrs if k == "src"]
    assert len(srcs) == 3 and all(s.startswith("data:image/") for s in srcs)
    assert not any(tag == "script" and k == "src" for tag, k, _ in checker.attrs)
    # the embedded bytes are the files' bytes
    embedded = {base64.b64decode(s.split(",", 1)[1]) for s in srcs}
    assert embedded == {(tmp_path / n).read_bytes() for n in ("marker.png", "grey.png", "anim.gif")}
    assert checker.tags.count("table") == 2 and "<th>K_x</th>" in text and "123.5" in text and "nan" in text
    assert "a note &lt;with&gt; markup" in text  # escaped
    assert list(tmp_path.glob(".report.html.*")) == []  # nothing half-written left behind


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        report.write_html(tmp_path, {}, images={"x": tmp_path / "missing.png"})
    (tmp_path / "a.bmp").write_bytes(b"BM")
    with pytest.raises(ValueError, match="images must be"):
        report.write_html(tmp_path, {}, images=[tmp_path / "a.bmp"])
    with pytest.raises(TypeError, match="a table must be"):
        report.write_html(tmp_path, {}, tables={"t": "not a table"})
    assert not (tmp_path / "report.html").exists()


def _chromium(*args, tmp):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@needs_chromium
def test_chromium_decodes_every_image(tmp_path):
    path = _page(tmp_path)
    proc = _chromium("--virtual-time-budget=5000", "--dump-dom", path.resolve().as_uri(), tmp=tmp_path / "profile")
    m = re.search(r'id="image-check"[^>]*data-decoded="(\d+)"[^>]*data-total="(\d+)"[^>]*>([^<]*)<', proc.stdout)
    assert m, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert m.group(1) == m.group(2) == "3"
    assert "480x320" in m.group(3) and "60x40" in m.group(3)  # natural sizes of the marker PNG and the GIF


@needs_chromium
def test_chromium_screenshot_shows_tables_and_images(tmp_path):
    from PIL import Image

    path = _page(tmp_path)
    shot = tmp_path / "shot.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,3000", path.resolve().as_uri(), tmp=tmp_path / "profile")
    assert shot.exists(), "chromium wrote no screenshot"
    with Image.open(shot) as screenshot:
        img = np.asarray(screenshot.convert("RGB")).astype(int)
    assert img.std() > 10  # not blank
    header = np.all(np.abs(img - (0x1F, 0x4E, 0x79)) <= 3, axis=-1)  # the tables' header colour
    marker = np.all(np.abs(img - MARKER) <= 3, axis=-1)
    assert header.sum() > 2000, "no table header visible"
    assert marker.sum() > 0.7 * 480 * 320, "the magenta figure is not shown at its size"
    rows = np.flatnonzero(header.any(1))
    assert rows.min() < np.flatnonzero(marker.any(1)).min()  # tables come before the figures


def _fake_results():
    """A results dict with the structure :func:`jaxskill.pipeline.run` returns (made-up numbers)."""
    tk, k0 = np.array([1500.0, 1700.0, 900.0]), np.array([210.0, 240.0, 130.0])
    levels = [0.1, 0.3, 0.5]
    true_k = [(tk * s + k0).tolist() for s in levels]
    task = {"band_lb": 10.0, "variations": 2, "success_rate": 1.0, "margin_mm_mean": 4.0, "margin_mm_min": 3.0,
            "margin_mm_max": 5.0, "max_tracking_error_mm": 20.0, "peak_band_force_N": 40.0,
            "mean_stiffness_N_per_m": 900.0, "peak_stiffness_z_N_per_m": 1500.0, "damping_ratio": 1.0,
            "nominal_success": True}
    return {"seed": 0, "band_lb": 20.0, "quick": True, "sizes": {"n_trials": 1, "duration": 15.0},
            "identification": {"levels": levels, "K": [[k * 1.02 for k in row] for row in true_k],
                               "B": [[10.0, 11.0, 12.0]] * 3, "true_K": true_k, "true_B": [[10.0, 11.0, 12.0]] * 3,
                               "accepted_windows": [[40]] * 3, "K_max_rel_error": 0.02, "B_max_rel_error": 0.0},
            "emg_map": {"T_K": tk.tolist(), "K0": k0.tolist(), "r2": [0.99] * 3, "true_T_K": tk.tolist(),
                        "true_K0": k0.tolist(), "S": [0.1, 0.3, 0.5], "demo_stiffness_rmse_N_per_m": [5.0] * 3,
                        "demo_stiffness_rel_rmse": 0.05, "demo_stiffness_rel_rmse_true_map": 0.04},
            "skill": {"dmp_position_rmse_mm": 1.0, "n_basis": 50, "duration_s": 5.0, "demo_samples": 501},
            "tasks": {"reproduction (10 lb, x1)": task, "tuned (Adam), 20 lb": dict(task, damping_ratio=0.8)},
            "tuning": {"train_variations": 2, "held_out_variations": 2, "steps": 2, "learning_rate": 0.1,
                       "rollouts": 4, "seconds": 1.0, "loss_history": [2.0, 1.0], "grad_all_finite": True,
                       "train_success_rate": 1.0},
            "seconds": {"identification": 1.0, "total": 2.0}, "plots": []}


def test_pipeline_html_tables(tmp_path):
    """Fast variant: the pipeline's tables from a results dict, on a page."""
    from jaxskill import pipeline

    r = _fake_results()
    tables = pipeline._html_tables(r)
    assert list(tables) == ["Identification vs truth", "sEMG-to-stiffness map K = T_K S + K0",
                            "Skill (DMP of motion and stiffness)", "Band tasks", "Tuning", "Wall time (s)"]
    rows, note = tables["Identification vs truth"]
    assert len(rows) == 6 and rows[1]["K_x (N/m)"] == r["identification"]["true_K"][0][0] and "2.0%" in note
    assert [t["task"] for t in tables["Band tasks"]] == list(r["tasks"])
    text = report.write_html(tmp_path, r, tables=tables).read_text()
    assert text.count("<table>") == 6 and "tuned (Adam), 20 lb" in text


@pytest.mark.slow
def test_pipeline_html_report(tmp_path):
    """The pipeline's page from a finished run: tables, the ellipsoid figures and the animation, all embedded."""
    from jaxskill import pipeline
    from jaxskill.sim import band
    from jaxskill.synth import human

    scene = band.build()
    path = np.asarray(band.reference_path(band.BandGeometry(), 0.02))
    run = {"pos": path, "stiffness": np.tile([800.0, 900.0, 1500.0], (len(path), 1))}
    frames = pipeline.html_report(tmp_path, _fake_results(), subject=human.default_subject(), scene=scene,
                                  target=path, run=run, dt=0.02, frames=6, width=160, height=120,
                                  backend="matplotlib")
    assert frames.backend == "matplotlib" and frames.frames.shape == (6, 120, 160, 3)
    text = (tmp_path / "report.html").read_text()
    assert not re.search(r"https?://", text)
    for section in ("Identification vs truth", "Band tasks", "Tuning", "Rollout animation"):
        assert section in text
    assert text.count("src='data:image/png;base64,") == 2 and text.count("src='data:image/gif;base64,") == 1
    assert "drawn by &#x27;matplotlib&#x27;" in text
    if CHROMIUM:
        proc = _chromium("--virtual-time-budget=5000", "--dump-dom", (tmp_path / "report.html").resolve().as_uri(),
                         tmp=tmp_path / "profile")
        assert re.search(r'data-decoded="3"[^>]*data-total="3"', proc.stdout), proc.stdout[-1500:]
