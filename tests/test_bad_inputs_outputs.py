"""Nothing a user owns is lost (issue 33, part 1): every command that writes refuses an output that is an input,
that exists and is not its own earlier output, or that is its own but without --force; multi-file outputs are
renamed into place as one unit, so an interrupted write leaves the old set whole (or a set the loader refuses),
and no temporary file survives. Each case checks the exit code, that the message names the culprit, and that
every file that existed before is byte-identical after (a hash snapshot of the test folder).

The CLI is called in-process (an import of JAX per subprocess costs seconds); the recordings are simulated once
per module, short and at a low rate, and copied into each test's folder. One kill test runs a subprocess.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from jaxskill import io
from jaxskill.cli import main
from jaxskill.cli.common import _default_out
from jaxskill.io.outputs import MARKER, TMP_PREFIX

SIM = ["--duration", "8", "--fs", "200"]  # one shape for every simulate: its programs compile once


def run(argv: list[str]) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as err:  # argparse
        return int(err.code or 0)


def snapshot(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under ``root`` (hidden ones too), and symlinks by their target."""
    out = {}
    for dirpath, _, files in os.walk(root):
        for f in files:
            p = Path(dirpath) / f
            rel = str(p.relative_to(root))
            out[rel] = "link:" + os.readlink(p) if p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def assert_kept(before: dict[str, str], root: Path) -> None:
    """Every file of ``before`` is still there, byte for byte, and no temporary of ours is left."""
    after = snapshot(root)
    changed = [k for k, v in before.items() if after.get(k) != v]
    assert not changed, f"pre-existing files changed or gone: {changed}"
    assert not [k for k in after if TMP_PREFIX in k], f"temporaries left: {[k for k in after if TMP_PREFIX in k]}"


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """Own outputs of every kind, made once: a .npz and a .csv recording, a bag, an identify folder, a DMP."""
    d = tmp_path_factory.mktemp("made")
    cwd = os.getcwd()
    os.chdir(d)
    try:
        assert run(["simulate", "trial.npz", *SIM, "--bag", "trial_bag"]) == 0
        assert run(["simulate", "trial.csv", *SIM, "--seed", "1"]) == 0
        assert run(["identify", "trial.npz", "--discard", "1"]) == 0
        assert run(["fit-dmp", "trial.npz", "--n-basis", "10"]) == 0
    finally:
        os.chdir(cwd)
    return d


@pytest.fixture
def ws(made, tmp_path, monkeypatch) -> Path:
    """A fresh copy of ``made`` as the working folder, with some of the user's own files beside it."""
    for p in made.iterdir():
        (shutil.copytree if p.is_dir() else shutil.copy2)(p, tmp_path / p.name)
    (tmp_path / "notes.npz").write_bytes(b"the user's own notes, not a recording")
    (tmp_path / "data.csv").write_text("a,b\n1,2\n")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("\\chapter{results}")
    (tmp_path / "plot.png").write_bytes(b"\x89PNG\r\n\x1a\n user's plot")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# --------------------------------------------------------------------------- refused: exit 2, nothing touched

def _prep_json(ws):
    (ws / "fresh.json").write_text('{"my": "settings"}')  # the side file a new fresh.csv would need


def _prep_link(ws):
    (ws / "link.npz").symlink_to(ws / "trial.npz")


def _prep_hard(ws):
    os.link(ws / "trial.npz", ws / "hard.npz")


def _prep_sub(ws):
    (ws / "sub").mkdir()
    shutil.copy2(ws / "trial.npz", ws / "sub" / "rec.npz")


def _prep_user_identify(ws):
    (ws / "trial.v1.identify").mkdir()
    (ws / "trial.v1.identify" / "mine.txt").write_text("mine")
    shutil.copy2(ws / "trial.npz", ws / "trial.v1.npz")


def _prep_png_only(ws):
    shutil.copy2(ws / "trial.npz", ws / "other.npz")
    (ws / "other.dmp.png").write_bytes(b"\x89PNG\r\n\x1a\n user's")


def _prep_windows(ws):
    (ws / "w.npz").write_bytes(b"window set")


def _prep_deep(ws):
    (ws / "deep").mkdir()


REFUSED = {
    # id: (prepare, argv, the culprit the message names, a phrase of what was expected)
    "simulate-over-user-file": (None, ["simulate", "notes.npz", *SIM], "notes.npz", "not an earlier jaxskill"),
    "simulate-over-user-file-force": (None, ["simulate", "notes.npz", *SIM, "--force"], "notes.npz",
                                      "not an earlier jaxskill"),
    "simulate-over-user-csv": (None, ["simulate", "data.csv", *SIM, "--force"], "data.csv", "not an earlier"),
    "simulate-csv-side-file-of-user": (_prep_json, ["simulate", "fresh.csv", *SIM, "--force"], "fresh.json",
                                       "not an earlier"),
    "simulate-own-no-force": (None, ["simulate", "trial.npz", *SIM], "trial.npz", "--force"),
    "simulate-own-csv-no-force": (None, ["simulate", "trial.csv", *SIM], "trial.csv", "--force"),
    "bag-over-user-folder": (None, ["simulate", "x.npz", *SIM, "--bag", "mine"], "mine", "not an earlier"),
    "bag-over-user-folder-force": (None, ["simulate", "x.npz", *SIM, "--bag", "mine", "--force"], "mine",
                                   "not an earlier"),
    "bag-dot": (None, ["simulate", "x.npz", *SIM, "--bag", "."], ".", "working folder"),
    "bag-dot-force": (None, ["simulate", "x.npz", *SIM, "--bag", ".", "--force"], ".", "working folder"),
    "bag-parent": (None, ["simulate", "x.npz", *SIM, "--bag", "..", "--force"], "..", "working folder"),
    "bag-over-user-file": (None, ["simulate", "x.npz", *SIM, "--bag", "notes.npz"], "notes.npz",
                           "expected a folder"),  # refused as the wrong kind of output before its ownership
    "bag-own-no-force": (None, ["simulate", "x.npz", *SIM, "--bag", "trial_bag"], "trial_bag", "--force"),
    "bag-holds-out": (_prep_deep, ["simulate", "deep/x.npz", *SIM, "--bag", "deep"], "deep", "OUT"),
    "identify-out-user-folder": (None, ["identify", "trial.npz", "--out", "mine"], "mine", "not an earlier"),
    "identify-out-user-folder-force": (None, ["identify", "trial.npz", "--out", "mine", "--force"], "mine",
                                       "not an earlier"),
    # a file given as a folder output is refused as the wrong kind first (the input itself, a link to it)
    "identify-out-is-input": (None, ["identify", "trial.npz", "--out", "trial.npz", "--force"], "trial.npz",
                              "expected a folder"),
    "identify-out-is-input-symlink": (_prep_link, ["identify", "trial.npz", "--out", "link.npz", "--force"],
                                      "link.npz", "expected a folder"),
    "identify-out-holds-input": (_prep_sub, ["identify", "sub/rec.npz", "--out", "sub", "--force"], "sub",
                                 "holds the input"),
    "identify-out-is-bag-input": (None, ["identify", "trial_bag", "--out", "trial_bag", "--force"], "trial_bag",
                                  "is the input"),
    "identify-out-is-events": (None, ["identify", "trial.npz", "--events", "data.csv", "--out", "data.csv"],
                               "data.csv", "expected a folder"),
    "identify-own-no-force": (None, ["identify", "trial.npz", "--discard", "1"], "trial.identify", "--force"),
    "identify-default-is-user-folder": (_prep_user_identify, ["identify", "trial.v1.npz", "--force"],
                                        "trial.v1.identify", "not an earlier"),
    "identify-out-cwd": (None, ["identify", "trial.npz", "--out", ".", "--force"], ".", "holds the input"),
    "fit-dmp-out-is-input": (None, ["fit-dmp", "trial.npz", "--out", "trial.npz"], "trial.npz", "is the input"),
    "fit-dmp-out-is-input-force": (None, ["fit-dmp", "trial.npz", "--out", "trial.npz", "--force"], "trial.npz",
                                   "is the input"),
    "fit-dmp-out-is-input-dotdot": (_prep_deep, ["fit-dmp", "trial.npz", "--out", "deep/../trial.npz"],
                                    "deep/../trial.npz", "is the input"),
    "fit-dmp-out-is-input-hardlink": (_prep_hard, ["fit-dmp", "trial.npz", "--out", "hard.npz", "--force"],
                                      "hard.npz", "is the input"),
    "fit-dmp-out-is-input-symlink": (_prep_link, ["fit-dmp", "link.npz", "--out", "trial.npz", "--force"],
                                     "trial.npz", "is the input"),
    "fit-dmp-csv-input": (None, ["fit-dmp", "trial.csv", "--out", "trial.csv"], "trial.csv", "is the input"),
    "fit-dmp-out-user-file": (None, ["fit-dmp", "trial.npz", "--out", "notes.npz", "--force"], "notes.npz",
                              "not an earlier"),
    "fit-dmp-plot-over-user-png": (_prep_png_only, ["fit-dmp", "other.npz", "--force"], "other.dmp.png",
                                   "not an earlier"),
    "fit-dmp-plot-over-user-png-out": (None, ["fit-dmp", "trial.npz", "--out", "plot.npz"], "plot.png",
                                       "not an earlier"),
    "fit-dmp-out-png": (None, ["fit-dmp", "trial.npz", "--out", "m.png"], "m.png", "another suffix"),
    "fit-dmp-own-no-force": (None, ["fit-dmp", "trial.npz"], "trial.dmp.npz", "--force"),
    "tune-out-user-folder": (None, ["tune", "--quick", "--out", "mine", "--force"], "mine", "not an earlier"),
    "tune-out-cwd": (None, ["tune", "--quick", "--out", "."], ".", "working folder"),
    "pipeline-out-user-folder": (None, ["pipeline", "--quick", "--out", "mine", "--force"], "mine",
                                 "not an earlier"),
    "pipeline-out-own-identify": (None, ["pipeline", "--quick", "--out", "trial.identify", "--force"],
                                  "trial.identify", "not an earlier jaxskill pipeline"),
    "experiments-out-user-folder": (None, ["experiments", "--quick", "--out", "mine"], "mine", "not an earlier"),
    "train-pinn-out-user-folder": (None, ["train-pinn", "mine", "--small"], "mine", "not an earlier"),
    "train-pinn-out-is-windows": (_prep_windows, ["train-pinn", "w.npz", "--windows", "w.npz"], "w.npz",
                                  "expected a folder"),
}


@pytest.mark.parametrize("case", list(REFUSED), ids=list(REFUSED))
def test_refused(case, ws, capsys):
    prepare, argv, culprit, expected = REFUSED[case]
    if prepare is not None:
        prepare(ws)
    before = snapshot(ws)
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err, err
    assert f"{culprit}:" in err and expected in err, err
    assert_kept(before, ws)
    assert snapshot(ws).keys() == before.keys()  # and nothing new written


# --------------------------------------------------------------------------- own earlier outputs under --force

REPLACED = {
    # id: (argv, the file that must differ after, the paths (prefixes) the command may change)
    "simulate-npz": (["simulate", "trial.npz", *SIM, "--seed", "3", "--force"], "trial.npz", ["trial.npz"]),
    "simulate-csv": (["simulate", "trial.csv", *SIM, "--seed", "3", "--force"], "trial.csv",
                     ["trial.csv", "trial.json"]),
    "simulate-bag": (["simulate", "x.npz", *SIM, "--seed", "3", "--bag", "trial_bag", "--force"],
                     "trial_bag/trial_bag.db3", ["trial_bag/"]),
    "identify": (["identify", "trial.csv", "--discard", "1", "--out", "trial.identify", "--force"],
                 "trial.identify/windows.csv", ["trial.identify/"]),
    "fit-dmp": (["fit-dmp", "trial.npz", "--n-basis", "12", "--force"], "trial.dmp.npz",
                ["trial.dmp.npz", "trial.dmp.png"]),
}


@pytest.mark.parametrize("case", list(REPLACED), ids=list(REPLACED))
def test_own_output_replaced_with_force(case, ws, capsys):
    argv, changed, may_change = REPLACED[case]
    before = snapshot(ws)
    assert run(argv) == 0, capsys.readouterr().err
    assert snapshot(ws)[changed] != before[changed]
    assert_kept({k: v for k, v in before.items() if not k.startswith(tuple(may_change))}, ws)


def test_replaced_outputs_still_load(ws, capsys):
    """A bag replaced under --force (its marker inside) is read back; a replaced CSV set passes its hashes."""
    assert run(["simulate", "y.csv", *SIM, "--bag", "trial_bag", "--force"]) == 0
    assert run(["identify", "trial_bag", "--protocol", "sin2", "--discard", "1", "--out", "bag.identify"]) == 0
    assert (ws / "trial_bag" / MARKER).exists() and (ws / "bag.identify" / MARKER).exists()
    assert io.load_csv(ws / "y.csv").event_time is not None


# --------------------------------------------------------------------------- default names: the whole input name

@pytest.mark.parametrize("given, tag, expected", [
    ("trial.v1.npz", ".identify", "trial.v1.identify"),
    ("trial.v2.csv", ".identify", "trial.v2.identify"),
    ("a.b.c.npz", ".dmp.npz", "a.b.c.dmp.npz"),
    ("trial_bag", ".identify", "trial_bag.identify"),
    ("run.2024.05.bag", ".identify", "run.2024.05.identify"),
])
def test_default_names_keep_the_whole_input_name(given, tag, expected):
    assert _default_out(given, tag).name == expected


def test_dotted_inputs_do_not_share_an_output(ws):
    for name in ("trial.v1.npz", "trial.v2.npz"):
        shutil.copy2(ws / "trial.npz", ws / name)
    before = snapshot(ws)
    assert run(["identify", "trial.v1.npz", "--discard", "1"]) == 0
    assert run(["identify", "trial.v2.npz", "--discard", "1"]) == 0
    assert (ws / "trial.v1.identify" / "axes.csv").exists() and (ws / "trial.v2.identify" / "axes.csv").exists()
    assert run(["fit-dmp", "trial.v1.npz", "--n-basis", "10"]) == 0
    assert (ws / "trial.v1.dmp.npz").exists() and (ws / "trial.v1.dmp.png").exists()
    assert_kept(before, ws)


# --------------------------------------------------------------------------- interrupted writes (in-process)

class Boom(KeyboardInterrupt):
    """What a Ctrl-C in the middle of a write looks like to the writer."""


def _boom(*_, **__):
    raise Boom


@pytest.mark.parametrize("case", ["identify", "fit-dmp", "bag", "csv-set"])
def test_interrupted_write_keeps_the_old_output(case, ws, monkeypatch):
    from jaxskill import dmp, plot
    from jaxskill.io import csv_native, export

    before = snapshot(ws)
    if case == "identify":
        monkeypatch.setattr(plot, "save", _boom)  # the first figure, after both tables are written
        argv = ["identify", "trial.npz", "--discard", "1", "--force"]
    elif case == "fit-dmp":
        monkeypatch.setattr(dmp, "save", _boom)  # after the plot is written
        argv = ["fit-dmp", "trial.npz", "--force"]
    elif case == "bag":
        monkeypatch.setattr(export, "_write", _boom)
        argv = ["simulate", "x.npz", *SIM, "--bag", "trial_bag", "--force"]
    else:
        real, calls = csv_native._write_csv, []

        def second_fails(path, cols):
            calls.append(path)
            return real(path, cols) if len(calls) == 1 else _boom()

        monkeypatch.setattr(csv_native, "_write_csv", second_fails)
        old = io.load_csv(ws / "trial.csv")
        with pytest.raises(Boom):
            io.save_csv(_with_own_emg_clock(io.load_npz(ws / "trial.npz")), ws / "trial.csv")
        assert_kept(before, ws)
        back = io.load_csv(ws / "trial.csv")  # the old set, whole: its sEMG on the main clock, its force
        assert back.emg_time is None and not (ws / "trial.emg.csv").exists()
        np.testing.assert_array_equal(np.asarray(back.force), np.asarray(old.force))
        return
    assert run(argv) == 130  # the CLI reports the interrupt (one line, exit 130)
    assert_kept(before, ws)
    assert snapshot(ws).keys() == before.keys()


# --------------------------------------------------------------------------- a CSV set's hashes

def _with_own_emg_clock(rec, value=1.0):
    """``rec`` with 2 channels of sEMG on a clock of its own at half the rate (so the set has an .emg.csv)."""
    import dataclasses

    import jax.numpy as jnp

    t = np.asarray(rec.time)[::2]
    return dataclasses.replace(rec, emg=jnp.asarray(np.full((t.shape[0], 2), value)), emg_time=jnp.asarray(t),
                               emg_fs=rec.fs / 2)


def _emg_csv_set(ws) -> Path:
    return io.save_csv(_with_own_emg_clock(io.load_npz(ws / "trial.npz")), ws / "e.csv")


@pytest.mark.parametrize("damage, culprit, phrase", [
    ("flip-csv", "e.csv", "sha256 differs"),
    ("flip-emg", "e.emg.csv", "sha256 differs"),
    ("drop-emg", "e.emg.csv", "missing"),
    ("old-csv", "e.csv", "sha256 differs"),
    ("json-list", "e.json", "expected a JSON object"),
    ("json-bad", "e.json", "not a JSON side file"),
])
def test_csv_set_mismatch_is_a_clear_error(damage, culprit, phrase, ws, capsys):
    path = _emg_csv_set(ws)
    assert io.load_csv(path).emg is not None
    if damage == "flip-csv":
        b = bytearray(path.read_bytes())
        b[-3] = ord("9") if b[-3] != ord("9") else ord("8")
        path.write_bytes(bytes(b))
    elif damage == "flip-emg":
        p = ws / "e.emg.csv"
        p.write_text(p.read_text().replace("1.0", "2.0", 1))
    elif damage == "drop-emg":
        (ws / "e.emg.csv").unlink()
    elif damage == "old-csv":  # what a write killed after renaming the new CSV used to leave
        shutil.copy2(ws / "trial.csv", path)
    elif damage == "json-list":
        (ws / "e.json").write_text("[1, 2]")
    else:
        (ws / "e.json").write_text("{not json")
    with pytest.raises(ValueError, match=phrase) as err:
        io.load_csv(path)
    assert str(err.value).startswith(f"{ws / culprit}:")
    assert run(["identify", "e.csv", "--out", "e.identify"]) == 2
    assert culprit in capsys.readouterr().err
    assert not (ws / "e.identify").exists()


def test_new_set_without_emg_removes_the_old_emg_file(ws):
    path = _emg_csv_set(ws)
    assert (ws / "e.emg.csv").exists()
    io.save_csv(io.load_csv(ws / "trial.csv"), path)  # its sEMG on the main clock
    assert not (ws / "e.emg.csv").exists() and io.load_csv(path).emg_time is None


# --------------------------------------------------------------------------- temporaries a SIGKILL left

def test_stale_temporaries_are_cleaned_and_an_old_set_restored(ws):
    dead = 2**22 + 12345  # above the default pid_max: no such process
    stale = ws / f"{TMP_PREFIX}trial.identify.{dead}.abc"
    (stale / "new" / "trial.identify").mkdir(parents=True)
    os.rename(ws / "trial.identify", stale / "old")  # killed between moving the old aside and renaming the new in
    before = snapshot(ws)
    assert run(["identify", "trial.npz", "--discard", "1"]) == 2  # the old one is back, so --force is needed
    assert not stale.exists()
    assert (ws / "trial.identify" / MARKER).exists()
    assert len(before) == len(snapshot(ws))


def test_a_stale_single_file_temporary_is_removed_by_the_next_write(ws):
    dead = 2**22 + 12345
    stale = ws / f"{TMP_PREFIX}trial.npz.{dead}.xyz.tmp"
    stale.write_bytes(b"half a recording")
    alive = ws / f"{TMP_PREFIX}trial.npz.{os.getppid()}.xyz.tmp"  # a live process's: left alone
    alive.write_bytes(b"being written")
    io.save_npz(io.load_npz(ws / "trial.npz"), ws / "trial.npz")
    assert not stale.exists() and alive.exists()


def _kill_after_first_rename(rename: str, call: str) -> None:
    """Run ``call`` in a subprocess whose ``os.<rename>`` sleeps after its first rename, and SIGKILL it there (a
    finally block never runs, as after a real kill)."""
    script = textwrap.dedent(f"""
        import os, time
        from jaxskill import io
        real = os.{rename}
        def slow(a, b):
            real(a, b)
            print("renamed", b, flush=True)
            time.sleep(30)
        os.{rename} = slow
    """) + call + "\n"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "JAX_PLATFORMS": "cpu"}
    with subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env) as proc:
        try:
            assert proc.stdout is not None
            line = proc.stdout.readline()
            assert line.startswith("renamed"), line
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def test_kill_during_a_csv_set_write(ws):
    """SIGKILL while a CSV set is being replaced (each rename slowed down): afterwards the set loads as the old
    one or is refused with its hash error, never mixed; the next write leaves no temporary behind."""
    old = io.load_csv(ws / "trial.csv")
    _kill_after_first_rename("replace", f"io.save_csv(io.load_npz({str(ws / 'trial.npz')!r}), "
                                        f"{str(ws / 'trial.csv')!r})")
    assert any(p.name.startswith(TMP_PREFIX) for p in ws.iterdir())  # SIGKILL ran no finally
    try:
        rec = io.load_csv(ws / "trial.csv")
    except ValueError as err:
        assert "sha256 differs" in str(err) and "trial.csv" in str(err)
    else:
        np.testing.assert_array_equal(np.asarray(rec.force), np.asarray(old.force))
    io.save_csv(old, ws / "trial.csv")  # the next write of the set
    assert not [p for p in ws.iterdir() if p.name.startswith(TMP_PREFIX)]
    np.testing.assert_array_equal(np.asarray(io.load_csv(ws / "trial.csv").force), np.asarray(old.force))


def test_kill_during_a_bag_replacement(ws):
    """SIGKILL while an own bag is replaced under --force, right after the old bag was moved aside: the next
    command puts the old bag back whole (and, without --force, refuses to replace it); nothing is mixed and no
    temporary survives."""
    old = io.load(ws / "trial_bag")
    _kill_after_first_rename("rename", f"io.to_rosbag(io.load_npz({str(ws / 'trial.npz')!r}), "
                                       f"{str(ws / 'trial_bag')!r}, overwrite=True)")
    assert any(p.name.startswith(TMP_PREFIX) for p in ws.iterdir())  # SIGKILL ran no finally
    assert run(["simulate", "x.npz", *SIM, "--bag", "trial_bag"]) == 2  # the old bag is back: --force needed
    assert not [p for p in ws.iterdir() if p.name.startswith(TMP_PREFIX)]
    back = io.load(ws / "trial_bag")
    np.testing.assert_array_equal(np.asarray(back.force), np.asarray(old.force))
    assert not (ws / "x.npz").exists()


def test_help_says_what_force_may_replace(capsys):
    for cmd, what in (("simulate", "a bag written by jaxskill simulate"), ("identify", "an earlier identify"),
                      ("fit-dmp", "loads as a DMP"), ("tune", "an earlier tune"), ("pipeline", "an earlier pipeline"),
                      ("experiments", "an earlier experiments")):
        assert run([cmd, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "--force" in text and what in text and "refused even with it" in text, cmd
