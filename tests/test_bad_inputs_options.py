"""Bad input through the ``jaxskill`` CLI (issue 33, parts 3-5), by class: numeric options (NaN, inf, out of
range, not an integer), option values checked before any work (offsets, sizes, output kinds), files (list JSON,
truncated or corrupt npz and window sets, wrong kinds), time offsets (t0 = 0, 1e3, 1.7e9 s) and Ctrl-C.

Each failing case asserts exit code 2 (130 for Ctrl-C), one line on stderr starting ``error:`` that names the
culprit, and that every file in tmp_path before the call is byte-identical after it. The CLI runs in-process and
almost every case fails in argument parsing or loading, before any simulation.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from jaxskill import cli, io


def _run(argv, capsys) -> tuple[int, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as e:  # argparse's errors
        code = e.code
    assert isinstance(code, int)
    return code, capsys.readouterr().err


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _dev(a, dtype=None):
    import jax.numpy as jnp

    a = np.asarray(a, jnp.result_type(float) if dtype is None else dtype)
    return jnp.asarray(a, a.dtype)


def _recording(t0: float = 0.0, n: int = 3000):
    t = np.arange(n) / 1000.0
    pos = 0.01 * np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)
    force = np.stack([np.cos(3 * t), np.sin(t), 0 * t + 1], axis=1)
    return io.Recording(time=_dev(t), position=_dev(pos), force=_dev(force), fs=1000.0,
                        event_time=_dev([0.5, 1.5]), event_axis=_dev([0, 2], np.int32),
                        event_sign=_dev([1, -1], np.int32), protocol="sin2", t0=t0)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """Good and bad input files, made once; each test works on a copy in its own tmp_path."""
    d = tmp_path_factory.mktemp("inputs")
    io.save_npz(_recording(), d / "good.npz")
    io.save_csv(_recording(), d / "good.csv")
    raw = (d / "good.npz").read_bytes()
    (d / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (d / "empty.npz").write_bytes(b"")
    (d / "garbage.npz").write_bytes(b"not a zip file at all" * 10)
    # a member's compressed bytes flipped: the archive's directory is intact, the member fails its CRC
    flipped = bytearray(raw)
    with zipfile.ZipFile(d / "good.npz") as z:
        info = z.getinfo("time.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40
    flipped[start:start + 16] = bytes(b ^ 0xFF for b in flipped[start:start + 16])
    (d / "flipped.npz").write_bytes(bytes(flipped))
    for name, meta in (("meta_list", "[1, 2]"), ("meta_bad", "{not json"), ("meta_t0", '{"t0": "soon"}')):
        with np.load(d / "good.npz") as z:
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
        np.savez(d / f"{name}.npz", __meta__=np.array(meta), **arrays)
    with np.load(d / "good.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
    np.savez(d / "axis_frac.npz", __meta__=np.array('{"protocol": "sin2"}'),
             **{**arrays, "event_axis": np.array([0.0, 1.7])})
    for name, side in (("side_list", "[1, 2, 3]"), ("side_bad", "{oops"),
                       ("side_axis", json.dumps({"protocol": "sin2", "event_time": [0.5], "event_axis": [1.7],
                                                 "event_sign": [1]})),
                       ("side_sign", json.dumps({"protocol": "sin2", "event_time": [0.5], "event_axis": [1],
                                                 "event_sign": [0.5]}))):
        shutil.copy(d / "good.csv", d / f"{name}.csv")
        (d / f"{name}.json").write_text(side)
    # a CSV export (imported through --map) and events files
    t = np.arange(2000) / 1000.0
    rows = "\n".join(f"{x:.6f},{np.sin(x):.6f},{np.cos(x):.6f},{x:.6f},1,2,3" for x in t)
    (d / "export.csv").write_text("t,X,Y,Z,Fx,Fy,Fz\n" + rows + "\n")
    (d / "ev_axis.csv").write_text("onset,axis,sign\n0.5,1.7,1\n")
    (d / "ev_sign.csv").write_text("onset,axis,sign\n0.5,X,0.5\n")
    (d / "ev_nan.csv").write_text("onset,axis,sign\nnan,X,1\n")
    (d / "ev_header.csv").write_text("when,axis\n0.5,X\n")
    np.savez(d / "not_windows.npz", x=np.zeros(3))
    (d / "windows_trunc.npz").write_bytes(raw[: len(raw) // 3])
    (d / "traj.txt").write_text("x,y\n1,2\n")
    (d / "traj_text.csv").write_text("time,x\n0,a\n1,b\n2,c\n")
    (d / "a_folder.npz").mkdir()
    (d / "a_file").write_text("I am a file\n")
    return d


@pytest.fixture
def work(files, tmp_path):
    for p in files.iterdir():
        (shutil.copytree if p.is_dir() else shutil.copy)(p, tmp_path / p.name)
    return tmp_path


def _fails(argv, culprit, capsys, root: Path, code: int = 2) -> str:
    before = _snapshot(root)
    got, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert got == code, (argv, got, err)
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert culprit.lower() in lines[0].lower(), (culprit, err)
    assert _snapshot(root) == before, "a pre-existing file changed"
    print("MSG", lines[0], file=__import__("sys").__stdout__)
    return lines[0]


# --------------------------------------------------------------------------- numeric options

_OPTIONS = [
    # (command and its positional, option, bad value)
    *[(["simulate", "{w}/x.npz"], "--duration", v) for v in ("nan", "inf", "0", "-1", "abc", "-inf")],
    *[(["simulate", "{w}/x.npz"], "--fs", v) for v in ("nan", "0", "-5", "inf", "1e400")],
    *[(["simulate", "{w}/x.npz"], "--cocontraction", v) for v in ("5", "nan", "-0.1", "1.01", "inf")],
    *[(["simulate", "{w}/x.npz"], "--subject", v) for v in ("1.5", "-1", "nan", "x")],
    *[(["simulate", "{w}/x.npz"], "--seed", v) for v in (str(2**63), "1.5", "-1", "nan", "1e30", "inf")],
    *[(["identify", "{w}/good.npz"], "--discard", v) for v in ("nan", "inf", "-1", "-0.5")],
    *[(["identify", "{w}/good.npz"], "--fs", v) for v in ("nan", "0", "-1000")],
    *[(["train-pinn", "{w}/run"], "--subjects", v) for v in ("0", "1.5")],
    *[(["train-pinn", "{w}/run"], "--lam", v) for v in ("nan", "inf", "-0.1")],
    *[(["train-pinn", "{w}/run"], "--epochs", v) for v in ("0", "2.5", "nan")],
    (["train-pinn", "{w}/run"], "--patience", "0"),
    *[(["train-pinn", "{w}/run"], "--batch-size", v) for v in ("0", "1.5")],
    (["train-pinn", "{w}/run"], "--seed", str(2**64)),
    (["pipeline"], "--seed", "1.5"),
    *[(["pipeline"], "--band", v) for v in ("0", "nan")],
    *[(["fit-dmp", "{w}/good.npz"], "--dt", v) for v in ("0", "nan", "inf")],
    *[(["fit-dmp", "{w}/good.npz"], "--n-basis", v) for v in ("0", "2.5")],
    *[(["fit-dmp", "{w}/good.npz"], "--reg", v) for v in ("nan", "-1", "inf")],
    (["fit-dmp", "{w}/good.npz"], "--fs", "nan"),
    (["tune"], "--band", "nan"),
    (["tune"], "--train", "0"),
    (["tune"], "--test", "1.5"),
    (["tune"], "--steps", "0"),
    *[(["tune"], "--lr", v) for v in ("0", "nan")],
    (["tune"], "--seed", "-1"),
    *[(["experiments"], "--fields", v) for v in ("-1", "1.5")],
]


@pytest.mark.parametrize(("cmd", "option", "value"), _OPTIONS,
                         ids=[f"{c[0]}{o}={v}" for c, o, v in _OPTIONS])
def test_numeric_option_refused(cmd, option, value, work, capsys):
    argv = [c.replace("{w}", str(work)) for c in cmd] + [f"{option}={value}"]
    line = _fails(argv, option, capsys, work)
    assert repr(value) in line  # what came


def test_numeric_options_accept_their_range(work):
    """The edges of each range parse (nothing runs: parse_args only)."""
    p = cli.build_parser()
    a = p.parse_args(["simulate", "x.npz", "--cocontraction", "1", "--seed", str(2**63 - 1), "--subject", "2.0"])
    assert (a.cocontraction, a.seed, a.subject) == (1.0, 2**63 - 1, 2)
    assert p.parse_args(["fit-dmp", "t.csv", "--reg", "0", "--n-basis", "1e1"]).n_basis == 10
    assert p.parse_args(["identify", "r.npz", "--discard", "0"]).discard == 0.0


# --------------------------------------------------------------------------- values checked before any work

_BEFORE_WORK = [
    (["identify", "{w}/good.npz", "--offsets", "/emg=nan"], "--offsets"),
    (["identify", "{w}/good.npz", "--offsets", "/emg=inf"], "--offsets"),
    (["identify", "{w}/good.npz", "--offsets", "/emg=soon"], "--offsets"),
    (["simulate", "{w}/x.npz", "--duration", "1e12", "--fs", "1e6"], "--duration"),
    (["simulate", "{w}/x.npz", "--duration", "1e300", "--fs", "1e300"], "--duration"),
    (["simulate", "{w}/x.npz", "--duration", "0.001", "--fs", "1"], "--duration"),
    (["simulate", "{w}/x.npz", "--bag", "{w}/bag", "--bag-rates", "emg=nan"], "--bag-rates"),
    (["simulate", "{w}/x.npz", "--bag", "{w}/bag", "--bag-rates", "force=0"], "--bag-rates"),
    (["simulate", "{w}/x.npz", "--bag", "{w}/bag", "--bag-offsets", "emg=inf"], "--bag-offsets"),
    (["simulate", "{w}/a_folder.npz"], "OUT"),
    (["simulate", "{w}/x.npz", "--bag", "{w}/a_file"], "--bag"),
    (["identify", "{w}/good.npz", "--out", "{w}/a_file"], "--out"),
    (["train-pinn", "{w}/a_file"], "OUT"),
    (["pipeline", "--out", "{w}/a_file"], "--out"),
    (["tune", "--out", "{w}/a_file"], "--out"),
    (["experiments", "--out", "{w}/a_file"], "--out"),
    (["fit-dmp", "{w}/good.npz", "--out", "{w}/a_folder.npz"], "--out"),
]


@pytest.mark.parametrize(("argv", "culprit"), _BEFORE_WORK, ids=[" ".join(a[:1] + a[2:]) for a, _ in _BEFORE_WORK])
def test_checked_before_work(argv, culprit, work, capsys):
    _fails([a.replace("{w}", str(work)) for a in argv], culprit, capsys, work)


# --------------------------------------------------------------------------- files

_FILES = [
    (["identify", "{w}/truncated.npz"], "truncated.npz"),
    (["identify", "{w}/empty.npz"], "empty.npz"),
    (["identify", "{w}/garbage.npz"], "garbage.npz"),
    (["identify", "{w}/flipped.npz"], "flipped.npz"),
    (["identify", "{w}/meta_list.npz"], "meta_list.npz"),
    (["identify", "{w}/meta_bad.npz"], "meta_bad.npz"),
    (["identify", "{w}/meta_t0.npz"], "meta_t0.npz"),
    (["identify", "{w}/axis_frac.npz"], "event_axis"),
    (["identify", "{w}/side_list.csv"], "side_list.json"),
    (["identify", "{w}/side_bad.csv"], "side_bad.json"),
    (["identify", "{w}/side_axis.csv"], "side_axis.json"),
    (["identify", "{w}/side_sign.csv"], "side_sign.json"),
    (["identify", "{w}/missing.npz"], "missing.npz"),
    (["identify", "{w}/a_folder.npz"], "a_folder.npz"),
    (["identify", "{w}/a_file"], "a_file"),
    *[(["identify", "{w}/export.csv", "--map", "time=t,position=X+Y+Z,force=Fx+Fy+Fz", "--protocol", "sin2",
        "--events", f"{{w}}/{ev}"], ev) for ev in ("ev_axis.csv", "ev_sign.csv", "ev_nan.csv", "ev_header.csv",
                                                   "ev_missing.csv")],
    (["identify", "{w}/export.csv", "--map", "[1, 2]"], "--map"),
    (["identify", "{w}/export.csv", "--map", "{bad json"], "--map"),
    (["fit-dmp", "{w}/truncated.npz"], "truncated.npz"),
    (["fit-dmp", "{w}/meta_list.npz"], "meta_list.npz"),
    (["fit-dmp", "{w}/traj.txt"], "traj.txt"),
    (["fit-dmp", "{w}/traj_text.csv"], "traj_text.csv"),
    (["fit-dmp", "{w}/missing.csv"], "missing.csv"),
    (["fit-dmp", "{w}/good.npz", "--channels", "nope"], "nope"),
    (["train-pinn", "{w}/run", "--windows", "{w}/windows_trunc.npz"], "windows_trunc.npz"),
    (["train-pinn", "{w}/run", "--windows", "{w}/not_windows.npz"], "not_windows.npz"),
    (["train-pinn", "{w}/run", "--windows", "{w}/garbage.npz"], "garbage.npz"),
    (["train-pinn", "{w}/run", "--windows", "{w}/a_folder.npz"], "a_folder.npz"),
    (["train-pinn", "{w}/run", "--windows", "{w}/flipped.npz"], "flipped.npz"),
]


@pytest.mark.parametrize(("argv", "culprit"), _FILES, ids=[" ".join(a[:1] + a[2:]) for a, _ in _FILES])
def test_bad_file(argv, culprit, work, capsys):
    _fails([a.replace("{w}", str(work)) for a in argv], culprit, capsys, work)


# --------------------------------------------------------------------------- time offsets

_T0 = (0.0, 1e3, 1.7e9)


def _write(path: Path, header: str, t: np.ndarray, cols: list[np.ndarray]) -> Path:
    body = "\n".join(",".join(repr(float(v)) for v in row) for row in np.column_stack([t, *cols]))
    path.write_text(header + "\n" + body + "\n")
    return path


def _arm(n: int = 1500):
    s = np.arange(n) / 1000.0
    return s, [0.01 * np.sin(2 * np.pi * s), 0.01 * np.cos(2 * np.pi * s), 0.01 * s]


@pytest.mark.parametrize("t0", _T0)
def test_csv_export_at_offset(t0, tmp_path):
    s, pos = _arm()
    p = _write(tmp_path / "e.csv", "t,X,Y,Z,Fx,Fy,Fz", t0 + s, pos + [np.cos(s)] * 3)
    rec, rep = io.from_csv(p, columns={"time": "t", "position": ["X", "Y", "Z"], "force": ["Fx", "Fy", "Fz"]})
    assert rep.t0 == pytest.approx(t0, abs=1e-6)
    assert float(rec.time[0]) == 0.0 and rec.fs == pytest.approx(1000.0, rel=1e-3)


@pytest.mark.parametrize("t0", _T0)
def test_native_csv_and_npz_at_offset(t0, tmp_path):
    s, pos = _arm()
    p = _write(tmp_path / "r.csv", "time [s],x [m],y [m],z [m],fx [N],fy [N],fz [N]", t0 + s, pos + [np.cos(s)] * 3)
    (tmp_path / "r.json").write_text(json.dumps({"protocol": "sin2", "event_time": [t0 + 0.5], "event_axis": [1],
                                                 "event_sign": [-1]}))
    rec = io.load(p)
    assert rec.t0 == pytest.approx(t0, abs=1e-6) and float(rec.time[0]) == 0.0
    assert rec.fs == pytest.approx(1000.0, rel=1e-6)
    assert rec.event_time is not None and float(rec.event_time[0]) == pytest.approx(0.5, abs=1e-6)  # from t0 too
    back = io.load_npz(io.save_npz(rec, tmp_path / "r.npz"))
    assert back.t0 == rec.t0 and back.fs == pytest.approx(rec.fs, rel=1e-6)
    np.testing.assert_array_equal(np.asarray(back.time), np.asarray(rec.time))
    again = io.load_csv(io.save_csv(rec, tmp_path / "saved.csv") or tmp_path / "saved.csv")  # saved back as a CSV set
    assert again.t0 == rec.t0
    np.testing.assert_array_equal(np.asarray(again.time), np.asarray(rec.time))


@pytest.mark.parametrize("t0", _T0)
def test_fit_dmp_trajectory_at_offset(t0, tmp_path, capsys):
    s, pos = _arm(400)
    p = _write(tmp_path / "traj.csv", "time [s],x,y,z", t0 + s, pos)
    traj = io.load_trajectory(p)
    assert traj.dt == pytest.approx(1e-3, rel=1e-6)
    code, err = _run(["fit-dmp", p, "--n-basis", "10", "--out", tmp_path / "m.npz"], capsys)
    assert code == 0, err
    assert (tmp_path / "m.npz").exists()


# --------------------------------------------------------------------------- Ctrl-C and genuine bugs

def _raise(exc):
    def command(args):
        raise exc

    return command


@pytest.mark.parametrize("command", ["simulate", "identify"])
def test_ctrl_c_is_one_line_and_130(command, monkeypatch, work, capsys):
    from jaxskill.cli import parser

    monkeypatch.setattr(parser, f"_{command}", _raise(KeyboardInterrupt()))
    target = "x.npz" if command == "simulate" else "good.npz"
    _fails([command, work / target], "interrupted", capsys, work, code=130)


def test_named_type_error_is_a_user_error(monkeypatch, work, capsys):
    from jaxskill.cli import parser

    monkeypatch.setattr(parser, "_identify", _raise(TypeError("event_axis must be an integer array, got float.")))
    _fails(["identify", work / "good.npz"], "event_axis", capsys, work)


@pytest.mark.parametrize("exc", [KeyError("oops"), TypeError("unsupported operand type(s) for +: 'int' and 'str'"),
                                 AttributeError("no such thing")], ids=["KeyError", "TypeError", "AttributeError"])
def test_a_genuine_bug_keeps_its_traceback(exc, monkeypatch, work):
    from jaxskill.cli import parser

    monkeypatch.setattr(parser, "_identify", _raise(exc))
    with pytest.raises(type(exc)):
        cli.main(["identify", str(work / "good.npz")])
