"""Training the estimators (Srivastava 2025 section II-B, Table I): Optax Adam, early stopping, orbax checkpoints.

:func:`fit` trains a TCN-MLP or TCN-PINN on a :class:`~jaxskill.pinn.dataset.WindowSet`: inputs z-scored with
the training set's statistics (the axis channels left raw), targets median-normalized inside the data loss
(eq. 7), the physics loss of eq. 8 weighted by lambda, which a cosine warm-up raises to ``lam_max`` (eq. 6).
Batches of 64 drawn without replacement each epoch (the remainder that does not fill a batch is left to the
next epoch's shuffle), up to 300 epochs, early stopping with patience 30 on the validation objective at full
lambda; the best epoch's weights are returned. The whole train step is one jitted function
(:func:`make_train_step`). With ``checkpoint_dir`` every epoch is saved with orbax and an interrupted run
resumes from the last one, only on the same windows and settings: the checkpoint records the config and a
fingerprint (sha256) of the training and validation windows, and resuming with others is refused with the
difference named.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from .. import checkpoint
from .dataset import CHANNEL_GROUPS, MLP_GROUPS, PINN_GROUPS, WindowSet, channel_indices, fingerprint, pulse_frame
from .models import TARGETS, TCNMLP, TCNPINN, WINDOW, Metrics, apply, data_loss, metrics, physics_loss, physics_weight

_AXIS = channel_indices("axis")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run.

    ``kind``: ``"mlp"`` or ``"pinn"``; ``groups``: input channel groups (default: the model's, Srivastava 2025);
    ``lam_max``: the physics weight's final value (0 turns the physics loss off; it needs the PINN's
    motion channels only through the loss, so any model can use it); ``targets``: ``"true"`` or ``"ols"``;
    ``warmup_epochs``: length of the cosine warm-up of lambda; ``physics``: the TCN-PINN's form of eq. 8,
    ``"axis"`` (default: Srivastava's eq. 5 along the pulse axis, which misses the force of the hand's off-axis
    motion) or ``"row"`` (the network also predicts the off-axis entries of each parameter's row and the force
    is reconstructed from the 3-D motion, :func:`jaxskill.pinn.models.reconstructed_force`; at full size on true
    targets it beat lambda = 0 on held-out subjects, the axis form did not). The TCN-MLP always uses the axis form.
    ``physics_params``: the
    estimates eq. 8 trains (default all three); the others enter its reconstructed force with their gradient
    stopped, so only the data loss fits them (on the simulated arm eq. 8's optimum for D lies furthest from the
    true damping).
    """

    kind: str = "pinn"
    groups: tuple[str, ...] | None = None
    lam_max: float = 0.4
    targets: str = "true"
    lr: float = 1e-3
    batch_size: int = 64
    max_epochs: int = 300
    patience: int = 30
    warmup_epochs: int = 30
    seed: int = 0
    physics: str = "axis"
    physics_params: tuple[str, ...] = TARGETS

    def __post_init__(self):
        if self.kind not in ("mlp", "pinn"):
            raise ValueError(f"kind must be 'mlp' or 'pinn', got {self.kind!r}.")
        if self.targets not in ("true", "ols"):
            raise ValueError(f"targets must be 'true' or 'ols', got {self.targets!r}.")
        if self.physics not in ("row", "axis"):
            raise ValueError(f"physics must be 'row' or 'axis', got {self.physics!r}.")
        if not (math.isfinite(self.lam_max) and self.lam_max >= 0):  # written so that NaN fails too
            raise ValueError(f"lam_max must be a finite number >= 0, got {self.lam_max}.")
        if not self.physics_params or not set(self.physics_params) <= set(TARGETS):
            raise ValueError(f"physics_params must be a non-empty subset of {TARGETS}, got {self.physics_params!r} "
                             "(lam_max=0 turns the physics loss off).")
        for name in ("batch_size", "max_epochs", "patience"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}.")
        channel_indices(self.input_groups)  # validates the names

    @property
    def input_groups(self) -> tuple[str, ...]:
        if self.groups is not None:
            return tuple(self.groups)
        return MLP_GROUPS if self.kind == "mlp" else PINN_GROUPS

    @property
    def coupling(self) -> bool:
        """Whether the network has the off-axis outputs of the row-form physics loss."""
        return self.kind == "pinn" and self.physics == "row"

    @property
    def channels(self) -> tuple[int, ...]:
        return channel_indices(self.input_groups)

    def metadata(self) -> dict:
        """What a checkpoint of this run must match to be restored into it."""
        return {"architecture": "TCNMLP" if self.kind == "mlp" else "TCNPINN", "n_channels": len(self.channels),
                "groups": list(self.input_groups), "window": WINDOW,
                **({"coupling": True} if self.coupling else {})}


class Normalization(eqx.Module):
    """Training-set statistics: per-channel ``mean``, ``std`` ``(C,)`` of the selected inputs (axis channels
    0 and 1, i.e. left raw), ``median`` ``(3,)`` of |target| (eq. 7 and 10) and ``f_scale`` the median |F|
    (eq. 8, N)."""

    mean: Float[Array, " C"]
    std: Float[Array, " C"]
    median: Float[Array, " 3"]
    f_scale: Float[Array, ""]
    channels: tuple[int, ...] = eqx.field(static=True)

    def __call__(self, x):
        """Select and z-score raw windows ``(..., 49, 37)`` -> ``(..., 49, C)``."""
        x = jnp.asarray(x)
        if x.shape[-2:] != (WINDOW, sum(b - a for a, b in CHANNEL_GROUPS.values())):
            raise ValueError(f"windows must have shape (..., {WINDOW}, 37) (all channels, before selection), "
                             f"got {x.shape}.")
        return (x[..., self.channels] - self.mean) / self.std


def normalization(train: WindowSet, channels, targets: str) -> Normalization:
    """Statistics of the training windows (:class:`Normalization`)."""
    x = np.asarray(train.x, np.float64)[..., list(channels)]
    mean = x.mean(axis=(0, 1))
    std = x.std(axis=(0, 1))
    is_axis = np.isin(np.asarray(channels), _AXIS)
    mean = np.where(is_axis, 0.0, mean)
    std = np.where(is_axis | (std < 1e-12), 1.0, std)
    y = np.abs(np.asarray(train.targets(targets), np.float64))
    dtype = jnp.float32
    return Normalization(jnp.asarray(mean, dtype), jnp.asarray(std, dtype), jnp.asarray(np.median(y, axis=0), dtype),
                         jnp.asarray(np.median(np.abs(train.force)), dtype), tuple(int(c) for c in channels))


class Batch(eqx.Module):
    """A batch of ``B`` windows: raw inputs ``x (B, 49, 37)``, targets ``y (B, 3)``, the signals along the
    pulse axis ``(B, 49)`` of the physics loss and, for its row form, the acceleration, velocity and
    displacement in the pulse's frame ``(B, 49, 3)`` (:func:`jaxskill.pinn.dataset.pulse_frame`; None when
    the model has no coupling outputs)."""

    x: Float[Array, "B 49 37"]
    y: Float[Array, "B 3"]
    acc: Float[Array, "B 49"]
    vel: Float[Array, "B 49"]
    disp: Float[Array, "B 49"]
    force: Float[Array, "B 49"]
    acc3: Float[Array, "B 49 3"] | None = None
    vel3: Float[Array, "B 49 3"] | None = None
    disp3: Float[Array, "B 49 3"] | None = None


def batch_of(ws: WindowSet, idx, targets: str, *, frame: bool = False) -> Batch:
    """The windows ``idx`` of ``ws`` as a :class:`Batch` (float32), with the pulse-frame signals if ``frame``."""
    f = lambda a: jnp.asarray(np.asarray(a)[idx], jnp.float32)  # noqa: E731
    kin3 = tuple(f(a) for a in pulse_frame(ws)) if frame else (None, None, None)
    return Batch(f(ws.x), f(ws.targets(targets)), f(ws.acc), f(ws.vel), f(ws.disp), f(ws.force), *kin3)


def objective(model, state, norm: Normalization, batch: Batch, key, lam, *, inference: bool,
              physics_params: tuple[str, ...] = TARGETS):
    """Eq. 6 on one batch: ``(total, (data, phys, new_state))``. A TCN-PINN with coupling outputs gets the
    row form of eq. 8 (its off-axis entries are predicted in units of the training median). Eq. 8's gradient
    reaches only the estimates in ``physics_params``."""

    def physics_view(pred):  # eq. 8 sees every estimate but trains only those in physics_params
        if set(physics_params) >= set(TARGETS):
            return pred
        trained = jnp.asarray([t in physics_params for t in TARGETS])
        return jnp.where(trained, pred, jax.lax.stop_gradient(pred))

    if getattr(model, "coupling", False):
        if batch.acc3 is None:
            raise ValueError("the model has coupling outputs: its batch needs the pulse-frame signals "
                             "(batch_of(..., frame=True)).")
        pred, coupling, new_state = model.batched_full(norm(batch.x), state, key=key, inference=inference)
        l_phys = physics_loss(physics_view(pred), batch.acc3, batch.vel3, batch.disp3, batch.force, norm.f_scale,
                              coupling=coupling * norm.median[:, None])
    else:
        pred, new_state = apply(model, state, norm(batch.x), key, inference=inference)
        l_phys = physics_loss(physics_view(pred), batch.acc, batch.vel, batch.disp, batch.force, norm.f_scale)
    l_data = data_loss(pred, batch.y, norm.median)
    return l_data + lam * l_phys, (l_data, l_phys, new_state)


def make_train_step(optimizer: optax.GradientTransformation, *, lam_max: float, warmup_steps: int,
                    physics_params: tuple[str, ...] = TARGETS):
    """The jitted train step ``(model, state, opt_state, norm, batch, step, key) -> (model, state, opt_state,
    (total, data, phys))``; ``step`` is the global step (an int array, so the warm-up does not retrace);
    ``physics_params`` as in :func:`objective`.

    The step does not check its loss for NaN/inf: an in-graph check (``eqx.error_if``) made the CPU step 3-7 %
    slower. :func:`fit` checks each epoch's mean losses on the host instead, before anything is saved."""

    def step_on_arrays(static, params, state, opt_state, norm, batch, step, key):
        lam = physics_weight(step, warmup_steps, lam_max)
        grad_fn = eqx.filter_value_and_grad(objective, has_aux=True)
        (total, (l_data, l_phys, state)), grads = grad_fn(eqx.combine(params, static), state, norm, batch, key, lam,
                                                          inference=False, physics_params=physics_params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return eqx.apply_updates(params, updates), state, opt_state, (total, l_data, l_phys)

    # jax.jit over the model's arrays with its static part as a hashed static argument: ~3 % less host time
    # per step on the CPU than eqx.filter_jit, which filters and recombines every argument on each call
    jitted = jax.jit(step_on_arrays, static_argnums=0)

    def train_step(model, state, opt_state, norm, batch, step, key):
        params, static = eqx.partition(model, eqx.is_array)
        params, state, opt_state, losses = jitted(static, params, state, opt_state, norm, batch, step, key)
        return eqx.combine(params, static), state, opt_state, losses

    return train_step


def make_epoch(train_step, *, scan: bool | None = None):
    """One epoch of ``train_step`` over the batches, gathered on the device from the whole training set.
    ``(model, state, opt_state, norm, data, order (S, B), step0, key) -> (model, state, opt_state, mean
    losses (3,))``; step ``step0 + i`` uses ``fold_in(key, step0 + i)``.

    ``scan``: run the epoch as one compiled ``lax.scan`` (one dispatch per epoch: what a GPU wants) or as a
    host loop over the jitted step (default: scan except on the CPU backend, where XLA:CPU ran the
    scanned step ~25x slower than the same step called on its own, 3.7 s against 0.15 s at batch 64)."""
    if scan is None:
        scan = jax.default_backend() != "cpu"
    gather = jax.jit(lambda data, idx: jax.tree.map(lambda a: a[idx], data))

    @eqx.filter_jit
    def scanned(model, state, opt_state, norm, data: Batch, order, step0, key):
        params, static = eqx.partition(model, eqx.is_array)

        def body(carry, xs):
            params, state, opt_state = carry
            idx, i = xs
            step = step0 + i
            model, state, opt_state, losses = train_step(eqx.combine(params, static), state, opt_state, norm,
                                                         gather(data, idx), step, jax.random.fold_in(key, step))
            return (eqx.filter(model, eqx.is_array), state, opt_state), jnp.stack(losses)

        steps = jnp.arange(order.shape[0], dtype=jnp.int32)
        (params, state, opt_state), losses = jax.lax.scan(body, (params, state, opt_state), (order, steps))
        return eqx.combine(params, static), state, opt_state, jnp.mean(losses, axis=0)

    def looped(model, state, opt_state, norm, data: Batch, order, step0, key):
        losses = []
        for i in range(order.shape[0]):
            step = step0 + jnp.int32(i)
            model, state, opt_state, step_losses = train_step(model, state, opt_state, norm, gather(data, order[i]),
                                                              step, jax.random.fold_in(key, step))
            losses.append(jnp.stack(step_losses))
        return model, state, opt_state, jnp.mean(jnp.stack(losses), axis=0)

    return scanned if scan else looped


@eqx.filter_jit
def _eval_losses(model, state, norm, batch, lam):
    total, (l_data, l_phys, _) = objective(model, state, norm, batch, jax.random.PRNGKey(0), lam, inference=True)
    return jnp.stack([total, l_data, l_phys])


@eqx.filter_jit
def _predict(model, state, norm, x):
    return apply(model, state, norm(x), jax.random.PRNGKey(0), inference=True)[0]


def predict(model, state, norm: Normalization, x, *, chunk: int = 1024) -> np.ndarray:
    """``[M, D, K]`` ``(N, 3)`` for raw windows ``x`` ``(N, 49, 37)``, at inference (no dropout, running
    BatchNorm statistics); ``chunk`` windows at a time (the last chunk is padded, so one compilation)."""
    x = np.asarray(x, np.float32)
    if x.ndim != 3:
        raise ValueError(f"x must have shape (N, {WINDOW}, 37), got {x.shape}.")
    _check_finite("x", x)
    out = []
    for s in range(0, x.shape[0], chunk):
        part = x[s:s + chunk]
        pad = chunk - part.shape[0] if x.shape[0] > chunk else 0
        padded = np.concatenate([part, np.repeat(part[-1:], pad, axis=0)]) if pad else part
        out.append(np.asarray(_predict(model, state, norm, jnp.asarray(padded)))[:part.shape[0]])
    return np.concatenate(out) if out else np.zeros((0, 3), np.float32)


def evaluate(model, state, norm: Normalization, ws: WindowSet, targets: str) -> tuple[Metrics, np.ndarray]:
    """Eq. 9-11 on a window set against its ``targets`` (nMAE by the training median): ``(metrics, pred)``."""
    pred = predict(model, state, norm, ws.x)
    return metrics(pred, ws.targets(targets), norm.median), pred


def _check_finite(name, a):
    bad = ~np.isfinite(np.asarray(a))
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])
        raise ValueError(f"{name} has non-finite values (NaN/inf) in {rows.size} window(s), e.g. {rows[:5].tolist()}.")


def _check_set(name: str, ws: WindowSet, targets: str):
    if len(ws) == 0:
        raise ValueError(f"{name} holds no windows.")
    if ws.x.ndim != 3 or ws.x.shape[1:] != (WINDOW, 37):
        raise ValueError(f"{name}.x must have shape (N, {WINDOW}, 37), got {ws.x.shape}.")
    for field in ("x", "acc", "vel", "disp", "force"):
        _check_finite(f"{name}.{field}", getattr(ws, field))
    _check_finite(f"{name}.target_{targets}", ws.targets(targets))


class TrainResult(eqx.Module):
    """The best epoch's ``model`` and ``state``, the ``norm`` statistics, the loss ``history`` (per epoch:
    train total/data/phys, val total/data/phys, lambda), ``best_epoch``, ``epochs`` run and ``seconds``."""

    model: eqx.Module
    state: eqx.nn.State | None
    norm: Normalization
    history: dict = eqx.field(static=True)
    best_epoch: int = eqx.field(static=True)
    epochs: int = eqx.field(static=True)
    seconds: float = eqx.field(static=True)


def _check_resume(checkpoint_dir, saved: dict, config: dict, data: dict) -> None:
    """Refuse to resume a checkpoint trained on other windows or settings, naming each difference."""
    diffs = []
    saved_config = saved.get("config")
    saved_config = saved_config if isinstance(saved_config, dict) else {}
    for key in sorted(set(saved_config) | set(config)):
        was, now = saved_config.get(key, "<none>"), config.get(key, "<none>")
        if was != now:
            diffs.append(f"config.{key}: saved {was!r}, given {now!r}")
    saved_data = saved.get("data")
    saved_data = saved_data if isinstance(saved_data, dict) else {}
    for name, what in (("train", "training"), ("val", "validation")):
        if saved_data.get(name) != data[name]:
            was = str(saved_data[name])[:8] if name in saved_data else "none recorded"
            diffs.append(f"{what} windows differ: saved {was}, given {data[name][:8]}")
    if diffs:
        raise ValueError(f"{checkpoint_dir}: refusing to resume a run trained on other data or settings: "
                         + "; ".join(diffs) + " (start over with `jaxskill train-pinn --restart`, or pass another "
                         "checkpoint_dir)")


_HISTORY = ("train_total", "train_data", "train_phys", "val_total", "val_data", "val_phys", "lam")


def fit(train: WindowSet, val: WindowSet, config: TrainConfig = TrainConfig(), *, checkpoint_dir=None,
        progress: bool = True, max_epochs_this_call: int | None = None, checkpoint_every: int = 1) -> TrainResult:
    """Train by Srivastava's recipe (module docstring).

    Args:
        train, val: window sets (only their QC-passed windows should be passed; see ``WindowSet.qc``).
        config: model, inputs, targets, lambda and optimizer settings.
        checkpoint_dir: save every epoch there (orbax) and resume from its latest checkpoint; a checkpoint
            of another config (architecture, inputs, any setting) or of other training or validation windows
            (by :func:`jaxskill.pinn.dataset.fingerprint`) is refused with the difference named, and one whose
            files differ from its manifest with the file named.
        progress: a tqdm bar over epochs with the running losses.
        max_epochs_this_call: stop after this many epochs in this call (a checkpointed run continues on
            the next call); for tests of resumption.
        checkpoint_every: save every this many epochs (and always at the last epoch of the call); an
            interruption loses at most that many.

    Returns:
        :class:`TrainResult`.
    """
    _check_set("train", train, config.targets)
    _check_set("val", val, config.targets)
    if len(train) < config.batch_size:
        raise ValueError(f"train has {len(train)} windows, fewer than one batch ({config.batch_size}).")
    norm = normalization(train, config.channels, config.targets)
    key = jax.random.PRNGKey(config.seed)
    k_init, k_train = jax.random.split(key)
    model, state = _fresh(config, k_init)
    optimizer = optax.adam(config.lr)
    opt_state = optimizer.init(eqx.filter(model, eqx.is_array))
    steps_per_epoch = len(train) // config.batch_size
    train_step = make_train_step(optimizer, lam_max=config.lam_max,
                                 warmup_steps=config.warmup_epochs * steps_per_epoch,
                                 physics_params=tuple(config.physics_params))
    run_epoch = make_epoch(train_step)
    train_data = batch_of(train, np.arange(len(train)), config.targets, frame=config.coupling)  # on the device once
    val_batch = batch_of(val, np.arange(len(val)), config.targets, frame=config.coupling)
    lam_full = jnp.asarray(config.lam_max, jnp.float32)

    history = {k: [] for k in _HISTORY}
    best = (model, state)
    best_val, best_epoch, epoch0 = math.inf, -1, 0
    meta = {**config.metadata(), "config": json.loads(json.dumps(dataclasses.asdict(config))),
            "data": {"train": fingerprint(train), "val": fingerprint(val)}}
    if checkpoint_dir is not None and (last := checkpoint.latest_step(checkpoint_dir)) is not None:
        _check_resume(checkpoint_dir, checkpoint.read_metadata(checkpoint_dir, step=last)[0], meta["config"],
                      meta["data"])
        like = {"model": model, "state": state, "opt_state": opt_state, "best_model": model, "best_state": state,
                "norm": norm}
        items, saved, step = checkpoint.restore(checkpoint_dir, like, step=last,
                                                expect={**config.metadata(), "config": meta["config"]})
        model, state, opt_state = items["model"], items["state"], items["opt_state"]
        best, norm = (items["best_model"], items["best_state"]), items["norm"]
        history = {k: list(saved["history"][k]) for k in _HISTORY}
        best_val, best_epoch, epoch0 = saved["best_val"], saved["best_epoch"], step + 1

    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    bar = tqdm(total=config.max_epochs, initial=epoch0, desc=f"{config.kind} lam={config.lam_max:g}", unit="epoch",
               disable=not progress)
    epoch, done = epoch0, 0
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}.")
    while epoch < config.max_epochs and epoch - best_epoch <= config.patience:
        if max_epochs_this_call is not None and done >= max_epochs_this_call:
            break
        order = np.random.default_rng([config.seed, epoch]).permutation(len(train))
        order = order[:steps_per_epoch * config.batch_size].reshape(steps_per_epoch, config.batch_size)
        model, state, opt_state, mean_losses = run_epoch(model, state, opt_state, norm, train_data,
                                                         jnp.asarray(order, jnp.int32),
                                                         jnp.asarray(epoch * steps_per_epoch, jnp.int32), k_train)
        train_losses = np.asarray(mean_losses)
        if not np.isfinite(train_losses).all():
            last = checkpoint.latest_step(checkpoint_dir) if checkpoint_dir is not None else None
            raise FloatingPointError(
                f"training loss became non-finite (NaN/inf) in epoch {epoch} (mean total/data/phys "
                f"{train_losses.tolist()}); nothing of this epoch was saved"
                + (f", the checkpoint of epoch {last} is intact" if last is not None else "")
                + ". Lower config.lr or check the windows' scales.")
        val_losses = np.asarray(_eval_losses(model, state, norm, val_batch, lam_full))
        lam_now = float(physics_weight((epoch + 1) * steps_per_epoch, config.warmup_epochs * steps_per_epoch,
                                       config.lam_max))
        for k, v in zip(_HISTORY, [*train_losses, *val_losses, lam_now]):
            history[k].append(float(v))
        if val_losses[0] < best_val:
            best_val, best_epoch, best = float(val_losses[0]), epoch, (model, state)
        bar.update(1)
        bar.set_postfix(train=f"{train_losses[0]:.4f}", val=f"{val_losses[0]:.4f}",
                        phys=f"{val_losses[2]:.4f}", lam=f"{lam_now:.2f}", best=best_epoch)
        epoch += 1
        done += 1
        stopping = (epoch >= config.max_epochs or epoch - best_epoch > config.patience
                    or (max_epochs_this_call is not None and done >= max_epochs_this_call))
        if checkpoint_dir is not None and (stopping or done % checkpoint_every == 0):
            items = {"model": model, "state": state, "opt_state": opt_state, "best_model": best[0],
                     "best_state": best[1], "norm": norm}
            checkpoint.save(checkpoint_dir, epoch - 1, items,
                            {**meta, "history": history, "best_val": best_val, "best_epoch": best_epoch})
    bar.close()
    return TrainResult(best[0], best[1], norm, history, best_epoch, epoch, time.perf_counter() - t0)


def save_estimator(directory, result: TrainResult, config: TrainConfig, extra: dict | None = None) -> Path:
    """Write a trained estimator (best weights, BatchNorm state, normalization) as an orbax checkpoint in
    ``directory``, replacing one already there.

    The new estimator is a new, newer step of the same checkpoint folder (the best epoch, or one past the
    step already there), with its manifest; the old step is removed only after that. A kill at any moment
    leaves the old estimator loadable (a newer step without manifest is ignored) or, if there was none, a
    folder :func:`load_estimator` refuses clearly; no sibling temp folder is ever made."""
    directory = Path(directory)
    items = {"model": result.model, "state": result.state, "norm": result.norm}
    meta = {**config.metadata(), "config": dataclasses.asdict(config), "best_epoch": result.best_epoch,
            **(extra or {})}
    on_disk = [int(p.name) for p in directory.iterdir() if p.name.isdigit()] if directory.is_dir() else []
    checkpoint.save(directory, max(result.best_epoch, 0, *(s + 1 for s in on_disk)), items, meta, max_to_keep=1)
    return directory


def _fresh(config: TrainConfig, key):
    """A newly initialised ``(model, state)`` for ``config`` (the template a checkpoint is restored into)."""
    if config.kind == "mlp":
        return eqx.nn.make_with_state(TCNMLP)(key, n_channels=len(config.channels))
    return TCNPINN(key, n_channels=len(config.channels), coupling=config.coupling), None


def config_from_metadata(meta: dict) -> TrainConfig:
    """The :class:`TrainConfig` recorded in a checkpoint's metadata."""
    raw = meta.get("config")
    if not isinstance(raw, dict):
        raise ValueError("checkpoint metadata has no training config; was it written by jaxskill.pinn?")
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}  # JSON values
    return TrainConfig(**fields)


def load_estimator(directory):
    """``(model, state, norm, metadata)`` of an estimator written by :func:`save_estimator`; its files are
    checked against the manifest first (a damaged or missing file, or no manifest, is a ValueError naming it)."""
    meta, step = checkpoint.read_metadata(directory)
    config = config_from_metadata(meta)
    model, state = _fresh(config, jax.random.PRNGKey(0))
    n = len(config.channels)
    norm = Normalization(jnp.zeros(n, jnp.float32), jnp.ones(n, jnp.float32), jnp.ones(3, jnp.float32),
                         jnp.ones((), jnp.float32), config.channels)
    items, meta, _ = checkpoint.restore(directory, {"model": model, "state": state, "norm": norm}, step=step,
                                        expect=config.metadata())
    return items["model"], items["state"], items["norm"], meta


PRETRAINED = Path(__file__).resolve().parent / "pretrained"  # package data: shipped in the wheel too


def load_pretrained(name: str = "tcn_pinn", *, directory=None):
    """The estimator shipped with the project: ``(model, state, norm, metadata)`` (as :func:`load_estimator`).

    ``name``: a folder of ``jaxskill/pinn/pretrained/``, installed with the package (``"tcn_pinn"``: TCN-PINN,
    lambda = 0.4, trained on the true parameters of static + dynamic windows of the synthetic population; its metadata
    records the
    training set and its held-out-subject metrics; ``"tcn_pinn_row"``: the same with the row form of eq. 8,
    ``TrainConfig(physics="row")``, which transfers better to new subjects); ``directory``: load from there
    instead.

        model, state, norm, meta = jaxskill.pinn.load_pretrained()
        mdk = jaxskill.pinn.predict(model, state, norm, windows)   # (N, 3) [M, D, K] for (N, 49, 37) windows
    """
    path = Path(directory) if directory is not None else PRETRAINED / name
    if not path.is_dir():
        known = sorted(p.name for p in PRETRAINED.iterdir() if p.is_dir()) if PRETRAINED.is_dir() else []
        raise FileNotFoundError(f"no pretrained estimator at {path} (shipped: {known or 'none'}).")
    return load_estimator(path)


__all__ = ["TrainConfig", "Normalization", "normalization", "Batch", "batch_of", "objective", "make_train_step",
           "predict", "evaluate", "fit", "TrainResult", "save_estimator", "load_estimator", "load_pretrained",
           "config_from_metadata"]
