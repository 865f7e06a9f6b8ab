"""Training windows for the impedance estimators from the synthetic population, by Srivastava's protocol.

Per subject (section II-A.2, Appendix A): six static poses, each held at low co-contraction (10 trials)
and high co-contraction (5 trials), plus 5 dynamic trials at low co-contraction in which the hand moves
back and forth along x while the pulses push perpendicular to the motion (y, z). Every trial lasts 90 s:
2 s of baseline, 18 force pulses of 8 N for 80 ms at least 4 s apart, in balanced random directions.

Each pulse gives one window: the 49 samples at 200 Hz from the 15 ms guard after the onset (245 ms).
Its 37 input channels, in this order (:data:`CHANNEL_GROUPS`):

* ``emg`` (7): sEMG envelopes (20-450 Hz band-pass, rectification, 50 ms RMS, / MVIC; Srivastava 2025 II-A.3);
* ``joints`` (15): cos and sin of the 5 joint angles, then the 5 joint velocities (cubic Savitzky-Golay
  derivative of motion-capture angles with 2 mrad noise);
* ``axis`` (3): the signed perturbation direction, constant over the window;
* ``motion`` (12): end-effector position, velocity, acceleration and force (x, y, z), baseline-corrected
  as in the OLS identification.

The TCN-MLP uses the first 25 (``emg``, ``joints``, ``axis``); the TCN-PINN all 37. Two targets per window:
``target_ols``, the windowed OLS estimate of eq. 4 (what the thesis trained on), and ``target_true``, the
subject's directional impedance along the pulse axis at the posture and co-contraction of the onset
(:func:`jaxskill.human.directional_impedance`). (On a clean trial the 1-D OLS fit measures an apparent
impedance between it and the diagonal of the 3-D endpoint impedance.) Windows are
QC-gated as in Srivastava 2025 (positive OLS parameters, peak force >= 0.8 N, peak displacement >= 2 mm);
failing windows are kept and flagged in ``qc`` so nothing is dropped silently.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float, Int

from .. import human, identify, perturb, protocols, signals
from ..io import atomic_write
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


@dataclasses.dataclass(frozen=True)
class Protocol:
    """Srivastava's data-collection protocol (defaults) and the synthetic ranges it needs.

    ``low`` / ``high``: co-contraction ranges drawn per trial (the thesis splits at C = 0.1, eq. 3).
    ``path_amplitude`` (m) / ``path_period`` (s): the back-and-forth motion of the dynamic trials, from
    pose ``dynamic_pose``.
    """

    poses: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    reps_low: int = 10
    reps_high: int = 5
    reps_dynamic: int = 5
    pulses: int = 18
    duration: float = 90.0
    fs: float = 1000.0
    low: tuple[float, float] = (0.02, 0.09)
    high: tuple[float, float] = (0.15, 0.45)
    dynamic_pose: int = 0
    path_amplitude: float = 0.15
    path_period: float = 4.0
    mocap_noise: float = 2e-3  # rad

    def __post_init__(self):
        for name in ("reps_low", "reps_high", "reps_dynamic"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}.")
        if self.pulses < 1:
            raise ValueError(f"pulses must be >= 1, got {self.pulses}.")
        needed = 2.0 + 4.0 * self.pulses
        if self.duration < needed:
            raise ValueError(f"duration ({self.duration} s) is too short for {self.pulses} pulses 4 s apart "
                             f"after a 2 s baseline; need at least {needed} s.")
        n_poses = len(human.POSES_SRIVASTAVA2025)
        if not self.poses or any(p < 0 or p >= n_poses for p in self.poses + (self.dynamic_pose,)):
            raise ValueError(f"poses must index the {n_poses} static poses, got {self.poses} / {self.dynamic_pose}.")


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


def concatenate(sets) -> WindowSet:
    """One :class:`WindowSet` from several."""
    return jax.tree.map(lambda *a: np.concatenate(a), *sets)


# --------------------------------------------------------------------------- per-trial processing


def _mvic_levels(key, arm: human.HumanArm, fs: float, duration: float = 10.0):
    """Each channel's MVIC reference: the mean Srivastava 2025 envelope over an MVIC contraction ``(C,)``."""
    _, mvic = protocols.reference_emg(key, arm, fs, duration)
    env = signals.emg_envelope(mvic, fs)
    trim = int(0.5 * fs)  # filter edges
    return jnp.mean(env[trim:-trim], axis=0)


def _dynamic_path(amplitude, proto: Protocol):
    """The dynamic trials' hand path ``(T, 3)``: back and forth along x, ``amplitude`` m peak to peak."""
    n = int(round(proto.duration * proto.fs))
    t = jnp.arange(n, dtype=jnp.asarray(amplitude).dtype) / proto.fs
    along = 0.5 * amplitude * (1.0 - jnp.cos(2 * jnp.pi * t / proto.path_period))
    return jnp.stack([along, jnp.zeros_like(t), jnp.zeros_like(t)], axis=1)


def _simulate_trial(key, arm: human.HumanArm, q, level, proto: Protocol, path=None, along_path=None):
    """One trial of the protocol (dynamic when ``path`` is given): a :class:`jaxskill.io.Recording`."""
    k_sched, k_sim = jax.random.split(key)
    # 2 s baseline, pulses >= 4 s apart with a random extra wait, >= 4 s of settling after the last one
    jitter = max(0.0, (proto.duration - 6.0 - 4.0 * proto.pulses) / proto.pulses)
    schedule = perturb.force_pulse_schedule(k_sched, proto.duration, proto.fs, lead_in=2.0, min_gap=4.0,
                                            jitter=jitter, max_pulses=proto.pulses,
                                            axes=(0, 1, 2) if path is None else (1, 2))
    return human.simulate_perturbation_trial(k_sim, arm, q, level, schedule, path=path, along_path=along_path)


def _trial_windows(key, rec, arm: human.HumanArm, mvic, proto: Protocol):
    """Cut one trial's pulses into windows; returns a dict of ``(pulses, ...)`` arrays."""
    k_mocap = key
    fs, n = proto.fs, rec.time.shape[0]

    # Kinematics and force exactly as the OLS identification sees them (200 Hz, 18 Hz low-pass, S-G).
    win = identify.perturbation_windows(rec, protocol="pulses", window=WINDOW / RATE, project=False)
    direction = jax.nn.one_hot(win.axis, 3, dtype=win.force.dtype) * win.sign[:, None]
    proj = lambda w: jnp.einsum("nld,nd->nl", w, direction)  # noqa: E731
    f, a, v, e = proj(win.force), proj(win.acc), proj(win.vel), proj(win.disp)
    fit = identify.fit_impedance(f, a, v, e, model="mbk")
    qc = win.valid & identify.qc_gates(fit, f, e, model="mbk")

    # sEMG envelopes and joint kinematics at 200 Hz, cut on the same samples.
    env = signals.resample(signals.emg_envelope(rec.emg, rec.emg_rate, mvic=mvic), rec.emg_rate, RATE)
    angles = rec.joint_angles + proto.mocap_noise * jax.random.normal(k_mocap, rec.joint_angles.shape,
                                                                      rec.joint_angles.dtype)
    angles = signals.resample(angles, fs, RATE)
    joint_vel = signals.savgol(angles, 9, 3, 1, 1.0 / RATE)
    onset = jnp.round((rec.event_time - rec.time[0]) * RATE).astype(jnp.int32)
    start = int(round(identify.PROTOCOLS["pulses"]["guard"] * RATE))
    cut = lambda x: identify.extract_windows(x, onset, start, WINDOW)[0]  # noqa: E731
    ang = cut(angles)
    axis_ch = jnp.broadcast_to(direction[:, None, :], (direction.shape[0], WINDOW, 3))
    x = jnp.concatenate([cut(env), jnp.cos(ang), jnp.sin(ang), cut(joint_vel), axis_ch,
                         win.disp, win.vel, win.acc, win.force], axis=-1)

    # Ground truth at the onset: the directional impedance at that posture and co-contraction.
    on_1k = jnp.clip(jnp.round(rec.event_time * fs).astype(jnp.int32), 0, n - 1)

    def truth(q_on, c_on, ax):
        m, b, k = human.directional_impedance(human.endpoint_impedance(arm, q_on, c_on))
        return jnp.stack([m[ax], b[ax], k[ax]])

    target_true = jax.vmap(truth)(rec.joint_angles[on_1k], rec.activation[on_1k], win.axis)
    target_ols = jnp.stack([fit.M, fit.B, fit.K], axis=-1)
    return dict(x=x, target_true=target_true, target_ols=target_ols, acc=a, vel=v, disp=e, force=f,
                axis=win.axis, qc=qc, cocontraction=rec.activation[on_1k])


def _subject_windows(key, arm: human.HumanArm, proto: Protocol, trial_fn, subject: int) -> WindowSet:
    k_mvic, k_static, k_dyn = jax.random.split(key, 3)
    mvic = _mvic_levels(k_mvic, arm, proto.fs)
    poses = jnp.asarray(human.POSES_SRIVASTAVA2025, arm.k_gain.dtype)
    parts, trial = [], 0
    n_rep = proto.reps_low + proto.reps_high
    for i, p in enumerate(proto.poses):
        if n_rep == 0:
            break
        k_lv, k_tr = jax.random.split(jax.random.fold_in(k_static, i))
        u = jax.random.uniform(k_lv, (n_rep,), poses.dtype)
        lo, hi = np.asarray(proto.low), np.asarray(proto.high)
        high = np.arange(n_rep) >= proto.reps_low
        levels = jnp.where(high, hi[0] + u * (hi[1] - hi[0]), lo[0] + u * (lo[1] - lo[0]))
        out = trial_fn(False)(jax.random.split(k_tr, n_rep), arm, poses[p], levels, jnp.zeros_like(levels), mvic)
        parts.append(_to_set(out, subject, trial + np.arange(n_rep), p, high, False))
        trial += n_rep
    if proto.reps_dynamic:
        n_dyn = proto.reps_dynamic
        k_lv, k_amp, k_tr = jax.random.split(k_dyn, 3)
        levels = proto.low[0] + jax.random.uniform(k_lv, (n_dyn,), poses.dtype) * (proto.low[1] - proto.low[0])
        # each repetition's stroke differs a little (+-10 %), as a person's would
        amps = proto.path_amplitude * jax.random.uniform(k_amp, (n_dyn,), poses.dtype, 0.9, 1.1)
        out = trial_fn(True)(jax.random.split(k_tr, n_dyn), arm, poses[proto.dynamic_pose], levels, amps, mvic)
        parts.append(_to_set(out, subject, trial + np.arange(n_dyn), -1, np.zeros(n_dyn, bool), True))
    return concatenate(parts)


def _to_set(out: dict, subject: int, trials, pose: int, high, dynamic: bool) -> WindowSet:
    out = {k: np.asarray(v) for k, v in out.items()}
    n_trials, n_pulses = out["qc"].shape
    flat = {k: v.reshape((n_trials * n_pulses,) + v.shape[2:]) for k, v in out.items()}
    per_window = lambda v: np.repeat(np.asarray(v), n_pulses)  # noqa: E731
    return WindowSet(
        x=flat["x"].astype(np.float32), target_true=flat["target_true"], target_ols=flat["target_ols"],
        acc=flat["acc"], vel=flat["vel"], disp=flat["disp"], force=flat["force"],
        subject=np.full(n_trials * n_pulses, subject, np.int32), trial=per_window(trials).astype(np.int32),
        pose=np.full(n_trials * n_pulses, pose, np.int32), axis=flat["axis"].astype(np.int32),
        high=per_window(high).astype(bool), dynamic=np.full(n_trials * n_pulses, dynamic),
        qc=flat["qc"].astype(bool), cocontraction=flat["cocontraction"])


def make_dataset(key, subjects: human.HumanArm, protocol: Protocol = Protocol(), *, first_subject: int = 0,
                 progress: bool = True) -> WindowSet:
    """Windows of every subject by Srivastava's protocol (see the module docstring).

    Args:
        key: PRNG key.
        subjects: a batch of subjects (:func:`jaxskill.human.sample_population` with ``n_channels=7``).
        protocol: poses, repetitions, pulses per trial and trial length.
        first_subject: id given to the first subject (``subject`` field), so sets can be combined.
        progress: show a progress bar over subjects.

    Returns:
        A :class:`WindowSet` of ``n_subjects x trials x pulses`` windows (all kept; ``qc`` flags the
        ones Srivastava 2025 would discard).
    """
    if subjects.k_gain.ndim != 2:
        raise ValueError(f"subjects must be a batch (k_gain shape (n, 5)), got k_gain shape {subjects.k_gain.shape}.")
    if subjects.n_channels != N_EMG:
        raise ValueError(f"subjects must have {N_EMG} sEMG channels (Srivastava 2025), got {subjects.n_channels}; "
                         f"use human.sample_population(key, n, n_channels={N_EMG}).")
    n_subjects = subjects.k_gain.shape[0]
    cache = {}

    def trial_fn(dynamic: bool):
        # Static trials: simulation and windowing vmapped over the trials. Dynamic trials run one at a time,
        # with the path's posture and impedance, the simulation and the windowing each compiled on its own
        # and awaited before the next starts: compiled together, or vmapped, XLA:CPU (jaxlib 0.10.2) was
        # seen to hang on them (all threads idle, never returning).
        if dynamic not in cache:
            cut = jax.jit(lambda k, rec, arm, mvic: _trial_windows(k, rec, arm, mvic, protocol))
            if not dynamic:
                sim = jax.jit(jax.vmap(lambda k, arm, q, lv: _simulate_trial(k, arm, q, lv, protocol),
                                       in_axes=(0, None, None, 0)))
                cut = jax.jit(jax.vmap(cut, in_axes=(0, 0, None, None)))

                def run(keys, arm, q, levels, amps, mvic):
                    k_sim, k_cut = jax.vmap(jax.random.split, out_axes=1)(keys)
                    return cut(k_cut, sim(k_sim, arm, q, levels), arm, mvic)
            else:
                along_fn = jax.jit(lambda arm, q, lv, amp: human.path_impedance(
                    arm, q, _dynamic_path(amp, protocol), lv, protocol.fs))
                sim = jax.jit(lambda k, arm, q, lv, amp, along: _simulate_trial(
                    k, arm, q, lv, protocol, _dynamic_path(amp, protocol), along))

                def run(keys, arm, q, levels, amps, mvic):
                    k_sim, k_cut = jax.vmap(jax.random.split, out_axes=1)(keys)
                    outs = []
                    for i in range(len(keys)):
                        along = jax.block_until_ready(along_fn(arm, q, levels[i], amps[i]))
                        rec = jax.block_until_ready(sim(k_sim[i], arm, q, levels[i], amps[i], along))
                        outs.append(jax.block_until_ready(cut(k_cut[i], rec, arm, mvic)))
                    return jax.tree.map(lambda *x: jnp.stack(x), *outs)

            cache[dynamic] = run
        return cache[dynamic]

    from tqdm.auto import tqdm

    sets = []
    for s in tqdm(range(n_subjects), desc="windows", unit="subject", disable=not progress):
        arm = jax.tree.map(lambda a, s=s: a[s], subjects)
        sid = first_subject + s  # keyed by the id, so a population made in slices equals one made at once
        sets.append(_subject_windows(jax.random.fold_in(key, sid), arm, protocol, trial_fn, sid))
    return concatenate(sets)


# --------------------------------------------------------------------------- on disk


def save(ws: WindowSet, path: str | os.PathLike) -> Path:
    """Write a window set to ``path`` (.npz), atomically."""
    arrays = {f.name: np.asarray(getattr(ws, f.name)) for f in dataclasses.fields(ws)}
    return atomic_write(path, lambda tmp: np.savez_compressed(open(tmp, "wb"), **arrays))


def load(path: str | os.PathLike) -> WindowSet:
    """Read a window set written by :func:`save`; a missing file or field is a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no window set at {path}.")
    with np.load(path) as data:
        names = [f.name for f in dataclasses.fields(WindowSet)]
        missing = [n for n in names if n not in data.files]
        if missing:
            raise ValueError(f"{path} is not a window set: missing fields {missing}.")
        ws = WindowSet(**{n: data[n] for n in names})
    if ws.x.ndim != 3 or ws.x.shape[1:] != (WINDOW, CHANNELS_PINN):
        raise ValueError(f"{path}: x must have shape (N, {WINDOW}, {CHANNELS_PINN}), got {ws.x.shape}.")
    return ws


__all__ = ["Protocol", "WindowSet", "make_dataset", "concatenate", "pulse_frame", "channel_indices", "CHANNEL_GROUPS",
           "MLP_GROUPS", "PINN_GROUPS", "RATE", "save", "load"]
