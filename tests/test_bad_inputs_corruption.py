"""Issue 33, part 2: corruption is detected. Estimators and training checkpoints carry a sha256 manifest that is
checked before anything is read (a flipped byte, a truncated or missing file, or no manifest is a clear error
naming the file); a checkpoint is resumed only on the windows and settings it was trained on (``train-pinn
--restart`` starts over); a save killed mid-write leaves the previous estimator loadable.

Everything here is tiny (an untrained TCN-MLP estimator, a checkpoint of three small arrays, 40 random windows
trained for one epoch), so the file stays cheap; the one subprocess is the kill test's."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import checkpoint
from jaxskill.cli import main
from jaxskill.pinn import dataset as D
from jaxskill.pinn import training as T

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = T.TrainConfig(kind="mlp", groups=("emg", "axis"), lam_max=0.0, batch_size=16, max_epochs=1)
ITEMS = {"w": np.arange(12.0, dtype=np.float32).reshape(3, 4), "b": np.ones(3, np.float32),
         "n": np.arange(5, dtype=np.int32), "j": jnp.linspace(0.0, 1.0, 4)}  # a jax array: orbax adds _sharding
# one of each kind of file orbax writes in a step (globs relative to the step folder), and the manifest itself
KINDS = ["_CHECKPOINT_METADATA", "commit_success.txt", "metadata/metadata", "arrays/_METADATA", "arrays/_sharding",
         "arrays/manifest.ocdbt", "arrays/array_metadatas/*", "arrays/ocdbt.process_0/manifest.ocdbt",
         "arrays/ocdbt.process_0/d/*", "arrays/d/*", checkpoint.MANIFEST]


def _result(seed: int = 0) -> T.TrainResult:
    model, state = T._fresh(CFG, jax.random.PRNGKey(seed))
    n = len(CFG.channels)
    norm = T.Normalization(jnp.zeros(n), jnp.ones(n), jnp.ones(3), jnp.ones(()), CFG.channels)
    return T.TrainResult(model, state, norm, {}, 0, 1, 0.0)


@pytest.fixture(scope="module")
def estimator(tmp_path_factory) -> pathlib.Path:
    return T.save_estimator(tmp_path_factory.mktemp("est") / "estimator", _result(), CFG)


@pytest.fixture
def est_copy(estimator, tmp_path) -> pathlib.Path:
    import shutil

    return pathlib.Path(shutil.copytree(estimator, tmp_path / "estimator"))


@pytest.fixture
def ckpt(tmp_path) -> pathlib.Path:
    checkpoint.save(tmp_path / "ckpt", 3, ITEMS, {"run": "a"})
    return tmp_path / "ckpt"


def _step_dir(root: pathlib.Path) -> pathlib.Path:
    (step,) = [p for p in root.iterdir() if p.name.isdigit()]
    return step


def _pick(step_dir: pathlib.Path, pattern: str) -> pathlib.Path:
    files = sorted(p for p in step_dir.glob(pattern) if p.is_file())
    assert files, f"no {pattern} in {step_dir}"
    return max(files, key=lambda p: p.stat().st_size)  # the largest: for data files, the weights


def _flip(path: pathlib.Path, where: float = 0.5) -> None:
    data = bytearray(path.read_bytes())
    data[int(where * (len(data) - 1))] ^= 0x01
    path.write_bytes(bytes(data))


def _load(kind: str, root: pathlib.Path):
    return T.load_estimator(root) if kind == "estimator" else checkpoint.restore(root, ITEMS)


def _root(kind, est_copy, ckpt) -> pathlib.Path:
    return est_copy if kind == "estimator" else ckpt


# --- a flipped byte, a truncated or missing file: a one-line error naming the file --------------------------------

@pytest.mark.parametrize("pattern", KINDS)
@pytest.mark.parametrize("kind", ["estimator", "checkpoint"])
def test_flipped_byte_names_the_file(kind, pattern, est_copy, ckpt):
    root = _root(kind, est_copy, ckpt)
    step = _step_dir(root)
    victim = _pick(step, pattern)
    _flip(victim)
    with pytest.raises(ValueError) as err:
        _load(kind, root)
    msg = str(err.value)
    assert "\n" not in msg
    assert f"checkpoint step {step.name} in {root}: file {victim.relative_to(step).as_posix()} is corrupt" in msg
    assert "expected" in msg and "found" in msg


@pytest.mark.parametrize("kind", ["estimator", "checkpoint"])
def test_every_file_is_covered(kind, est_copy, ckpt):
    """Each file of the step in turn, flipped at its first and last byte, is named; restored, it loads again."""
    root = _root(kind, est_copy, ckpt)
    step = _step_dir(root)
    files = [p for p in sorted(step.rglob("*")) if p.is_file()]
    assert len(files) >= 10
    for victim in files:
        original = victim.read_bytes()
        for where in (0.0, 1.0):
            _flip(victim, where)
            with pytest.raises(ValueError, match=f"file {victim.relative_to(step).as_posix()} is corrupt"):
                checkpoint.verify_manifest(step)
            victim.write_bytes(original)
    _load(kind, root)


@pytest.mark.parametrize("pattern", ["metadata/metadata", "arrays/ocdbt.process_0/d/*", "arrays/_METADATA",
                                     checkpoint.MANIFEST])
@pytest.mark.parametrize("kind", ["estimator", "checkpoint"])
def test_truncated_file_names_the_file(kind, pattern, est_copy, ckpt):
    root = _root(kind, est_copy, ckpt)
    step = _step_dir(root)
    victim = _pick(step, pattern)
    size = victim.stat().st_size
    victim.write_bytes(victim.read_bytes()[: size // 2])
    with pytest.raises(ValueError, match=f"file {victim.relative_to(step).as_posix()} is corrupt: expected") as err:
        _load(kind, root)
    if victim.name != checkpoint.MANIFEST:
        assert f"expected {size} bytes" in str(err.value) and f"found {size // 2} bytes" in str(err.value)


@pytest.mark.parametrize("kind", ["estimator", "checkpoint"])
def test_missing_file_names_the_file(kind, est_copy, ckpt):
    root = _root(kind, est_copy, ckpt)
    victim = _pick(_step_dir(root), "metadata/metadata")
    victim.unlink()
    with pytest.raises(ValueError, match="file metadata/metadata is missing: expected"):
        _load(kind, root)


@pytest.mark.parametrize("kind", ["estimator", "checkpoint"])
def test_missing_manifest_is_refused_with_what_to_do(kind, est_copy, ckpt):
    """An older save has no manifest: refused (nothing unchecked passes), saying how to start over or vouch."""
    root = _root(kind, est_copy, ckpt)
    step = _step_dir(root)
    (step / checkpoint.MANIFEST).unlink()
    with pytest.raises(ValueError, match=f"without a {checkpoint.MANIFEST}.*--restart.*write_manifest") as err:
        _load(kind, root)
    assert str(root) in str(err.value)
    with pytest.raises(ValueError, match="without a"):
        checkpoint.latest_step(root)
    checkpoint.write_manifest(step)  # what the message offers, for files one trusts
    _load(kind, root)


def test_pretrained_estimators_have_manifests_and_load():
    for name in ("tcn_pinn", "tcn_pinn_row"):
        root = T.PRETRAINED / name
        checkpoint.verify_manifest(_step_dir(root))
        model, state, norm, meta = T.load_pretrained(name)
        assert meta["architecture"] == "TCNPINN" and norm.mean.shape == (37,)


# --- interrupted writes ------------------------------------------------------------------------------------------

def test_step_killed_before_its_manifest_is_skipped_then_replaced(ckpt, monkeypatch):
    """Orbax renamed step 4 into place but the manifest was never written: step 3 stays the latest; the next
    save removes the leftover."""
    def killed(step_dir):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(checkpoint, "write_manifest", killed)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(ckpt, 4, ITEMS, {"run": "b"})
    monkeypatch.undo()
    assert (ckpt / "4").is_dir() and checkpoint.latest_step(ckpt) == 3
    assert checkpoint.restore(ckpt, ITEMS)[1] == {"run": "a"}
    checkpoint.save(ckpt, 4, ITEMS, {"run": "c"})
    assert checkpoint.latest_step(ckpt) == 4 and checkpoint.restore(ckpt, ITEMS)[1] == {"run": "c"}


_WRITER = """
import sys, jax, jax.numpy as jnp
from jaxskill.pinn import training as T
cfg = T.TrainConfig(kind="mlp", groups=("emg", "axis"), lam_max=0.0, batch_size=16, max_epochs=1)
model, state = T._fresh(cfg, jax.random.PRNGKey(0))
n = len(cfg.channels)
norm = T.Normalization(jnp.zeros(n), jnp.ones(n), jnp.ones(3), jnp.ones(()), cfg.channels)
res = T.TrainResult(model, state, norm, {}, 0, 1, 0.0)
T.save_estimator(sys.argv[1], res, cfg, {"generation": 0})
print("ready", flush=True)
g = 1
while True:
    T.save_estimator(sys.argv[1], res, cfg, {"generation": g})
    g += 1
"""


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # orbax's closed event loops
def test_estimator_save_killed_mid_write(tmp_path):
    target = tmp_path / "estimator"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this worktree's jaxskill, whatever the venv points at
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)], stdout=subprocess.PIPE, env=env,
                            cwd=ROOT, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.7)  # several saves in: the kill lands inside one of them
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
    assert [p.name for p in tmp_path.iterdir()] == ["estimator"]  # no sibling temp folder
    _, _, _, meta = T.load_estimator(target)  # a whole estimator: one written before the kill
    assert meta["generation"] >= 0
    whole = [p for p in target.iterdir() if (p / checkpoint.MANIFEST).is_file()]
    assert len(whole) in (1, 2)  # the kill may land between the new manifest and the old step's removal
    T.save_estimator(target, _result(1), CFG, {"generation": -1})  # the next save cleans up after the kill
    assert [p.name for p in target.iterdir() if not p.name.isdigit()] == []
    assert T.load_estimator(target)[3]["generation"] == -1


# --- resuming: only on the same windows and settings -------------------------------------------------------------

def _windows(n: int = 40, seed: int = 0) -> D.WindowSet:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 49, 37)).astype(np.float32)
    axis = rng.integers(0, 3, n)
    x[:, :, 22:25] = 0.0
    x[np.arange(n), :, 22 + axis] = 1.0
    sig = lambda: rng.normal(size=(n, 49)).astype(np.float32)  # noqa: E731
    target = rng.uniform(1.0, 2.0, size=(n, 3)).astype(np.float32)
    ints = np.zeros(n, np.int64)
    return D.WindowSet(x, target, target * 1.1, sig(), sig(), sig(), sig(), ints, np.arange(n), ints, axis,
                       np.zeros(n, bool), np.zeros(n, bool), np.ones(n, bool), np.full(n, 0.05, np.float32))


def _split(ws: D.WindowSet, seed: int = 0):
    """train-pinn's 80/10/10 split (all these windows pass QC and are static)."""
    idx = np.random.default_rng(seed).permutation(len(ws))
    a, b = int(0.8 * len(idx)), int(0.9 * len(idx))
    return (ws.select(np.sort(idx[s])) for s in (slice(0, a), slice(a, b), slice(b, None)))


def _train_pinn(out, windows, *extra) -> tuple[int, str]:
    import contextlib
    import io

    err = io.StringIO()
    argv = ["train-pinn", str(out), "--windows", str(windows), "--kind", "mlp", "--epochs", "1", "--batch-size",
            "16", *extra]
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = int(exit_.code or 0)
    return code, err.getvalue()


def _snapshot(folder: pathlib.Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A finished one-epoch train-pinn run on windows A, and B: the same windows in another order, so B's
    held-out tenth is mostly windows that the run on A trained on."""
    tmp = tmp_path_factory.mktemp("run")
    a = _windows()
    b = a.select(np.random.default_rng(7).permutation(len(a)))
    paths = D.save(a, tmp / "a.npz"), D.save(b, tmp / "b.npz")
    code, err = _train_pinn(tmp / "out", paths[0])
    assert code == 0, err
    return tmp / "out", a, b, paths


def test_resume_on_other_windows_is_refused_naming_them(trained):
    out, a, b, (_, path_b) = trained
    train_a, _, _ = _split(a)
    train_b, _, test_b = _split(b)
    rows = lambda ws: {w.tobytes() for w in ws.x}  # noqa: E731
    assert rows(test_b) & rows(train_a), "B's held-out windows should overlap A's training windows"
    before = _snapshot(out / "checkpoints")
    code, err = _train_pinn(out, path_b)
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
    fp_a, fp_b = D.fingerprint(train_a)[:8], D.fingerprint(train_b)[:8]
    assert f"training windows differ: saved {fp_a}, given {fp_b}" in err and "--restart" in err
    assert _snapshot(out / "checkpoints") == before  # refused before anything was written


@pytest.mark.parametrize(("option", "named"), [(("--patience", "5"), "config.patience: saved 30, given 5"),
                                               (("--seed", "3"), "config.seed: saved 0, given 3"),
                                               (("--targets", "ols"), "config.targets: saved 'true', given 'ols'")])
def test_resume_with_other_settings_is_refused_naming_the_field(trained, option, named):
    out, _, _, (path_a, _) = trained
    code, err = _train_pinn(out, path_a, *option)
    assert code == 2 and named in err, err


def test_restart_starts_over_and_keeps_what_is_not_a_checkpoint(trained, tmp_path):
    import shutil

    src, _, b, (_, path_b) = trained
    out = pathlib.Path(shutil.copytree(src, tmp_path / "out"))
    (out / "checkpoints" / "notes.txt").write_text("mine")
    code, err = _train_pinn(out, path_b, "--restart")
    assert code == 0, err
    assert (out / "checkpoints" / "notes.txt").read_text() == "mine"
    meta, step = checkpoint.read_metadata(out / "checkpoints")
    train_b, val_b, test_b = _split(b)
    assert step == 0 and meta["data"] == {"train": D.fingerprint(train_b), "val": D.fingerprint(val_b)}
    # the held-out metrics are on B's test tenth, none of which the restarted run trained on
    assert not {w.tobytes() for w in test_b.x} & {w.tobytes() for w in train_b.x}
    assert json.loads((out / "metrics.json").read_text())["held_out_windows"] == len(test_b)
    assert _train_pinn(out, path_b)[0] == 0  # and it resumes on B from now on


def test_clear_deletes_only_checkpoints(ckpt):
    (ckpt / "7.orbax-checkpoint-tmp-99").mkdir()
    (ckpt / "12").mkdir()  # a numbered folder orbax did not write: not ours
    (ckpt / "notes.txt").write_text("mine")
    gone = checkpoint.clear(ckpt)
    assert sorted(p.name for p in gone) == ["3", "7.orbax-checkpoint-tmp-99"]
    assert sorted(p.name for p in ckpt.iterdir()) == ["12", "notes.txt"]
