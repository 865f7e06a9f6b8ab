"""Window sets for the impedance estimators of Srivastava 2025 ("Physics-Informed Multimodal Framework for
Estimating Human Arm Endpoint Impedance During Physical Human-Robot Interaction", MSc thesis, TU Delft).

Each force pulse of a recording gives one window (:func:`pulse_windows`): the 49 samples at 200 Hz from the
15 ms guard after the onset (245 ms). Its 37 input channels, in this order (:data:`CHANNEL_GROUPS`):

* ``emg`` (7): sEMG envelopes (20-450 Hz band-pass, rectification, 50 ms RMS, / MVIC; Srivastava 2025 II-A.3);
* ``joints`` (15): cos and sin of the 5 joint angles, then the 5 joint velocities (cubic Savitzky-Golay
  derivative of the motion-capture angles);
* ``axis`` (3): the signed perturbation direction, constant over the window;
* ``motion`` (12): end-effector position, velocity, acceleration and force (x, y, z), baseline-corrected
  as in the OLS identification.

The TCN-MLP uses the first 25 (``emg``, ``joints``, ``axis``); the TCN-PINN all 37. A window's training
target is ``target_ols``, the windowed OLS estimate of eq. 4 (what the thesis trained on), or, where the
ground truth is known (synthetic subjects, :mod:`jaxskill.synth.pinn_windows`), ``target_true``. Windows are
QC-gated as in Srivastava 2025 (positive OLS parameters, peak force >= 0.8 N, peak displacement >= 2 mm);
failing windows are kept and flagged in ``qc`` so nothing is dropped silently.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import zipfile
import zlib
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float, Int

from .. import identify, signals
from ..io import Recording, atomic_write
from .models import CHANNELS_MLP, CHANNELS_PINN, WINDOW

RATE = 200.0  # Hz, the network's sample rate (the iiwa's FRI rate)
CHANNEL_GROUPS = {"emg": (0, 7), "joints": (7, 22), "axis": (22, 25), "motion": (25, 37)}
N_EMG = 7


def channel_indices(groups) -> tuple[int, ...]:
    """Channel indices of the named groups (any of :data:`CHANNEL_GROUPS`), in the canonical order."""
    groups = (groups,) if isinstance(groups, str) else tuple(groups)
    for g in groups:
        if g not in CHANNEL_GROUPS:
            raise ValueError(f"unknown channel group {g!r}; expected some of {sorted(CHANNEL_GROUPS)}.")
    return tuple(i for name, (a, b) in CHANNEL_GROUPS.items() if name in groups for i in range(a, b))


MLP_GROUPS = ("emg", "joints", "axis")
PINN_GROUPS = ("emg", "joints", "axis", "motion")
assert len(channel_indices(MLP_GROUPS)) == CHANNELS_MLP and len(channel_indices(PINN_GROUPS)) == CHANNELS_PINN


class WindowSet(eqx.Module):
    """A set of ``N`` windows (numpy arrays; see the module docstring for the channel layout).

    ``x`` ``(N, 49, 37)``; ``target_true``, ``target_ols`` ``(N, 3)`` as ``[M, D, K]`` (kg, N·s/m, N/m);
    ``acc``, ``vel``, ``disp``, ``force`` ``(N, 49)`` along the signed pulse axis (m/s^2, m/s, m, N), for
    the physics loss; ``subject``, ``trial``, ``pose`` (-1 for dynamic trials), ``axis`` ``(N,)`` ints;
    ``high`` (high co-contraction), ``dynamic``, ``qc`` (passes the QC gates) ``(N,)`` bools;
    ``cocontraction`` ``(N,)`` the level at the onset.
    """

    x: Float[np.ndarray, "N 49 37"]
    target_true: Float[np.ndarray, "N 3"]
    target_ols: Float[np.ndarray, "N 3"]
    acc: Float[np.ndarray, "N 49"]
    vel: Float[np.ndarray, "N 49"]
    disp: Float[np.ndarray, "N 49"]
    force: Float[np.ndarray, "N 49"]
    subject: Int[np.ndarray, " N"]
    trial: Int[np.ndarray, " N"]
    pose: Int[np.ndarray, " N"]
    axis: Int[np.ndarray, " N"]
    high: Bool[np.ndarray, " N"]
    dynamic: Bool[np.ndarray, " N"]
    qc: Bool[np.ndarray, " N"]
    cocontraction: Float[np.ndarray, " N"]

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def select(self, mask_or_index) -> WindowSet:
        """The windows where a boolean mask holds (or at integer indices)."""
        idx = np.asarray(mask_or_index)
        return jax.tree.map(lambda a: np.asarray(a)[idx], self)

    def targets(self, kind: str):
        """``target_true`` (``"true"``) or ``target_ols`` (``"ols"``)."""
        if kind not in ("true", "ols"):
            raise ValueError(f"targets must be 'true' or 'ols', got {kind!r}.")
        return self.target_true if kind == "true" else self.target_ols


def pulse_frame(ws: WindowSet):
    """Acceleration, velocity and displacement of every window in its pulse's frame: ``(N, 49, 3)`` each,
    columns the pulse axis, then the two other axes in x, y, z order, all times the pulse's sign, from the
    baseline-corrected ``motion`` channels (column 0 equals ``ws.acc`` / ``ws.vel`` / ``ws.disp``). What the row
    form of eq. 8 needs (:func:`jaxskill.pinn.models.reconstructed_force`)."""
    a, _ = CHANNEL_GROUPS["motion"]
    order = np.array([[0, 1, 2], [1, 0, 2], [2, 0, 1]])[np.asarray(ws.axis)]  # (N, 3) world axis per column
    ax0, ax1 = CHANNEL_GROUPS["axis"]
    sign = np.take_along_axis(np.asarray(ws.x[:, 0, ax0:ax1]), np.asarray(ws.axis)[:, None], 1)  # (N, 1)
    pick = lambda first: np.take_along_axis(ws.x[..., a + first:a + first + 3], order[:, None, :], 2)  # noqa: E731
    return tuple(sign[:, None, :] * pick(first) for first in (6, 3, 0))  # acc, vel, disp


def fingerprint(ws: WindowSet) -> str:
    """sha256 (hex) of every field of ``ws``: names, dtypes, shapes and bytes. A checkpoint records it for its
    training and validation windows, so a run is never resumed on other windows (whose "held-out" test windows
    could then overlap the ones it trained on)."""
    digest = hashlib.sha256()
    for f in dataclasses.fields(ws):
        a = np.ascontiguousarray(np.asarray(getattr(ws, f.name)))
        digest.update(f"{f.name}:{a.dtype.str}:{a.shape};".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def concatenate(sets) -> WindowSet:
    """One :class:`WindowSet` from several."""
    return jax.tree.map(lambda *a: np.concatenate(a), *sets)


def pulse_windows(rec: Recording, mvic) -> dict:
    """Cut a force-pulse recording into the estimators' windows (see the module docstring).

    ``rec``: a recording at 1 kHz or any rate with ``emg``, ``joint_angles`` ``(T, 5)`` rad and the pulse
    events (:class:`jaxskill.io.Recording`); ``mvic``: ``(C,)`` each sEMG channel's MVIC envelope level.
    Returns a dict of per-pulse arrays: ``x`` ``(P, 49, 37)``, ``target_ols`` ``(P, 3)`` as ``[M, D, K]``,
    ``acc``, ``vel``, ``disp``, ``force`` ``(P, 49)`` along the signed pulse axis, ``axis`` ``(P,)``, ``qc``
    ``(P,)`` (valid window and QC gates passed) and ``onset`` ``(P,)``, the onset's sample on ``rec``'s clock.
    """
    # Kinematics and force exactly as the OLS identification sees them (200 Hz, 18 Hz low-pass, S-G).
    win = identify.perturbation_windows(rec, protocol="pulses", window=WINDOW / RATE, project=False)
    direction = jax.nn.one_hot(win.axis, 3, dtype=win.force.dtype) * win.sign[:, None]
    proj = lambda w: jnp.einsum("nld,nd->nl", w, direction)  # noqa: E731
    f, a, v, e = proj(win.force), proj(win.acc), proj(win.vel), proj(win.disp)
    fit = identify.fit_impedance(f, a, v, e, model="mbk")
    qc = win.valid & identify.qc_gates(fit, f, e, model="mbk")

    # sEMG envelopes and joint kinematics at 200 Hz, cut on the same samples.
    env = signals.resample(signals.emg_envelope(rec.emg, rec.emg_rate, mvic=mvic), rec.emg_rate, RATE)
    angles = signals.resample(rec.joint_angles, rec.fs, RATE)
    joint_vel = signals.savgol(angles, 9, 3, 1, 1.0 / RATE)
    assert rec.event_time is not None  # perturbation_windows (above) raises for a recording without events
    onset = jnp.round((rec.event_time - rec.time[0]) * RATE).astype(jnp.int32)
    start = int(round(identify.PROTOCOLS["pulses"]["guard"] * RATE))
    cut = lambda x: identify.extract_windows(x, onset, start, WINDOW)[0]  # noqa: E731
    ang = cut(angles)
    axis_ch = jnp.broadcast_to(direction[:, None, :], (direction.shape[0], WINDOW, 3))
    x = jnp.concatenate([cut(env), jnp.cos(ang), jnp.sin(ang), cut(joint_vel), axis_ch,
                         win.disp, win.vel, win.acc, win.force], axis=-1)
    on_rec = jnp.clip(jnp.round((rec.event_time - rec.time[0]) * rec.fs).astype(jnp.int32), 0, rec.time.shape[0] - 1)
    return dict(x=x, target_ols=jnp.stack([fit.M, fit.B, fit.K], axis=-1), acc=a, vel=v, disp=e, force=f,
                axis=win.axis, qc=qc, onset=on_rec)


# --------------------------------------------------------------------------- on disk


def save(ws: WindowSet, path: str | os.PathLike) -> Path:
    """Write a window set to ``path`` (.npz), atomically."""
    arrays = {f.name: np.asarray(getattr(ws, f.name)) for f in dataclasses.fields(ws)}

    def write(tmp):
        with open(tmp, "wb") as fh:
            # the keys are WindowSet field names; numpy's stub matches **arrays against allow_pickle
            np.savez_compressed(fh, **arrays)  # pyright: ignore[reportArgumentType]

    return atomic_write(path, write)


def load(path: str | os.PathLike) -> WindowSet:
    """Read a window set written by :func:`save`; a missing file or field is a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no window set at {path}.")
    with open(path, "rb") as fh:  # our own handle: numpy leaves it open when a truncated zip fails to parse
        if fh.read(2) != b"PK":  # not a zip: np.load would take it for a pickle and say so
            raise ValueError(f"{path}: not a window set (.npz, a zip archive).")
        fh.seek(0)
        try:
            npz = np.load(fh, allow_pickle=False)
        except Exception as err:  # zip errors, truncated files
            raise ValueError(f"{path}: not a readable window set ({err}).") from err
        with npz as data:
            names = [f.name for f in dataclasses.fields(WindowSet)]
            missing = [n for n in names if n not in data.files]
            if missing:
                raise ValueError(f"{path} is not a window set: missing fields {missing}.")
            try:  # members are decompressed and CRC-checked only when read: a corrupt one fails here
                ws = WindowSet(**{n: data[n] for n in names})
            except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error) as err:
                raise ValueError(f"{path}: a corrupt or truncated window set ({type(err).__name__}: {err}).") from err
    if ws.x.ndim != 3 or ws.x.shape[1:] != (WINDOW, CHANNELS_PINN):
        raise ValueError(f"{path}: x must have shape (N, {WINDOW}, {CHANNELS_PINN}), got {ws.x.shape}.")
    return ws


__all__ = ["WindowSet", "pulse_windows", "concatenate", "fingerprint", "pulse_frame", "channel_indices",
           "CHANNEL_GROUPS", "MLP_GROUPS", "PINN_GROUPS", "RATE", "save", "load"]
