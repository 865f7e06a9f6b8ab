"""The `jaxskill` command line: parsing, help, clear errors, fit-dmp, and the end-to-end pipeline (slow)."""

import json
from pathlib import Path

import numpy as np
import pytest

from jaxskill import cli, dmp

COMMANDS = ("pipeline", "simulate", "identify", "fit-dmp", "tune", "train-pinn", "experiments", "bench")


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main(["--help"])
    assert ex.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


@pytest.mark.parametrize("name", COMMANDS)
def test_subcommand_help(name, capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main([name, "--help"])
    assert ex.value.code == 0
    assert "usage: jaxskill " + name in capsys.readouterr().out


def test_parse_pipeline_options():
    args = cli.build_parser().parse_args(["pipeline", "--quick", "--seed", "3", "--band", "30", "--out", "x"])
    assert (args.quick, args.seed, args.band, args.out) == (True, 3, 30.0, "x")
    args = cli.build_parser().parse_args(["pipeline"])
    assert (args.quick, args.seed, args.band, args.out) == (False, 0, 20.0, None)


def test_unknown_subcommand_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main(["nonsense"])
    assert ex.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def _csv(path, t, cols):
    header = "time [s]," + ",".join(f"{k} [m]" for k in cols)
    rows = np.column_stack([t] + list(cols.values()))
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in rows) + "\n")


def test_fit_dmp_csv_roundtrip(tmp_path, capsys):
    t = np.linspace(0.0, 1.0, 101)
    x, y = np.sin(np.pi * t) * 0.1, t**2
    _csv(tmp_path / "traj.csv", t, {"x": x, "y": y})
    assert cli.main(["fit-dmp", str(tmp_path / "traj.csv"), "--n-basis", "20"]) == 0
    model, extra = dmp.load(tmp_path / "traj.dmp.npz")
    assert list(extra["channels"]) == ["x", "y"] and float(extra["dt"]) == pytest.approx(0.01)
    rec, _, _ = dmp.rollout(model, 101, 0.01)
    rmse = np.sqrt(np.mean((np.asarray(rec) - np.column_stack([x, y])) ** 2, axis=0))
    assert np.all(rmse < 0.01)  # the DMP starts at rest, the data does not
    np.testing.assert_allclose(extra["rmse"], rmse, rtol=1e-3, atol=1e-6)
    assert "reproduction RMSE" in capsys.readouterr().out


def test_fit_dmp_csv_with_float32_time_stamps(tmp_path):
    """30 s at 1 kHz with the time in float32, as `jaxskill simulate` writes it: its steps round by ~0.2 %, which
    is still a uniform clock (recordings are held to 1 % of a step); a jittered clock is still refused."""
    t = np.arange(30_000, dtype=np.float32).astype(np.float64) * np.float32(0.001)
    t = t.astype(np.float32).astype(np.float64)
    assert np.ptp(np.diff(t)) > 1e-3 * 0.001  # rounded steps
    _csv(tmp_path / "f32.csv", t, {"x": np.sin(t), "y": np.cos(t)})
    assert cli.main(["fit-dmp", str(tmp_path / "f32.csv"), "--n-basis", "20"]) == 0
    jitter = t + np.random.default_rng(0).uniform(-2e-5, 2e-5, t.shape)
    _csv(tmp_path / "jitter.csv", jitter, {"x": np.sin(t), "y": np.cos(t)})
    assert cli.main(["fit-dmp", str(tmp_path / "jitter.csv"), "--n-basis", "20"]) == 2


def test_fit_dmp_npz_arrays(tmp_path):
    t = np.linspace(0.0, 2.0, 201)
    np.savez(tmp_path / "q.npz", time=t, q=np.column_stack([np.cos(t), np.sin(t)]))
    assert cli.main(["fit-dmp", str(tmp_path / "q.npz"), "--channels", "q", "--out", str(tmp_path / "m.npz")]) == 0
    model, _ = dmp.load(tmp_path / "m.npz")
    assert model.goal.shape == (2,) and float(model.tau) == pytest.approx(2.0)


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("channels", "missing channel"),
    ("format", "unknown trajectory format"),
    ("no-time", "--dt on the command line"),
    ("text", "non-numeric"),
    ("bad-npz", "not an .npz file"),
])
def test_fit_dmp_bad_input_is_a_clear_error(tmp_path, capsys, case, message):
    t = np.linspace(0.0, 1.0, 11)
    path = tmp_path / "traj.csv"
    argv = ["fit-dmp", str(path)]
    if case == "missing":
        path = tmp_path / "none.csv"
        argv = ["fit-dmp", str(path)]
    elif case == "channels":
        _csv(path, t, {"x": t, "y": t})
        argv += ["--channels", "x,q"]
    elif case == "format":
        path = tmp_path / "traj.txt"
        path.write_text("1 2 3\n")
        argv = ["fit-dmp", str(path)]
    elif case == "no-time":
        path = tmp_path / "q.npz"
        np.savez(path, q=np.zeros((10, 2)))
        argv = ["fit-dmp", str(path)]
    elif case == "bad-npz":
        path = tmp_path / "bad.npz"
        path.write_text("not a zip file")
        argv = ["fit-dmp", str(path)]
    else:
        path.write_text("time [s],x [m]\n0,1\n0.1,abc\n0.2,3\n")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_dmp_load_rejects_other_npz(tmp_path, capsys):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a saved DMP"):
        dmp.load(tmp_path / "x.npz")


def test_experiments_and_bench_unknown_names(capsys):
    assert cli.main(["experiments", "--only", "no_such_experiment"]) == 2
    assert "unknown experiments script" in capsys.readouterr().err
    assert cli.main(["bench", "--only", "no_such_bench"]) == 2
    assert "unknown benchmarks script" in capsys.readouterr().err


def test_experiments_and_bench_are_found_in_the_source_checkout():
    from jaxskill.cli import runs

    root = Path(__file__).resolve().parents[1]
    assert runs._checkout("experiments") == root / "experiments"
    assert runs._checkout("benchmarks") == root / "benchmarks"


@pytest.mark.parametrize("command, folder", [("experiments", "experiments"), ("bench", "benchmarks")])
def test_experiments_and_bench_outside_a_source_checkout(command, folder, tmp_path, monkeypatch, capsys):
    """Installed from a wheel, the package's parent (site-packages) has no pyproject.toml, experiments/ or
    benchmarks/: one clear line and exit 2, nothing run."""
    from jaxskill.cli import runs

    (tmp_path / "jaxskill").mkdir()
    monkeypatch.setattr(runs, "_ROOT", tmp_path)
    assert cli.main([command]) == 2
    assert capsys.readouterr().err == (
        f"error: 'jaxskill {command}' runs the scripts in {folder}/ of a source checkout (git clone the jaxskill "
        f"repository and run it there); this installation has none.\n")
    (tmp_path / folder).mkdir()  # the folder alone (no pyproject.toml) is not a checkout either
    assert cli.main([command]) == 2
    assert "this installation has none" in capsys.readouterr().err


def test_pipeline_bad_band(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:  # refused by the option's type, before any work
        cli.main(["pipeline", "--band", "-5", "--out", str(tmp_path / "p")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "--band" in err and "expected a finite number > 0" in err and not (tmp_path / "p").exists()


@pytest.mark.slow
@pytest.mark.xdist_group("readme")
def test_pipeline_quick_end_to_end(readme_run):
    """The README's ``jaxskill pipeline --quick --out runs/p`` (run once for all the README's commands)."""
    from jaxskill.pipeline import PLOTS

    out = readme_run.folder / "runs" / "p"
    (proc,) = [proc for line, proc in readme_run.results if line.startswith("jaxskill pipeline")]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[6/6]" in proc.stdout and "total" in proc.stdout
    report = (out / "report.md").read_text()
    for heading in ("## Identification vs truth", "## sEMG-to-stiffness map", "## Skill", "## Band tasks",
                    "## Figures"):
        assert heading in report
    for row in ("reproduction (10 lb, x1)", "original (x1), 20 lb", "doubled (x2, paper), 20 lb",
                "tuned (Adam), 20 lb", "| 10% | identified |", "| 50% | truth |", "| Z |"):
        assert row in report
    for name in PLOTS:
        assert f"]({name})" in report
        assert (out / name).stat().st_size > 1000
    res = json.loads((out / "results.json").read_text())
    assert set(res["tasks"]) == {"reproduction (10 lb, x1)", "original (x1), 20 lb", "doubled (x2, paper), 20 lb",
                                 "tuned (Adam), 20 lb"}
    for t in res["tasks"].values():
        assert 0 <= t["success_rate"] <= 1 and np.isfinite(t["peak_band_force_N"])
    assert res["identification"]["K_max_rel_error"] < 0.5
    assert res["tuning"]["grad_all_finite"]


def test_bench_passes_arguments_through():
    args = cli.build_parser().parse_args(["bench", "--only", "sim", "--", "--repeats", "1"])
    assert args.only == ["sim"] and args.extra[-2:] == ["--repeats", "1"]


@pytest.mark.slow
@pytest.mark.xdist_group("readme")
def test_experiments_summary(readme_run):
    """The README's ``jaxskill experiments --only wrist_tooling --quick``: the summary table and its rows."""
    out = readme_run.folder / "runs" / "experiments"
    table = (out / "summary.md").read_text()
    assert "| wrist_tooling | ok |" in table and "results.json" in table
    rows = json.loads((out / "summary.json").read_text())
    assert rows[0]["rc"] == 0 and rows[0]["summary"]
