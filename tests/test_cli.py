import numpy as np

from jaxskill import cli, io


def test_simulate_then_identify(tmp_path, capsys):
    rec_path = tmp_path / "trial.npz"
    assert cli.main(["simulate", str(rec_path), "--duration", "12", "--cocontraction", "0.3"]) == 0
    assert cli.main(["identify", str(rec_path), "--discard", "2"]) == 0
    out = capsys.readouterr().out
    assert "true K" in out
    table = (tmp_path / "trial.impedance.csv").read_text().splitlines()
    assert table[0].startswith("window,onset [s],axis")
    rec = io.load(rec_path)
    k = np.array([float(r.split(",")[6]) for r in table[1:] if r.endswith("True")])
    assert np.all(k > 0) and len(k) >= 6
    assert np.median(k) < 1.5 * float(np.asarray(rec.truth_K).diagonal().max())


def test_identify_missing_file_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["identify", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err
