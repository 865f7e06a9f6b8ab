"""Batches over many devices: JAX's own sharding engine on a 1-D ``"batch"`` mesh.

Every batched kernel of jaxskill works on one item and is vmapped over a leading batch axis. This module
runs such a kernel with that axis split over every device JAX sees: the batch is padded to a multiple of
the device count (by repeating its last item, so the kernel only ever sees valid data), placed with
``NamedSharding(mesh, P("batch"))``, run as ``jit(shard_map(vmap(fn)))`` (each device vmaps its own slice:
no communication, whatever the kernel does inside), and the padding is cut off the results. The same
code runs on one CPU, one GPU, eight GPUs, or several hosts after ``jax.distributed.initialize`` (the
mesh then spans every process's devices); there is no separate path per device count.

Data-parallel training is the other pattern: the batch sharded, the parameters replicated
(:func:`replicate`), and the unchanged jitted train step called on them; XLA's partitioner then inserts
the all-reduce that averages the gradients (:func:`data_parallel`).

Examples (static configuration goes in with :func:`functools.partial`; ``in_axes`` marks per positional
argument whether it is batched (0) or shared by every item (None))::

    from functools import partial
    from jaxskill import dmp, gmm, hsmm, identify, scale
    from jaxskill.synth import human, protocols

    mesh = scale.batch_mesh()                                   # all devices
    # population simulation + identification: keys (B, 2), subjects = human.sample_population(key, B)
    res = scale.map(partial(protocols.zhang2025_protocol, n_trials=3), keys, subjects, mesh=mesh)
    # batch DMP fit and rollout: demos (B, T, D)
    dmps = scale.map(partial(dmp.fit, dt=0.001, n_basis=50), demos, mesh=mesh)
    x, xd, xdd = scale.map(partial(dmp.rollout, n_steps=1000, dt=0.001), dmps, mesh=mesh)
    # ... or with one least-squares solve per device (fn takes the device's whole slice)
    x = scale.map(lambda y: jnp.moveaxis(dmp.rollout(dmp.fit(y, 0.001), 1000, 0.001)[0], 0, 1), demos,
                  batched=True)                               # (B, T, D)
    # GMM EM over datasets: keys (B, 2), data (B, N, D)
    fits, info = scale.map(partial(gmm.fit_gmm, n_components=5, n_iter=100), keys, data)
    # HSMM forward of B sequences (T, d) under one model
    log_alpha, h = scale.map(partial(hsmm.forward, in_idx=[0]), model, xs, in_axes=(None, 0))
    # MJX rollouts / the tuning loss: jaxskill.sim.engine.sharded_vmap is scale.sharded
    # PINN data-parallel training
    step = scale.data_parallel(pinn.make_train_step(opt, lam_max=0.4, warmup_steps=100), batch_argnums=(4,))

(``batched=True`` fns must return arrays with the batch axis first: wrap a time-first rollout in
``jnp.moveaxis``.) For repeated calls build the compiled callable once with :func:`sharded`.

A batch that does not divide the device count comes back unpadded as a replicated array (a
``NamedSharding`` must divide the axis it splits); ``strip=False`` returns the padded, still sharded
results and the true batch size instead. On several hosts every process passes the same global batch
and gets global arrays back (``jax.experimental.multihost_utils.process_allgather`` brings them home).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.core
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

__all__ = ["AXIS", "batch_mesh", "batch_size", "pad", "unpad", "shard", "replicate", "sharded", "map",
           "data_parallel", "Sharded"]

AXIS = "batch"


def batch_mesh(devices=None) -> Mesh:
    """A 1-D :class:`jax.sharding.Mesh` with axis ``"batch"`` over ``devices`` (default: ``jax.devices()``,
    every device of every process)."""
    devices = jax.devices() if devices is None else list(devices)
    if len(devices) == 0:
        raise ValueError("devices must hold at least one device, got none.")
    return Mesh(np.asarray(devices), (AXIS,))


def _mesh(mesh) -> Mesh:
    if mesh is None:
        return batch_mesh()
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh must be a jax.sharding.Mesh (see scale.batch_mesh), got {type(mesh).__name__}.")
    if mesh.axis_names != (AXIS,):
        raise ValueError(f"mesh must be 1-D with axis ({AXIS!r},), got axes {mesh.axis_names}.")
    return mesh


def _is_tracer(tree) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(tree))


def _as_arrays(name: str, tree):
    def conv(x):
        if isinstance(x, (jax.Array, np.ndarray)):
            return x
        try:
            return jnp.asarray(x)
        except TypeError as err:
            raise TypeError(f"{name}: every leaf must be an array (pass static configuration with "
                            f"functools.partial), got a {type(x).__name__}.") from err
    return jax.tree.map(conv, tree)


def batch_size(tree, name: str = "batch") -> int:
    """The common leading size of every array leaf of ``tree``; ValueError if they differ or are scalars."""
    sizes = set()
    for leaf in jax.tree.leaves(tree):
        shape = np.shape(leaf)
        if len(shape) == 0:
            raise ValueError(f"{name}: every batched leaf needs a leading batch axis, got a scalar.")
        sizes.add(shape[0])
    if not sizes:
        raise ValueError(f"{name} holds no arrays.")
    if len(sizes) != 1:
        raise ValueError(f"{name}: all batched leaves need the same leading size, got {sorted(sizes)}.")
    return sizes.pop()


def pad(tree, multiple: int):
    """Pad the leading axis of every leaf to a multiple of ``multiple`` by repeating the last item.

    Returns ``(padded tree, n)`` with ``n`` the original batch size (nothing is copied when it divides).
    """
    if not isinstance(multiple, (int, np.integer)) or multiple < 1:
        raise ValueError(f"multiple must be a positive integer, got {multiple!r}.")
    n = batch_size(tree)
    if n == 0:
        raise ValueError("the batch is empty (leading size 0); there is nothing to pad from.")
    extra = (-n) % multiple
    if extra == 0:
        return tree, n
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)], axis=0), tree), n


def unpad(tree, n: int):
    """The first ``n`` items of every leaf (drops what :func:`pad` added)."""
    return jax.tree.map(lambda x: x if x.shape[0] == n else x[:n], tree)


def _put(tree, sharding):
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)
    # several hosts: every process holds the global batch; each device takes its slice from it
    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])
    return jax.tree.map(put, tree)


def shard(tree, mesh: Mesh | None = None, *, pad_batch: bool = True):
    """Place a batch on ``mesh`` split along its leading axis (``NamedSharding(mesh, P("batch"))``).

    Returns ``(placed tree, n)``: padded (by repeating the last item) to a multiple of the device count
    unless ``pad_batch=False``, in which case a batch that does not divide raises ValueError.
    """
    mesh = _mesh(mesh)
    tree = _as_arrays("tree", tree)
    if pad_batch:
        tree, n = pad(tree, mesh.size)
    else:
        n = batch_size(tree)
        if n % mesh.size:
            raise ValueError(f"the batch size {n} does not divide the {mesh.size} devices of the mesh; pad it "
                             f"(scale.pad) or choose a multiple of {mesh.size}.")
    return _put(tree, NamedSharding(mesh, P(AXIS))), n


def replicate(tree, mesh: Mesh | None = None):
    """Place every array leaf of ``tree`` whole on every device of ``mesh`` (other leaves are kept)."""
    mesh = _mesh(mesh)
    spec = NamedSharding(mesh, P())
    leaves, treedef = jax.tree.flatten(tree)
    placed = [_put(x, spec) if isinstance(x, (jax.Array, np.ndarray)) else x for x in leaves]
    return jax.tree.unflatten(treedef, placed)


# 0 or None for every positional argument, or one of them per argument
InAxes = int | Sequence[int | None] | None


def _normalize_axes(in_axes: InAxes, n_args: int) -> tuple[int | None, ...]:
    """One entry per argument: a single 0 or None repeated ``n_args`` times, or the checked tuple."""
    if in_axes is None or isinstance(in_axes, int):
        return (in_axes,) * n_args
    in_axes = tuple(in_axes)
    if any(ax not in (0, None) for ax in in_axes):
        raise ValueError(f"in_axes entries must be 0 or None (0: batched, None: shared), got {in_axes}.")
    return in_axes


class Sharded:
    """``fn`` vmapped over the batch axis and split over a mesh; see :func:`sharded`."""

    def __init__(self, fn: Callable, in_axes: InAxes = 0, *, mesh: Mesh | None = None, batched: bool = False,
                 strip: bool = True):
        if not callable(fn):
            raise TypeError(f"fn must be callable, got {type(fn).__name__}.")
        if in_axes not in (0, None) and not isinstance(in_axes, (tuple, list)):
            raise ValueError(f"in_axes must be 0, None or a tuple of them (one per argument), got {in_axes!r}.")
        _normalize_axes(in_axes, 0)  # checks a tuple's entries
        self.fn, self.in_axes, self.mesh, self.batched, self.strip = fn, in_axes, _mesh(mesh), batched, strip
        self._compiled: dict = {}

    def _kernel(self, axes):
        if axes in self._compiled:
            return self._compiled[axes]
        mesh = self.mesh
        local = self.fn if self.batched else jax.vmap(self.fn, in_axes=axes)
        specs = tuple(P(AXIS) if ax == 0 else P() for ax in axes)
        # check_vma=False: MJX conditionals and eqx.error_if mix per-shard and replicated values.
        body = jax.shard_map(local, mesh=mesh, in_specs=specs, out_specs=P(AXIS), check_vma=False)
        shardings = tuple(NamedSharding(mesh, s) for s in specs)
        entry = (body, jax.jit(body, in_shardings=shardings, out_shardings=NamedSharding(mesh, P(AXIS))))
        self._compiled[axes] = entry
        return entry

    def padded(self, *args) -> tuple[Any, int]:
        """``(results, n)``: the results of the padded batch, still split over the mesh, and the true
        batch size ``n`` (the first ``n`` rows are the answer)."""
        axes = _normalize_axes(self.in_axes, len(args))
        if len(axes) != len(args):
            raise ValueError(f"expected {len(axes)} positional arguments (one per in_axes entry), got {len(args)}.")
        if not any(ax == 0 for ax in axes):
            raise ValueError("in_axes marks no argument as batched (0); there is no batch to split.")
        args = tuple(_as_arrays(f"argument {i}", a) for i, a in enumerate(args))
        sizes = {batch_size(a, f"argument {i}") for i, (a, ax) in enumerate(zip(args, axes)) if ax == 0}
        if len(sizes) != 1:
            raise ValueError(f"the batched arguments have different batch sizes {sorted(sizes)}.")
        n = sizes.pop()
        args = tuple(pad(a, self.mesh.size)[0] if ax == 0 else a for a, ax in zip(args, axes))
        body, jitted = self._kernel(axes)
        if _is_tracer(args):  # inside an outer jit: shard_map places the operands itself
            return body(*args), n
        return jitted(*(_put(a, NamedSharding(self.mesh, P(AXIS) if ax == 0 else P()))
                        for a, ax in zip(args, axes))), n

    def __call__(self, *args) -> Any:
        out, n = self.padded(*args)
        return unpad(out, n) if self.strip else (out, n)


def sharded(fn: Callable, in_axes: InAxes = 0, *, mesh: Mesh | None = None, batched: bool = False,
            strip: bool = True) -> Sharded:
    """``fn`` run over a batch split across ``mesh`` (default: every device): compile once, call often.

    Args:
        fn: the per-item kernel (``batched=False``; it is vmapped) or a kernel that already takes a
            leading batch axis (``batched=True``; each device calls it on its own slice, e.g. one
            least-squares solve for all its demonstrations). Every output needs the batch axis first.
        in_axes: 0 (every argument batched on its leading axis), or a tuple with one entry per positional
            argument: 0 (batched) or None (the same value for every item, replicated).
        mesh: a :func:`batch_mesh`.
        batched: see ``fn``.
        strip: cut the padding off the results (default); ``False`` returns ``(padded results, n)``,
            still sharded over the mesh (also available as the callable's ``.padded(*args)``).

    Returns:
        A callable ``(*args) -> results`` with the batch axis first. Inside another ``jit`` it composes (the
        outer computation then owns the placement).
    """
    return Sharded(fn, in_axes, mesh=mesh, batched=batched, strip=strip)


def map(fn: Callable, *args, in_axes: InAxes = 0, mesh: Mesh | None = None, batched: bool = False, strip: bool = True):  # noqa: A001
    """``sharded(fn, in_axes, mesh=mesh, batched=batched, strip=strip)(*args)`` (compiles on every new
    ``fn``; keep a :func:`sharded` callable for repeated calls)."""
    return sharded(fn, in_axes, mesh=mesh, batched=batched, strip=strip)(*args)


def data_parallel(step: Callable, batch_argnums=(0,), *, mesh: Mesh | None = None) -> Callable:
    """Data-parallel wrapper of a jitted training step: the arguments in ``batch_argnums`` are split over
    ``mesh`` along their leading (batch) axis, every other array argument is replicated, and ``step`` is
    called unchanged. Because a loss that averages over the batch then spans all devices, XLA averages the
    gradients across them (an all-reduce) and the updated parameters come back replicated.

    The batch must divide the device count (padding would weight the repeated items twice in the loss).
    """
    mesh = _mesh(mesh)
    batch_argnums = tuple(int(i) for i in batch_argnums)

    def call(*args):
        out = []
        for i, a in enumerate(args):
            if i in batch_argnums:
                out.append(shard(a, mesh, pad_batch=False)[0])
            else:
                out.append(replicate(a, mesh))
        return step(*out)

    return call
