"""Training-state checkpoints on disk with orbax-checkpoint: save, find the latest step, restore.

A checkpoint is one step folder ``<directory>/<step>/`` written by an :class:`orbax.checkpoint.CheckpointManager`
with two orbax items: ``arrays`` (every array leaf of every saved item, one flat dict per item keyed by the leaf's
:func:`jax.tree_util.keystr` path, e.g. ``'.layers[0].weight'``) and ``metadata`` (a JSON dict describing the run:
architecture, sizes, ...). Non-array parts (activation functions, static fields, python scalars, ``None``) are not
written; :func:`restore` takes them from a template such as a freshly initialised model and optimizer state.
Typed PRNG keys (``jax.random.key``) are stored as their ``key_data`` and re-wrapped with the template key's impl.

Orbax writes a step into ``<step>.orbax-checkpoint-tmp*`` and renames it when complete, so an interrupted save never
leaves a folder that :func:`latest_step` or :func:`restore` take for a checkpoint; the next :func:`save` removes
such leftovers (one writer per directory is assumed). Before reading arrays, :func:`restore` compares the saved
metadata, leaf paths, shapes and dtypes with the template (orbax itself would silently cast dtypes) and names
what differs.

Orbax checks no content: a flipped byte in an array file restored as weights of 1e38. So every step carries a
manifest, ``<step>/jaxskill-manifest.json``, with the size and sha256 of each of its files, written last (after
orbax's rename) and checked before anything is read; a damaged, truncated or missing file is a ValueError naming
it. A step without a manifest is an older jaxskill's save or a save killed before its manifest: the newest step
that has one is the latest; one newer than it is a leftover that the next :func:`save` removes; a directory whose
steps all lack one is refused with what to do (:func:`write_manifest` vouches for trusted files). Steps are pruned
by :func:`save` itself, after the new manifest is written, so a kill never leaves fewer whole steps than before.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

__all__ = ["save", "latest_step", "read_metadata", "restore", "write_manifest", "verify_manifest", "clear",
           "MANIFEST"]

_ARRAYS, _METADATA = "arrays", "metadata"
MANIFEST = "jaxskill-manifest.json"
_MANIFEST_FORMAT = "jaxskill-manifest/1"
_TMP = "orbax-checkpoint-tmp"  # orbax's marker in the names of unfinished step folders


class _Flat(NamedTuple):
    paths: list[str]  # keystr of each array leaf, in flattening order
    leaves: list[Any]  # the leaves as stored (key data for typed PRNG keys)
    impls: list[Any]  # PRNG impl of typed-key leaves, None for plain arrays
    treedef: Any  # of the array part
    rest: Any  # non-array part, combined back on restore


def _is_leaf_array(x: Any) -> bool:
    return eqx.is_array(x) or isinstance(x, jax.ShapeDtypeStruct)


def _flatten(name: str, tree: Any) -> _Flat:
    arrays, rest = eqx.partition(tree, _is_leaf_array)
    leaves_with_paths, treedef = jax.tree_util.tree_flatten_with_path(arrays)
    flat = _Flat([jax.tree_util.keystr(path) for path, _ in leaves_with_paths], [], [], treedef, rest)
    if len(set(flat.paths)) != len(flat.paths):
        raise ValueError(f"item {name!r}: two array leaves share a path name; cannot checkpoint it")
    for path, (_, leaf) in zip(flat.paths, leaves_with_paths):
        is_key = jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)
        if is_key and isinstance(leaf, jax.ShapeDtypeStruct):
            raise ValueError(f"item {name!r}, leaf {path!r}: a PRNG key template must be concrete (a key array)")
        flat.leaves.append(jax.random.key_data(leaf) if is_key else leaf)
        flat.impls.append(jax.random.key_impl(leaf) if is_key else None)
    return flat


def _check_names(directory: pathlib.Path, what: str, items: Any) -> None:
    if not isinstance(items, dict) or not all(isinstance(name, str) for name in items):
        raise ValueError(f"checkpoint {what} for {directory} must be a dict with str names, got {type(items)}")


def _manager(directory: pathlib.Path, *, max_to_keep: int | None = None, create: bool = False):
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=create, cleanup_tmp_directories=create,
                                           enable_async_checkpointing=False)
    handlers = {_ARRAYS: ocp.StandardCheckpointHandler(), _METADATA: ocp.JsonCheckpointHandler()}
    return ocp.CheckpointManager(directory, options=options, item_handlers=handlers)


def _steps(directory: pathlib.Path) -> list[int]:
    """Every step orbax finished (renamed into place), with or without a manifest."""
    if not directory.is_dir():
        return []
    with _manager(directory) as manager:
        return sorted(manager.all_steps())


def _hash(path: pathlib.Path) -> tuple[int, str]:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return path.stat().st_size, digest.hexdigest()


def _files(step_dir: pathlib.Path) -> list[str]:
    """The step's files (relative POSIX paths), not the manifest nor its temporary file."""
    return sorted(p.relative_to(step_dir).as_posix() for p in step_dir.rglob("*")
                  if p.is_file() and not p.name.startswith((MANIFEST, f".{MANIFEST}")))


def _self_hash(files: dict) -> str:
    """The manifest's own checksum: a flipped byte in it is then blamed on it, not on the file it lists."""
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


def write_manifest(step_dir) -> pathlib.Path:
    """Write ``<step_dir>/jaxskill-manifest.json``: size and sha256 of every file of the step folder.

    :func:`save` calls it; call it yourself only to vouch for a step saved without one (an older jaxskill's
    checkpoint or estimator whose files you trust). Written to a temporary file and renamed, so a kill leaves
    the old manifest or none, never half of one."""
    step_dir = pathlib.Path(step_dir).absolute()
    if not step_dir.is_dir():
        raise FileNotFoundError(f"no checkpoint step folder {step_dir}")
    files = {}
    for rel in _files(step_dir):
        size, digest = _hash(step_dir / rel)
        files[rel] = {"bytes": size, "sha256": digest}
    tmp, path = step_dir / f".{MANIFEST}.tmp", step_dir / MANIFEST
    with open(tmp, "w") as fh:
        json.dump({"format": _MANIFEST_FORMAT, "files": files, "sha256": _self_hash(files)}, fh, indent=1,
                  sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def _no_manifest_hint(directory: pathlib.Path, steps: list[int]) -> str:
    return (f"{directory} holds checkpoint step(s) {steps} without a {MANIFEST} (saved by an older jaxskill, or "
            "killed before its manifest was written), so their files cannot be checked: start over (jaxskill "
            "train-pinn --restart; re-save or retrain an estimator) or, if you trust the files, vouch for them "
            f"with jaxskill.checkpoint.write_manifest('{directory / str(steps[-1])}')")


def verify_manifest(step_dir, *, where: str | None = None) -> None:
    """Check every file listed in ``<step_dir>``'s manifest against its size and sha256.

    Raises:
        ValueError: the manifest is missing or unreadable, or a file is missing, truncated or altered (one line
            naming the file with the expected and found size and hash; ``where`` prefixes it).
    """
    step_dir = pathlib.Path(step_dir).absolute()
    where = where or f"checkpoint step {step_dir.name} in {step_dir.parent}"
    path = step_dir / MANIFEST
    if not path.is_file():
        raise ValueError(_no_manifest_hint(step_dir.parent, [int(step_dir.name)]) if step_dir.name.isdigit()
                         else f"{where}: no {MANIFEST}; its files cannot be checked")
    try:
        doc = json.loads(path.read_text())
        files = doc["files"] if isinstance(doc, dict) and doc.get("format") == _MANIFEST_FORMAT else None
        if not isinstance(files, dict) or not files:
            raise ValueError(f"not a {_MANIFEST_FORMAT} manifest")
        if doc.get("sha256") != _self_hash(files):
            raise ValueError(f"its checksum is {str(doc.get('sha256'))[:16]}, its contents hash to "
                             f"{_self_hash(files)[:16]}")
        listed = {str(rel): (int(entry["bytes"]), str(entry["sha256"])) for rel, entry in files.items()}
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise ValueError(f"{where}: file {MANIFEST} is corrupt: expected a {_MANIFEST_FORMAT} JSON manifest, "
                         f"found a damaged one ({err})") from err
    for rel, (size, digest) in sorted(listed.items()):
        file = step_dir / rel
        if not file.is_file():
            raise ValueError(f"{where}: file {rel} is missing: expected {size} bytes, sha256 {digest[:16]}")
        found = _hash(file)
        if found != (size, digest):
            raise ValueError(f"{where}: file {rel} is corrupt: expected {size} bytes, sha256 {digest[:16]}, "
                             f"found {found[0]} bytes, sha256 {found[1][:16]}")


def _whole(directory: pathlib.Path) -> tuple[list[int], list[int]]:
    """``(steps with a manifest, all finished steps)``."""
    steps = _steps(directory)
    return [s for s in steps if (directory / str(s) / MANIFEST).is_file()], steps


def _pick(directory: pathlib.Path, step: int | None) -> int:
    """The step to read (default: the newest with a manifest), its files verified."""
    whole, steps = _whole(directory)
    if not steps:
        missing = "" if directory.is_dir() else " (no such directory)"
        raise FileNotFoundError(f"no checkpoint in {directory}{missing}")
    if not whole and step is None:
        raise ValueError(_no_manifest_hint(directory, steps))
    step = whole[-1] if step is None else int(step)
    if step not in steps:
        raise FileNotFoundError(f"no checkpoint step {step} in {directory}; it has steps {steps}")
    verify_manifest(directory / str(step), where=f"checkpoint step {step} in {directory}")
    return step


def _ours(p: pathlib.Path) -> bool:
    """Whether ``p`` is a checkpoint folder this module (through orbax) wrote: ``<step>/`` with orbax's
    ``_CHECKPOINT_METADATA``, or an unfinished ``<step>.orbax-checkpoint-tmp*``; only those are ever deleted."""
    step = p.name.split(".", 1)[0]
    return p.is_dir() and not p.is_symlink() and step.isdigit() and (
        (p.name == step and (p / "_CHECKPOINT_METADATA").is_file()) or p.name.startswith(f"{step}.{_TMP}"))


def clear(directory) -> list[pathlib.Path]:
    """Delete this module's checkpoints in ``directory``: step folders orbax finished (``<step>/`` with its
    ``_CHECKPOINT_METADATA``) and unfinished ones (``<step>.orbax-checkpoint-tmp*``); anything else is left,
    and the directory itself is removed only when that leaves it empty. Returns what was deleted."""
    directory = pathlib.Path(directory).absolute()
    if not directory.is_dir():
        return []
    gone = []
    for p in sorted(directory.iterdir()):
        if _ours(p):
            shutil.rmtree(p)
            gone.append(p)
    if not any(directory.iterdir()):
        directory.rmdir()
    return gone


def save(directory, step: int, items: dict, metadata: dict, *, max_to_keep: int = 3) -> pathlib.Path:
    """Save the array leaves of ``items`` and the JSON ``metadata`` as checkpoint ``step`` under ``directory``.

    Args:
        directory: checkpoint root (created if missing); one sub-folder per step.
        step: training step, non-negative and larger than every step already in ``directory``.
        items: name -> pytree (equinox modules, optax states, ``eqx.nn.State``, numpy/jax arrays, ``None``, ...).
            Only array leaves (``eqx.is_array``) are written, each with its shape and dtype, bit-exact (float64
            and integer leaves included); python scalars and other non-array leaves are not saved.
        metadata: JSON-able dict describing the run (e.g. ``{"architecture": "TCNPINN", "n_channels": 37}``);
            tuples come back as lists.
        max_to_keep: after the save, only the newest ``max_to_keep`` steps are kept.

    Returns:
        The step's folder ``directory/<step>``, complete on return (the save blocks until written and renamed).

    Raises:
        ValueError: ``items`` is not a dict of str names or holds no array at all, ``metadata`` is not a JSON-able
            dict, ``max_to_keep < 1``, or ``step`` is negative or not newer than the latest saved step.
    """
    directory = pathlib.Path(directory).absolute()
    _check_names(directory, "items", items)
    _check_names(directory, "metadata", metadata)
    step = int(step)
    if max_to_keep < 1:
        raise ValueError(f"max_to_keep must be at least 1, got {max_to_keep}")
    if step < 0:
        raise ValueError(f"checkpoint step must be non-negative, got {step}")
    try:
        metadata = json.loads(json.dumps(metadata))
    except (TypeError, ValueError) as err:
        raise ValueError(f"checkpoint metadata for {directory} is not JSON-able: {err}") from err
    arrays = {}
    for name, tree in items.items():
        flat = _flatten(name, tree)
        arrays[name] = dict(zip(flat.paths, flat.leaves))
    if not any(arrays.values()):
        raise ValueError(f"checkpoint items for {directory} hold no arrays: {sorted(items)}")
    whole, existing = _whole(directory)
    for leftover in (s for s in existing if whole and s > whole[-1]):  # killed before its manifest (one writer)
        if _ours(directory / str(leftover)):
            shutil.rmtree(directory / str(leftover))
    existing = [s for s in existing if not whole or s <= whole[-1]]
    if existing and step <= existing[-1]:
        raise ValueError(f"checkpoint step {step} is not newer than the latest step {existing[-1]} in {directory}; "
                         "steps must increase (use a new directory or delete the newer steps)")
    args = ocp.args.Composite(**{_ARRAYS: ocp.args.StandardSave(arrays), _METADATA: ocp.args.JsonSave(metadata)})
    with _manager(directory, create=True) as manager:  # no max_to_keep: pruned below, once the manifest is in
        manager.save(step, args=args, force=True)  # without force, orbax silently skips steps <= its latest
        manager.wait_until_finished()
    write_manifest(directory / str(step))
    for old in [*existing, step][:-max_to_keep]:
        if _ours(directory / str(old)):
            shutil.rmtree(directory / str(old))
    return directory / str(step)


def latest_step(directory) -> int | None:
    """Newest complete checkpoint step in ``directory``; ``None`` if it has none or does not exist.

    Folders of unfinished saves (orbax's ``*.orbax-checkpoint-tmp*``) and steps without a manifest are not
    counted; a directory whose steps all lack one raises ValueError (what to do is in the message).
    """
    directory = pathlib.Path(directory).absolute()
    whole, steps = _whole(directory)
    if steps and not whole:
        raise ValueError(_no_manifest_hint(directory, steps))
    return whole[-1] if whole else None


def read_metadata(directory, *, step: int | None = None) -> tuple[dict, int]:
    """``(metadata, step)`` of checkpoint ``step`` (default: the latest), without reading any array; what a
    caller needs to build the templates for :func:`restore`. Errors as in :func:`restore`."""
    directory = pathlib.Path(directory).absolute()
    step = _pick(directory, step)
    with _manager(directory) as manager:
        try:
            metadata = manager.restore(step, args=ocp.args.Composite(**{_METADATA: ocp.args.JsonRestore()}))[_METADATA]
        except Exception as err:
            raise ValueError(f"checkpoint step {step} in {directory} is corrupt or unreadable: {err}") from err
    if not isinstance(metadata, dict):
        raise ValueError(f"checkpoint step {step} in {directory} is corrupt or unreadable: no metadata dict")
    return metadata, step


def _check_metadata(where: str, saved: dict, expect: dict) -> None:
    diffs = []
    for key, want in json.loads(json.dumps(expect)).items():
        if key not in saved:
            diffs.append(f"{key}: checkpoint has no such key, expected {want!r}")
        elif saved[key] != want:
            diffs.append(f"{key}: checkpoint has {saved[key]!r}, expected {want!r}")
    if diffs:
        raise ValueError(f"{where} has different metadata: " + "; ".join(diffs))


def _check_item(where: str, name: str, flat: _Flat, saved: dict) -> None:
    for path in flat.paths:
        if path not in saved:
            raise ValueError(f"{where}: item {name!r} differs in structure: leaf {path!r} is in the template "
                             "but not in the checkpoint")
    for path in saved:
        if path not in flat.paths:
            raise ValueError(f"{where}: item {name!r} differs in structure: leaf {path!r} is in the checkpoint "
                             "but not in the template")
    for path, leaf in zip(flat.paths, flat.leaves):
        have = (tuple(saved[path].shape), np.dtype(saved[path].dtype))
        want = (tuple(leaf.shape), np.dtype(leaf.dtype))
        if have != want:
            raise ValueError(f"{where}: item {name!r}, leaf {path!r}: checkpoint has shape {have[0]} {have[1]}, "
                             f"template expects shape {want[0]} {want[1]}")
        if jax.dtypes.canonicalize_dtype(want[1]) != want[1]:
            raise ValueError(f"{where}: item {name!r}, leaf {path!r} is {want[1]}, which JAX cannot hold with "
                             "jax_enable_x64 off; enable it to restore the leaf bit-exactly")


def restore(directory, like: dict, *, step: int | None = None, expect: dict | None = None) -> tuple[dict, dict, int]:
    """Restore checkpoint ``step`` (default: the latest) of ``directory`` into the templates ``like``.

    Args:
        directory: checkpoint root written by :func:`save`.
        like: name -> template pytree with the structure, shapes and dtypes of each saved item (e.g. a freshly
            initialised model and its optimizer state; array leaves may be ``jax.ShapeDtypeStruct``, as from
            ``eqx.filter_eval_shape``). Its non-array parts are kept; static fields are not compared (put what
            must match into the metadata and pass it as ``expect``). All saved items must be in ``like``.
        step: which step to read; ``None`` reads the latest (:func:`latest_step`).
        expect: metadata entries the checkpoint must have (compared after a JSON round trip).

    Returns:
        ``(items, metadata, step)``: the templates with every array leaf replaced by the saved array (a jax array on
        the default device, same dtype and values), the saved metadata dict and the step read.

    Raises:
        FileNotFoundError: ``directory`` is missing or holds no complete checkpoint, or ``step`` is not in it.
        ValueError: the metadata disagrees with ``expect`` (names each key with saved and expected value); the item
            names or an item's leaves differ from the template (names the item and the first differing leaf path);
            a leaf's shape or dtype differs (names item, leaf path, saved and expected shape/dtype); a 64-bit leaf
            is restored with x64 off; a file of the step differs from its manifest or the step has none (names
            the file, expected and found size and sha256); the step is unreadable (chained to orbax's error).
    """
    directory = pathlib.Path(directory).absolute()
    _check_names(directory, "templates", like)
    step = _pick(directory, step)
    where = f"checkpoint step {step} in {directory}"
    corrupt = f"{where} is corrupt or unreadable"
    templates = {name: _flatten(name, tree) for name, tree in like.items()}
    with _manager(directory) as manager:
        try:
            metadata = manager.restore(step, args=ocp.args.Composite(**{_METADATA: ocp.args.JsonRestore()}))[_METADATA]
            saved = manager.item_metadata(step)[_ARRAYS]
            saved = getattr(saved, "tree", saved)
        except Exception as err:  # orbax/tensorstore raise many types for damaged files
            raise ValueError(f"{corrupt}: {err}") from err
        for item, value in ((_METADATA, metadata), (_ARRAYS, saved)):
            if not isinstance(value, dict):
                raise ValueError(f"{corrupt}: its {item!r} part is missing or not a dict")
        if expect:
            _check_metadata(where, metadata, expect)
        for name in like:
            if name not in saved:
                raise ValueError(f"{where}: item {name!r} is in the template but not in the checkpoint "
                                 f"(checkpoint items: {sorted(saved)})")
        for name in saved:
            if name not in like:
                raise ValueError(f"{where}: item {name!r} is in the checkpoint but not in the template "
                                 f"(template items: {sorted(like)})")
        for name, flat in templates.items():
            _check_item(where, name, flat, saved[name])
        sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        abstract = {name: {path: jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=sharding)
                           for path, leaf in zip(flat.paths, flat.leaves)} for name, flat in templates.items()}
        try:
            arrays = manager.restore(step, args=ocp.args.Composite(**{_ARRAYS: ocp.args.StandardRestore(abstract)}))
            arrays = arrays[_ARRAYS]
        except Exception as err:
            raise ValueError(f"{corrupt}: {err}") from err
    restored = {}
    for name, flat in templates.items():
        leaves = [arrays[name][path] if impl is None else jax.random.wrap_key_data(arrays[name][path], impl=impl)
                  for path, impl in zip(flat.paths, flat.impls)]
        restored[name] = eqx.combine(jax.tree_util.tree_unflatten(flat.treedef, leaves), flat.rest)
    return restored, metadata, step
