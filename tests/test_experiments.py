"""The experiments run end to end at --quick size and write every number they print."""

import json

import numpy as np
import pytest
from conftest import load_experiment as _load


@pytest.mark.slow  # an end-to-end run (about 4 min on 2 cores); its kernels have fast tests of their own
def test_identification_quick(tmp_path):
    res = _load("identification").main(["--quick", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["K"] == res["K"] and len(saved["K"]) == 3
    assert (tmp_path / "emg_stiffness.png").stat().st_size > 10_000
    assert (tmp_path / "window_length.png").stat().st_size > 10_000
    # X and Y above Z, K rising with activation, as Zhang et al. 2025 Table 1
    import numpy as np

    K = np.asarray(saved["K"])
    assert np.all(np.diff(K, axis=0) > 0) and np.all(K[:, 2] < K[:, :2].min(axis=1))
    # Srivastava 2025 Fig. 2: the six poses at low and high co-contraction, identified per-axis K vs the true K
    import jax
    from PIL import Image

    from jaxskill.synth import human

    poses = saved["poses"]
    Kp, Kt = np.asarray(poses["K"]), np.asarray(poses["true_K"])
    assert Kp.shape == (2, 6, 3) and Kt.shape == (2, 6, 3, 3)
    arm = human.default_subject()
    for i, lv in enumerate(poses["levels"]):  # the truth is the subject's endpoint K at each pose
        ref = jax.vmap(lambda q, c=lv: human.endpoint_impedance(arm, q, c).K)(human.POSES_SRIVASTAVA2025)
        np.testing.assert_allclose(Kt[i], np.asarray(ref), rtol=1e-4)
    diag = np.diagonal(Kt, axis1=-2, axis2=-1)
    assert np.all(diag[1] > diag[0]) and np.all(np.isfinite(Kp))
    assert np.median(np.abs(Kp / diag - 1)) < 0.08 and np.max(np.abs(Kp / diag - 1)) < 0.3
    with Image.open(tmp_path / "stiffness_poses.png") as sheet:
        assert sheet.height > 2 * sheet.width / 3  # three rows of panels: truth, then each level
        assert len(np.unique(np.asarray(sheet.convert("RGB")).reshape(-1, 3), axis=0)) > 50


@pytest.mark.slow
@pytest.mark.xdist_group("readme")
def test_wrist_tooling(readme_run):
    """The README's ``jaxskill experiments --only wrist_tooling --quick`` (the run is small either way)."""
    res = json.loads((readme_run.folder / "runs" / "experiments" / "wrist_tooling" / "results.json").read_text())
    assert abs(res["robot"]["k"] / 10 - 1) < 0.02 and abs(res["robot"]["b"] / 1.9 - 1) < 0.02
    emg = [res["human"][str(f)]["emg"] for f in (3, 5, 7, 9)]
    k = [res["human"][str(f)]["ours"] for f in (3, 5, 7, 9)]
    assert all(x < y for x, y in zip(emg, emg[1:])) and all(x < y for x, y in zip(k, k[1:]))


@pytest.mark.slow
def test_elastic_band_quick(tmp_path):
    res = _load("elastic_band").main(["--quick", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(res))
    rates = {name: r["success_rate"] for name, r in saved["tasks"].items()}
    assert rates == {"reproduction": 1.0, "subtask 1": 0.0, "subtask 2": 1.0}
    for fig in ("fig10_reproduction.png", "fig11_generalization.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


@pytest.mark.slow
def test_hsmm_pushing_quick(tmp_path):
    res = _load("hsmm_pushing").main(["--quick", "--out", str(tmp_path)])
    c = json.loads((tmp_path / "results.json").read_text())["conditions"]
    assert c == json.loads(json.dumps(res["conditions"]))
    assert c["condition 1"]["success_rate"] == 1.0 and c["condition 2"]["success_rate"] == 0.0
    assert c["condition 3"]["success_rate"] == 1.0
    assert c["condition 3"]["force_std_in_contact_N"] > c["condition 1"]["force_std_in_contact_N"]
    assert (tmp_path / "fig8_conditions.png").stat().st_size > 10_000
    # condition 1's nominal reproduction, animated: it pushes both objects, the frames change, the IK
    # that turns its tip path into joint angles is exact (tests/test_render.py checks it independently)
    from PIL import Image, ImageSequence

    anim = json.loads((tmp_path / "results.json").read_text())["info"]["animation"]
    assert anim["pushed"] == [True, True] and anim["ik_max_error_mm"] < 0.1
    with Image.open(tmp_path / "pushing.gif") as gif:
        frames = [np.asarray(f.convert("RGB"), dtype=int) for f in ImageSequence.Iterator(gif)]
        size = gif.size
    assert 40 <= len(frames) == anim["frames"] <= 60 and size == (320, 240)
    assert np.abs(frames[0] - frames[-1]).mean() > 1.0


@pytest.mark.slow
def test_pinn_impedance_quick(tmp_path):
    res = _load("pinn_impedance").main(["--quick", "--no-ablation", "--out", str(tmp_path)])
    saved = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "results").glob("*.json")}
    assert set(saved) == set(res["results"]) and len(saved) == 6  # the Table II configurations
    assert json.loads((tmp_path / "results.json").read_text())["results"].keys() == saved.keys()
    for r in saved.values():
        for where in ("held_out_windows", "held_out_subjects"):
            assert len(r[where]["r2"]) == 3 and r[where]["mean_nmae"] > 0
    assert (tmp_path / "loss_curves.png").stat().st_size > 10_000
    assert (tmp_path / "parity_pinn.png").stat().st_size > 10_000
    assert "Table II analog" in (tmp_path / "tables.txt").read_text()
    # the estimator it writes loads back
    from jaxskill.pinn import training

    model, state, norm, meta = training.load_estimator(tmp_path / "estimator")
    assert meta["architecture"] == "TCNPINN"
    # a second run finds every configuration done and only re-tabulates
    again = _load("pinn_impedance").main(["--quick", "--no-ablation", "--out", str(tmp_path)])
    assert again["results"].keys() == res["results"].keys()
    # --report tabulates the saved results alone (a run copied back from another machine)
    report = _load("pinn_impedance").main(["--report", "--quick", "--no-ablation", "--out", str(tmp_path)])
    assert report["results"] == saved


def test_pinn_impedance_report_needs_results(tmp_path):
    with pytest.raises(SystemExit, match="no results in"):
        _load("pinn_impedance").main(["--report", "--out", str(tmp_path)])


@pytest.mark.slow
def test_water_lifting_quick(tmp_path):
    res = _load("water_lifting").main(["--quick", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(res))
    assert saved["alignment"]["warp_error"] < 0.02 < saved["alignment"]["warp_error_linear"]  # GTW: < 2 % of length
    sk = saved["skill"]
    assert sk["first_two_steps_max_change"] == 0.0 and sk["motion_max_change"] == 0.0
    full, demo = sk["full_bottle_peak"], sk["demonstrated_peak"]
    assert abs(sk["generalized_peak"] - full) < 0.01 < full - demo
    sim = saved["sim"]  # the generalized stiffness carries the full bottle over the obstacle, the demonstrated one not
    assert sim["generalized-full"]["clears"] and not sim["demonstrated-full"]["clears"]
    assert sim["demonstrated-half"]["clears"]
    seg = saved["segmentation"]
    assert 0.0 <= seg["hamming_error"] <= 1.0 and 0.0 <= seg["boundary_f1"] <= 1.0 and seg["distinct_features"] >= 1
    for fig in ("segmentation.png", "alignment.png", "stiffness.png", "lift.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
    from PIL import Image

    with Image.open(tmp_path / "lifting.gif") as gif:
        assert gif.n_frames == sim["animation"]["frames"] >= 20


def test_pinn_impedance_estimator_must_be_a_configuration(tmp_path):
    with pytest.raises(SystemExit, match="--estimator pinn-all-nope: not a configuration"):
        _load("pinn_impedance").main(["--quick", "--estimator", "pinn-all-nope", "--out", str(tmp_path)])
    assert not (tmp_path / "windows.npz").exists()  # refused before any window is made
