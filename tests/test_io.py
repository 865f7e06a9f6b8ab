import dataclasses
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import raises_naming

from jaxskill import io
from jaxskill.synth import human as H
from jaxskill.synth import perturb, trials


@pytest.fixture(scope="module")
def rec():
    sched = perturb.sin2_schedule(jax.random.PRNGKey(0), 3.0)
    return trials.simulate_perturbation_trial(jax.random.PRNGKey(1), H.default_subject(),
                                         jnp.asarray(H.POSTURE_ZHANG2025), 0.3, sched)


def _same(a, b):
    for name in ("time", "position", "force", "emg", "joint_angles", "command", "activation",
                 "event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-12, err_msg=name)
    assert a.protocol == b.protocol and a.fs == pytest.approx(b.fs, rel=1e-5)


def test_npz_roundtrip(rec, tmp_path):
    path = io.save_npz(rec, tmp_path / "trial.npz")
    _same(rec, io.load(path))
    assert not list(tmp_path.glob(".*.tmp"))


def test_csv_roundtrip_with_separate_emg_clock(rec, tmp_path):
    io.save_csv(rec, tmp_path / "trial.csv")
    _same(rec, io.load(tmp_path / "trial.csv"))
    # the same trial with its sEMG on a clock of its own at 2 kHz (each sample twice; built on the host, not
    # simulated again: the writer and the reader are under test here)
    emg = np.repeat(np.asarray(rec.emg), 2, axis=0)
    emg_time = np.asarray(rec.time)[0] + np.arange(emg.shape[0]) / 2000.0
    rec2 = dataclasses.replace(rec, emg=jnp.asarray(emg, emg.dtype), emg_fs=2000.0,
                               emg_time=jnp.asarray(emg_time.astype(rec.time.dtype), rec.time.dtype))
    io.validate(rec2)
    io.save_csv(rec2, tmp_path / "two.csv")
    assert (tmp_path / "two.emg.csv").exists()
    back = io.load(tmp_path / "two.csv")
    assert back.emg.shape == rec2.emg.shape and back.emg_fs == pytest.approx(2000.0, rel=1e-5)


def test_csv_units_are_converted(tmp_path):
    t = np.arange(5) * 10.0  # ms
    rows = ["time [ms],x [mm],y [mm],z [mm],fx [N],fy [N],fz [N]"]
    rows += [f"{ti},{i},0,0,1,0,0" for i, ti in enumerate(t)]
    (tmp_path / "r.csv").write_text("\n".join(rows))
    r = io.load(tmp_path / "r.csv")
    np.testing.assert_allclose(r.time, t / 1000)
    np.testing.assert_allclose(r.position[:, 0], np.arange(5) / 1000)
    assert r.fs == pytest.approx(100.0)


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.update(time=d["time"][::-1].copy()), "strictly increasing"),
    (lambda d: d.update(force=d["force"][:-1]), "'force' must have"),
    (lambda d: d["position"].__setitem__((3, 1), np.nan), "'position' has a non-finite"),
    (lambda d: d.pop("force"), "required field 'force'"),
])
def test_npz_validation_names_the_field(rec, tmp_path, edit, match):
    path = io.save_npz(rec, tmp_path / "ok.npz")
    with np.load(path) as data:
        d = {k: np.array(data[k]) for k in data.files}
    edit(d)
    np.savez(tmp_path / "bad.npz", **d)
    with raises_naming(match.split("'")[1] if "'" in match else "time", match):
        io.load(tmp_path / "bad.npz")


def test_unknown_units_and_columns(tmp_path, rec):
    path = io.save_npz(rec, tmp_path / "ok.npz")
    with np.load(path) as data:
        d = {k: np.array(data[k]) for k in data.files}
    meta = json.loads(str(d["__meta__"]))
    meta["units"]["force"] = "lbf"
    d["__meta__"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "u.npz", **d)
    with pytest.raises(ValueError, match="unit 'lbf'"):
        io.load(tmp_path / "u.npz")
    (tmp_path / "c.csv").write_text("time [s],x [m],y [m],z [m],fx [N],fy [N],fz [N],temp [C]\n0,0,0,0,0,0,0,1\n")
    with pytest.raises(ValueError, match="unknown column 'temp'"):
        io.load(tmp_path / "c.csv")
    (tmp_path / "d.csv").write_text("time,x [m],y [m],z [m],fx [N],fy [N],fz [N]\n0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match="has no unit"):
        io.load(tmp_path / "d.csv")


def test_missing_and_truncated_files(tmp_path, rec):
    with pytest.raises(FileNotFoundError):
        io.load(tmp_path / "nope.npz")
    path = io.save_npz(rec, tmp_path / "t.npz")
    data = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="trunc.npz"):
        io.load(tmp_path / "trunc.npz")
    with pytest.raises(ValueError, match="unknown recording format"):
        io.load(tmp_path / "x.mat")


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")

    def fail(tmp):
        Path(tmp).write_text("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        io.atomic_write(target, fail)
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_atomic_write_gives_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        out = io.atomic_write(tmp_path / "g.txt", lambda tmp: Path(tmp).write_text("new"))
    finally:
        os.umask(old)
    assert out.read_text() == "new" and (out.stat().st_mode & 0o777) == 0o644
