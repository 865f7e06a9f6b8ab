import json
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import pytest
from conftest import float64

from jaxskill import checkpoint

META = {"architecture": "TCNPINN", "n_channels": 37, "kernel": [3, 3]}


class Head(eqx.Module):
    linear: eqx.nn.Linear
    gain: float  # python scalar leaf: not saved, comes from the template
    activation: object = eqx.field(static=True)


def _make(seed: int, width: int = 4, depth: int = 2, *, update: bool = True) -> dict:
    """Training state: MLP, a module with static/non-array fields, adam state, BatchNorm state, f64 and i32 arrays."""
    seed_arr = np.int32(seed)  # an array, not a Python int: traced, so every seed shares one program
    model, head, opt_state, bn_state = _networks(seed_arr, width, depth, update)
    extras = {**_extras(seed_arr), "np": np.linspace(0.0, 1.0, 3) / 3.0, "lr": 1e-3, "nothing": None}
    return {"model": model, "head": head, "opt": opt_state, "bn": bn_state, "extras": extras}


@jax.jit  # one program for every seed (op by op: 5 small ones per seed)
def _extras(seed) -> dict:
    k3 = jax.random.split(jax.random.key(seed), 3)[2]
    return {"x64": jax.random.uniform(k3, (7,), dtype=jnp.float64), "counts": jnp.arange(4, dtype=jnp.int32) * seed,
            "rng": jax.random.split(jax.random.key(seed, impl="rbg"), 2)}


@eqx.filter_jit
def _forward(model, head, x):
    """The model's output and the head's on it, one program for every model of one structure."""
    y = model(x)
    return y, head.linear(y)


@eqx.filter_jit  # one program per (width, depth, update): op by op, building these states compiled ~150 small ones
def _networks(seed, width: int, depth: int, update: bool):
    k1, k2, k3 = jax.random.split(jax.random.key(seed), 3)
    model = eqx.nn.MLP(3, 2, width, depth, key=k1)
    head = Head(eqx.nn.Linear(2, 1, key=k2), 0.5, jax.nn.tanh)
    opt = optax.adam(1e-3)
    opt_state = opt.init(eqx.filter(model, eqx.is_array))
    bn, bn_state = eqx.nn.make_with_state(eqx.nn.BatchNorm)(3, "batch", mode="batch")
    x = jax.random.normal(k3, (5, 3), dtype=jnp.float64)
    if update:
        grads = eqx.filter_grad(lambda m: jnp.sum(jax.vmap(m)(x) ** 2))(model)
        _, opt_state = opt.update(grads, opt_state, eqx.filter(model, eqx.is_array))
        _, bn_state = jax.vmap(bn, axis_name="batch", in_axes=(0, None), out_axes=(0, None))(x, bn_state)
    return model, head, opt_state, bn_state


def _arrays(tree):
    return jax.tree.leaves(eqx.filter(tree, eqx.is_array))


def _assert_same_arrays(a, b):
    la, lb = _arrays(a), _arrays(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        assert x.dtype == y.dtype
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _steps_on_disk(directory) -> list[int]:
    return sorted(int(p.name) for p in pathlib.Path(directory).iterdir() if p.name.isdigit())


def test_roundtrip_bit_exact(x64, tmp_path):
    saved = _make(1)
    path = checkpoint.save(tmp_path / "ck", 10, saved, META)
    assert path == (tmp_path / "ck" / "10").absolute() and path.is_dir()
    assert checkpoint.latest_step(tmp_path / "ck") == 10
    like = _make(2, update=False)  # different values everywhere, same structure
    expect = {"architecture": "TCNPINN", "kernel": (3, 3)}  # a tuple matches the list saved as JSON
    restored, meta, step = checkpoint.restore(tmp_path / "ck", like, expect=expect)
    assert step == 10 and meta == META
    assert jax.tree.structure(restored) == jax.tree.structure(saved)
    _assert_same_arrays(restored, saved)
    assert restored["opt"][0].count.dtype == jnp.int32 and int(restored["opt"][0].count) == 1
    assert restored["extras"]["x64"].dtype == jnp.float64
    for leaf in _arrays(restored):
        assert isinstance(leaf, jax.Array) and leaf.sharding.device_set == {jax.devices()[0]}
    assert jax.random.key_impl(restored["extras"]["rng"]) == jax.random.key_impl(saved["extras"]["rng"])
    assert restored["head"].activation is jax.nn.tanh and restored["extras"]["lr"] == 1e-3
    x = np.linspace(-1.0, 1.0, 3)
    for a, b in zip(_forward(restored["model"], restored["head"], x), _forward(saved["model"], saved["head"], x)):
        np.testing.assert_array_equal(a, b)


def test_abstract_template(x64, tmp_path):
    saved = _make(1)
    checkpoint.save(tmp_path, 0, saved, META)
    like = eqx.filter_eval_shape(_make, 3)
    assert isinstance(like["model"].layers[0].weight, jax.ShapeDtypeStruct)
    with pytest.raises(ValueError, match=r"item 'extras', leaf \"\['rng'\]\": a PRNG key template must be concrete"):
        checkpoint.restore(tmp_path, like)
    like["extras"]["rng"] = _extras(np.int32(0))["rng"]  # rbg keys: the key impl comes from here
    restored, _, _ = checkpoint.restore(tmp_path, like)
    _assert_same_arrays(restored, saved)


def test_steps_latest_and_pruning(x64, tmp_path):
    for step in (1, 2, 3, 4, 5):
        checkpoint.save(tmp_path, step, _make(step), {**META, "step": step}, max_to_keep=3)
    assert checkpoint.latest_step(tmp_path) == 5
    assert _steps_on_disk(tmp_path) == [3, 4, 5]
    restored, meta, step = checkpoint.restore(tmp_path, _make(0), step=3)
    assert step == 3 and meta["step"] == 3
    _assert_same_arrays(restored, _make(3))
    assert checkpoint.restore(tmp_path, _make(0))[2] == 5
    with pytest.raises(FileNotFoundError, match=r"step 1 .*\[3, 4, 5\]"):
        checkpoint.restore(tmp_path, _make(0), step=1)
    with pytest.raises(ValueError, match="not newer than the latest step 5"):
        checkpoint.save(tmp_path, 5, _make(5), META)


def test_save_rejects_bad_input(x64, tmp_path):
    with pytest.raises(ValueError, match="JSON"):
        checkpoint.save(tmp_path, 0, _make(0), {"bad": object()})
    with pytest.raises(ValueError, match="no arrays"):
        checkpoint.save(tmp_path, 0, {"a": None}, META)
    assert checkpoint.latest_step(tmp_path) is None


def test_64bit_leaf_needs_x64(tmp_path):
    with float64(False):
        items = {"stats": np.linspace(0.0, 1.0, 5), "w": jnp.ones(3)}  # numpy float64 while JAX runs in float32
        checkpoint.save(tmp_path, 0, items, META)
        with pytest.raises(ValueError, match=r"leaf '' is float64, which JAX cannot hold with jax_enable_x64 off"):
            checkpoint.restore(tmp_path, items)


def test_metadata_mismatch(x64, tmp_path):
    checkpoint.save(tmp_path, 0, _make(0), {**META, "architecture": "TCNMLP"})
    with pytest.raises(ValueError, match="architecture: checkpoint has 'TCNMLP', expected 'TCNPINN'") as err:
        checkpoint.restore(tmp_path, _make(1), expect={"architecture": "TCNPINN", "n_channels": 37})
    assert str(tmp_path) in str(err.value) and "n_channels" not in str(err.value)
    with pytest.raises(ValueError, match="n_channels: checkpoint has 37, expected 12; horizon: checkpoint has no such"):
        checkpoint.restore(tmp_path, _make(1), expect={"n_channels": 12, "horizon": 5})


def test_shape_and_dtype_mismatch(x64, tmp_path):
    checkpoint.save(tmp_path, 0, _make(0), META)
    with pytest.raises(ValueError, match=r"item 'model', leaf '\.layers\[0\]\.weight': checkpoint has shape "
                                         r"\(4, 3\) float64, template expects shape \(8, 3\) float64"):
        checkpoint.restore(tmp_path, _make(1, width=8))
    like = _make(1)
    like["extras"]["counts"] = like["extras"]["counts"].astype(jnp.int64)
    with pytest.raises(ValueError, match=r"item 'extras', leaf \"\['counts'\]\": checkpoint has shape \(4,\) int32, "
                                         r"template expects shape \(4,\) int64"):
        checkpoint.restore(tmp_path, like)


def test_structure_mismatch(x64, tmp_path):
    checkpoint.save(tmp_path, 0, _make(0), META)
    with pytest.raises(ValueError, match="item 'ema' is in the template but not in the checkpoint"):
        checkpoint.restore(tmp_path, {**_make(1), "ema": jnp.zeros(3)})
    like = _make(1)
    del like["bn"]
    with pytest.raises(ValueError, match="item 'bn' is in the checkpoint but not in the template"):
        checkpoint.restore(tmp_path, like)
    with pytest.raises(ValueError, match=r"item 'model' differs in structure: leaf '\.layers\[3\]\.weight' is in the "
                                         "template but not in the checkpoint"):
        checkpoint.restore(tmp_path, _make(1, depth=3))
    like = _make(1)
    like["extras"] = {"x64": like["extras"]["x64"]}
    with pytest.raises(ValueError, match="item 'extras' differs in structure: leaf \"\\['counts'\\]\" is in the "
                                         "checkpoint but not in the template"):
        checkpoint.restore(tmp_path, like)


def _truncate_array_data(step_dir: pathlib.Path):
    files = [p for p in (step_dir / "arrays").rglob("*") if p.is_file() and p.parent.name == "d"]
    assert files, "no array data files found"
    for p in files:
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _overwrite_metadata(step_dir: pathlib.Path):
    (step_dir / "metadata" / "metadata").write_text("{not json")


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # orbax's closed event loops
@pytest.mark.parametrize("damage", [_truncate_array_data, _overwrite_metadata])
def test_corrupt_checkpoint(x64, tmp_path, damage):
    step_dir = checkpoint.save(tmp_path, 7, _make(0), META)
    damage(step_dir)
    with pytest.raises(ValueError, match=r"checkpoint step 7 in .*: file (arrays|metadata)/.* is corrupt: expected"):
        checkpoint.restore(tmp_path, _make(1))
    # damage the manifest vouches for (written after it) still fails cleanly, with orbax's error chained
    checkpoint.write_manifest(step_dir)
    with pytest.raises(ValueError, match=r"checkpoint step 7 in .* is corrupt or unreadable: ") as err:
        checkpoint.restore(tmp_path, _make(1))
    assert str(tmp_path) in str(err.value) and err.value.__cause__ is not None


def test_missing_or_empty_directory(x64, tmp_path):
    assert checkpoint.latest_step(tmp_path / "absent") is None
    assert checkpoint.latest_step(tmp_path) is None
    with pytest.raises(FileNotFoundError, match="no checkpoint in .*absent"):
        checkpoint.restore(tmp_path / "absent", _make(0))
    with pytest.raises(FileNotFoundError, match="no checkpoint in"):
        checkpoint.restore(tmp_path, _make(0))


class _Crash(Exception):
    pass


def test_interrupted_save_is_ignored(x64, tmp_path, monkeypatch):
    checkpoint.save(tmp_path, 1, _make(1), META)
    rename = ocp.path.atomicity.AtomicRenameTemporaryPath
    finalize = rename.finalize

    async def crash_before_commit(self):  # everything is written, the final rename never happens
        if self.get_final().name == "2":
            raise _Crash("killed")
        return await finalize(self)

    monkeypatch.setattr(rename, "finalize", crash_before_commit)
    with pytest.raises(_Crash):
        checkpoint.save(tmp_path, 2, _make(2), META)
    monkeypatch.undo()
    leftovers = [p.name for p in tmp_path.iterdir() if "orbax-checkpoint-tmp" in p.name]
    assert leftovers and leftovers[0].startswith("2.")
    (tmp_path / "9.orbax-checkpoint-tmp-1234").mkdir()  # a stray temporary folder is not a step either
    (tmp_path / "9.orbax-checkpoint-tmp-1234" / "_CHECKPOINT_METADATA").write_text(json.dumps({}))
    assert checkpoint.latest_step(tmp_path) == 1
    restored, _, step = checkpoint.restore(tmp_path, _make(0))
    assert step == 1
    _assert_same_arrays(restored, _make(1))
    checkpoint.save(tmp_path, 2, _make(2), META)  # the next save cleans up and commits
    assert checkpoint.latest_step(tmp_path) == 2
    assert not [p for p in tmp_path.iterdir() if "orbax-checkpoint-tmp" in p.name]
