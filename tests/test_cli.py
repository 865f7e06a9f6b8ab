import csv
import json

import numpy as np
import pytest

from jaxskill import cli, io


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _check_identify_tables(mem_dir, rec_path):
    """The per-window and per-axis tables of `identify` on a simulated recording: positive K near the truth,
    the truth columns, and the per-axis K the mean of the accepted windows."""
    table = (mem_dir / "windows.csv").read_text().splitlines()
    assert table[0].startswith("window,onset [s],axis")
    rec = io.load(rec_path)
    k = np.array([float(r.split(",")[6]) for r in table[1:] if r.endswith("True")])
    assert np.all(k > 0) and len(k) >= 6
    assert np.median(k) < 1.5 * float(np.asarray(rec.truth_K).diagonal().max())
    axes = _rows(mem_dir / "axes.csv")
    assert [r["axis"] for r in axes] == ["X", "Y", "Z"]
    truth = np.asarray(rec.truth_K).diagonal()
    np.testing.assert_allclose([float(r["true K [N/m]"]) for r in axes], truth, rtol=1e-6)
    win = _rows(mem_dir / "windows.csv")
    for r in axes:
        ks = [float(w["K [N/m]"]) for w in win if w["axis"] == r["axis"] and w["accepted"] == "True"]
        assert int(r["n accepted"]) == len(ks)
        assert float(r["K [N/m]"]) == pytest.approx(np.mean(ks), rel=1e-5)
    return axes


def test_simulate_then_identify(tmp_path, capsys):
    rec_path = tmp_path / "trial.npz"
    assert cli.main(["simulate", str(rec_path), "--duration", "12", "--cocontraction", "0.3"]) == 0
    assert cli.main(["identify", str(rec_path), "--discard", "2"]) == 0
    out = capsys.readouterr().out
    assert "true K" in out
    mem_dir = tmp_path / "trial.identify"
    _check_identify_tables(mem_dir, rec_path)
    for f in ("k_windows.png", "fits.png"):
        assert (mem_dir / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (mem_dir / "import.json").exists()


@pytest.mark.slow
def test_simulate_bag_then_identify_and_fit_dmp(tmp_path, capsys):
    """`jaxskill simulate --bag` -> `identify` on the .npz and on the bag (devices at their own rates, the
    sEMG clock 50 ms ahead and corrected) -> the same per-axis K; then `fit-dmp` on both."""
    rec_path, bag = tmp_path / "trial.npz", tmp_path / "trial_bag"
    assert cli.main(["simulate", str(rec_path), "--duration", "12", "--cocontraction", "0.3",
                     "--bag", str(bag), "--bag-offsets", "emg=0.05"]) == 0
    assert "emg clock +50 ms" in capsys.readouterr().out
    assert cli.main(["identify", str(rec_path), "--discard", "2"]) == 0
    out = capsys.readouterr().out
    assert "true K" in out
    mem_dir = tmp_path / "trial.identify"
    axes = _check_identify_tables(mem_dir, rec_path)
    for f in ("k_windows.png", "fits.png"):
        assert (mem_dir / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (mem_dir / "import.json").exists()

    out_bag = tmp_path / "bag_out"
    assert cli.main(["identify", str(bag), "--protocol", "sin2", "--discard", "2", "--offsets", "/emg=0.05",
                     "--out", str(out_bag)]) == 0
    out = capsys.readouterr().out
    assert "clock corrected by -0.050000 s" in out and "events <- /perturbation/events: 12 onset(s)" in out
    rep = json.loads((out_bag / "import.json").read_text())
    assert rep["streams"]["emg"]["correction"] == 0.05
    assert rep["streams"]["position"]["fs"] == pytest.approx(240.0)
    assert rep["streams"]["joint_angles"]["fs"] == pytest.approx(200.0)
    k_bag = np.array([float(r["K [N/m]"]) for r in _rows(out_bag / "axes.csv")])
    k_mem = np.array([float(r["K [N/m]"]) for r in axes])
    assert [r["n accepted"] for r in _rows(out_bag / "axes.csv")] == [r["n accepted"] for r in axes]
    np.testing.assert_allclose(k_bag, k_mem, rtol=0.02)  # 12 s only; 1 % on 30 s: test_io_import
    assert (out_bag / "k_windows.png").exists() and (out_bag / "fits.png").exists()

    # fit-dmp on the recording and on the bag: model + reproduction plot, the same trajectory
    assert cli.main(["fit-dmp", str(rec_path), "--n-basis", "30"]) == 0
    assert cli.main(["fit-dmp", str(bag), "--n-basis", "30", "--out", str(tmp_path / "bag.dmp.npz")]) == 0
    out = capsys.readouterr().out
    assert "reproduction plot" in out
    for stem in ("trial.dmp", "bag.dmp"):
        assert (tmp_path / f"{stem}.npz").exists()
        assert (tmp_path / f"{stem}.png").read_bytes()[:4] == b"\x89PNG"
    from jaxskill import dmp

    (a, _), (b, _) = dmp.load(tmp_path / "trial.dmp.npz"), dmp.load(tmp_path / "bag.dmp.npz")
    np.testing.assert_allclose(np.asarray(b.goal), np.asarray(a.goal), atol=2e-4)  # m: same endpoint path


def test_identify_missing_file_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["identify", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err


# --------------------------------------------------------------------------- malformed input through the CLI


def _dev(a, dtype=None):
    """Host data as a JAX array in JAX's dtype, cast on the host (a conversion in JAX compiles a program)."""
    import jax.numpy as jnp

    a = np.asarray(a, jnp.result_type(float) if dtype is None else dtype)
    return jnp.asarray(a, a.dtype)


def _small_recording():
    t = np.arange(3000) / 1000.0
    pos = 0.01 * np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)
    force = np.stack([np.cos(3 * t), np.sin(t), 0 * t + 1], axis=1)
    return io.Recording(time=_dev(t), position=_dev(pos), force=_dev(force), fs=1000.0,
                        event_time=_dev([0.5, 1.5]), event_axis=_dev([0, 2], np.int32),
                        event_sign=_dev([1, -1], np.int32), protocol="sin2")


def _fails(argv, capsys, *patterns):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    for p in patterns:
        assert p in err, (p, err)
    return err


def test_cli_malformed_inputs_fail_cleanly(tmp_path, capsys):
    from jaxskill.io import to_rosbag

    bag = to_rosbag(_small_recording(), tmp_path / "small", rates={"force": 1000.0, "position": 240.0})
    out = tmp_path / "out"
    # a missing topic: the file, the role, the type it needs and what the bag has
    _fails(["identify", str(bag), "--map", "force=/wrench,position=/tool/pose", "--out", str(out)], capsys,
           "small: topic '/wrench' (for force, expected geometry_msgs/msg/WrenchStamped) is not in the bag",
           "available: /ft/wrench (geometry_msgs/msg/WrenchStamped)")
    # a topic of the wrong type
    _fails(["identify", str(bag), "--map", "force=/tool/pose,position=/ft/wrench", "--out", str(out)], capsys,
           "'/tool/pose' has type geometry_msgs/msg/PoseStamped, but force needs geometry_msgs/msg/WrenchStamped")
    # no events anywhere
    _fails(["identify", str(bag), "--map", "force=/ft/wrench,position=/tool/pose", "--protocol", "sin2",
            "--out", str(out)], capsys, "no perturbation events", "--events FILE")
    # a truncated bag
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    _fails(["identify", str(bag), "--protocol", "sin2", "--out", str(out)], capsys,
           "small: not a readable ROS 1 or ROS 2 bag -- truncated or corrupt?")
    _fails(["fit-dmp", str(bag), "--out", str(tmp_path / "m.npz")], capsys, "truncated or corrupt")
    # a C3D without analog channels
    import ezc3d

    c = ezc3d.c3d()
    pts = np.zeros((4, 1, 50))
    pts[3] = 1.0
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("hand",)
    c["data"]["points"] = pts
    c3d = tmp_path / "markers.c3d"
    c.write(str(c3d))
    _fails(["identify", str(c3d), "--protocol", "sin2", "--out", str(out)], capsys,
           "markers.c3d: the file has no analog channels", "force expects analog channel(s) ['Fx', 'Fy', 'Fz']")
    # a CSV export with an unknown column, and a malformed column map
    exp = tmp_path / "export.csv"
    exp.write_text("t,Fx,Fy,Fz,X,Y,Z\n" + "".join(f"{i / 100},{i},0,0,0,0,{i}\n" for i in range(100)))
    _fails(["identify", str(exp), "--columns", "time=t,force=Fx+Fy+Fq,position=X+Y+Z", "--out", str(out)], capsys,
           "export.csv: column 'Fq' (for force) not found; available columns: ['t', 'Fx'")
    _fails(["identify", str(exp), "--columns", "time=t,force", "--out", str(out)], capsys,
           "--map: expected KEY=VALUE entries")
    _fails(["fit-dmp", str(exp), "--columns", "time=t,force=Fx+Fy+Fz,position=X+Y+W",
            "--out", str(tmp_path / "m.npz")], capsys, "column 'W' (for position) not found")
    # nothing was written by any of the failures
    assert not out.exists() and not (tmp_path / "m.npz").exists() and not (tmp_path / "m.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export.csv", "markers.c3d", "small"]


def test_cli_csv_export_with_events_file(tmp_path, capsys):
    """A CSV export through --columns/--units and an events file: the per-window table lists exactly the
    given events (onsets relative to the first common sample)."""
    rec = _small_recording()
    t = np.asarray(rec.time, np.float64) + 10.0  # the export's clock starts at 10 s
    p, f = np.asarray(rec.position), np.asarray(rec.force)
    exp = tmp_path / "export.csv"
    exp.write_text("Time [ms];X (mm);Y (mm);Z (mm);Fx;Fy;Fz\n" + "".join(
        f"{ti * 1e3:.3f};{a * 1e3:.6f};{b * 1e3:.6f};{c * 1e3:.6f};{d:.6f};{e:.6f};{g:.6f}\n"
        for ti, (a, b, c), (d, e, g) in zip(t, p, f)))
    ev = tmp_path / "events.csv"
    ev.write_text("onset [s],axis,sign\n10.5,X,1\n11.5,Z,-1\n")
    out = tmp_path / "res"
    assert cli.main(["identify", str(exp), "--protocol", "sin2", "--discard", "0", "--columns",
                     "time=Time [ms],position=X (mm)+Y (mm)+Z (mm),force=Fx+Fy+Fz", "--units", "time=ms,position=mm",
                     "--events", str(ev), "--out", str(out)]) == 0
    win = _rows(out / "windows.csv")
    assert [(float(w["onset [s]"]), w["axis"], w["sign"]) for w in win] == [(0.5, "X", "1"), (1.5, "Z", "-1")]
    rep = json.loads((out / "import.json").read_text())
    assert rep["t0"] == pytest.approx(10.0) and rep["events"]["n"] == 2


def _mass_spring_recording(M=1.5, B=30.0, K=400.0):
    """sin^2 displacements (Zhang et al. 2025 eq. 11) of a hand that is exactly f = M a + B v + K e per axis."""
    import jax

    from jaxskill.synth.perturb import sin2_profile

    fs, n = 1000.0, 6000
    t = np.arange(n) / fs
    onsets, axis, sign = np.arange(1.0, 6.0), np.array([0, 1, 2, 0, 1]), np.array([1, -1, 1, -1, 1])
    e = np.zeros((n, 3))
    profile = jax.jit(lambda t: sin2_profile(t, 0.01, 0.4))  # one program for the five pulses
    for t0, a, sg in zip(onsets, axis, sign):
        e[:, a] += sg * np.asarray(profile(_dev(t - t0)))
    v = np.gradient(e, 1 / fs, axis=0)
    acc = np.gradient(v, 1 / fs, axis=0)
    f = M * acc + B * v + K * e
    eye = np.eye(3)
    return io.Recording(time=_dev(t), position=_dev(e), force=_dev(f), fs=fs, event_time=_dev(onsets),
                        event_axis=_dev(axis, np.int32), event_sign=_dev(sign, np.int32), truth_M=_dev(M * eye),
                        truth_B=_dev(B * eye), truth_K=_dev(K * eye), protocol="sin2")


def test_cli_small_bag_identify_and_fit_dmp(tmp_path, capsys):
    """A known mass-spring-damper hand written as a bag (F/T 1 kHz, pose 240 Hz, events topic):
    `identify` recovers its K from the bag, writes both tables, the plots and the import report;
    `fit-dmp` reads the same bag."""
    from jaxskill.io import to_rosbag

    rec = _mass_spring_recording()
    bag = to_rosbag(rec, tmp_path / "hand", rates={"force": 1000.0, "position": 240.0}, latency=0.002)
    assert cli.main(["identify", str(bag), "--protocol", "sin2", "--discard", "0"]) == 0
    out = tmp_path / "hand.identify"
    assert sorted(p.name for p in out.iterdir()) == [".jaxskill-output.json", "axes.csv", "fits.png", "import.json",
                                                     "k_windows.png", "windows.csv"]  # the marker: identify's own
    axes = _rows(out / "axes.csv")
    assert [int(r["n accepted"]) for r in axes] == [2, 2, 1]
    from jaxskill import identify

    k_bag = [float(r["K [N/m]"]) for r in axes]
    np.testing.assert_allclose(k_bag, np.asarray(identify.identify(rec).K), rtol=0.01)  # pose at 240 Hz vs 1 kHz
    np.testing.assert_allclose(k_bag, 400.0, rtol=0.03)  # the 15 ms Savitzky-Golay bias is ~1.6 % here
    np.testing.assert_allclose([float(r["B [N s/m]"]) for r in axes], 30.0, rtol=0.05)
    win = _rows(out / "windows.csv")
    assert [float(w["onset [s]"]) for w in win] == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0], abs=1e-6)
    rep = json.loads((out / "import.json").read_text())
    assert rep["streams"]["position"]["fs"] == pytest.approx(240.0) and rep["clean"]
    assert cli.main(["fit-dmp", str(bag), "--channels", "position,force", "--n-basis", "40"]) == 0
    assert "x 6 dims (position, force)" in capsys.readouterr().out
    assert (tmp_path / "hand.dmp.npz").exists() and (tmp_path / "hand.dmp.png").exists()


def test_identify_with_partial_ground_truth(tmp_path, capsys):
    """A recording may hold truth_K without truth_M and truth_B (validate accepts each on its own): `identify`
    writes a truth column for each one present (it used to index the missing ones and fail)."""
    import equinox as eqx

    rec = eqx.tree_at(lambda r: (r.truth_M, r.truth_B), _mass_spring_recording(), (None, None),
                      is_leaf=lambda x: x is None)
    io.save_npz(rec, tmp_path / "k_only.npz")
    assert cli.main(["identify", str(tmp_path / "k_only.npz"), "--discard", "0"]) == 0
    assert "true K" in capsys.readouterr().out
    axes = _rows(tmp_path / "k_only.identify" / "axes.csv")
    assert list(axes[0]) == ["axis", "n accepted", "n windows", "M [kg]", "B [N s/m]", "K [N/m]", "true K [N/m]"]
    assert [float(r["true K [N/m]"]) for r in axes] == [400.0, 400.0, 400.0]


def test_identify_help_explains_sources_and_outputs(capsys):
    with pytest.raises(SystemExit):
        cli.main(["identify", "--help"])
    text = capsys.readouterr().out
    for s in ("axes.csv", "windows.csv", "k_windows.png", "import.json", "--map", "--offsets", "--events", "C3D"):
        assert s in text, s
