"""Synthetic demonstrations of the source documents' tasks, from the synthetic human.

:func:`pushing_demonstrations` is the multimodal HSMM paper's push-push task: the hand approaches a spring-loaded
button,
pushes it to depth, backs off, moves on to a free bottle and pushes it along the table, then retreats.
Per demonstration the segment durations vary; the stiffness comes from the subject's sEMG (activation
rises ahead of each push, the sEMG is synthesized, processed by Zhang et al.'s pipeline and mapped with the
subject's K = T_K S + K0), so it is low near the targets and high while pushing, as is the force.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..paths import minimum_jerk
from . import human, protocols

__all__ = ["Demonstrations", "pushing_demonstrations"]


class Demonstrations(eqx.Module):
    """A padded batch of demonstrations: ``position``, ``velocity`` ``(M, T, d)`` (m, m/s), ``stiffness``
    ``(M, T, k)`` (N/m), ``force`` ``(M, T, f)`` (N), ``mask`` ``(M, T)`` True on real samples, ``dt`` in s
    (static), ``boundaries`` ``(M, S + 1)`` segment boundaries in samples (the ground truth of the phases), and
    ``true_stiffness`` ``(M, T, k)``: the demonstrator's stiffness from the activation itself, without the
    sEMG estimation noise that ``stiffness`` carries."""

    position: Float[Array, "M T d"]
    velocity: Float[Array, "M T d"]
    stiffness: Float[Array, "M T k"]
    force: Float[Array, "M T f"]
    mask: Bool[Array, "M T"]
    boundaries: Array
    true_stiffness: Float[Array, "M T k"]
    dt: float = eqx.field(static=True)


_PUSH_SEGMENTS = (
    ((0.20, 0.00), 1.2, 0.05, "free"),    # reach the button
    ((0.225, 0.00), 0.8, 0.35, "button"),  # push it 25 mm against its spring
    ((0.15, 0.08), 0.7, 0.05, "free"),    # back off towards the bottle's line
    ((0.35, 0.15), 1.2, 0.05, "free"),    # move to the bottle
    ((0.41, 0.15), 1.0, 0.30, "bottle"),  # push the bottle 60 mm along the table
    ((0.30, 0.25), 0.8, 0.05, "free"),    # retreat
)
_BUTTON = dict(contact=0.20, stiffness=400.0, preload=3.0)
_BOTTLE = dict(contact=0.35, friction=2.5, mass=0.6)


def pushing_demonstrations(key, n_demos: int = 15, *, dt: float = 0.01, emg_fs: float = 1000.0,
                           jitter: float = 0.15, arm: human.HumanArm | None = None) -> Demonstrations:
    """The multimodal HSMM paper's push-push demonstrations in the table plane, padded to one length.

    ``position`` and ``velocity`` are ``(M, T, 2)`` (x along the push, y sideways); ``stiffness`` and
    ``force`` are ``(M, T, 1)`` along the push.

    Args:
        key: PRNG key.
        n_demos: number of demonstrations (15 in the multimodal HSMM paper).
        dt: sample period of the demonstrations, s.
        emg_fs: sEMG synthesis rate, Hz.
        jitter: relative spread of each segment's duration.
        arm: demonstrator (default: the built-in subject); its X-axis sEMG-to-stiffness map is used.
    """
    arm = human.default_subject() if arm is None else arm
    nominal = np.array([s[1] for s in _PUSH_SEGMENTS])
    n_max = int(np.ceil(nominal.sum() * (1 + 2 * jitter) / dt)) + 1
    k_ref, draws = _draws(key, int(n_demos), n_max)
    # the posture goes in as an argument: a NumPy constant captured inside the jit would be cached by JAX
    # with the dtype of that first trace and come back from later jnp.asarray calls (float64 after x64 is off)
    t_k, k0, rest_lvl, mvic_lvl = protocols.demonstrator(k_ref, arm, _to_jax(human.POSTURE_ZHANG2025), emg_fs)
    t_k, k0 = np.asarray(t_k)[0], np.asarray(k0)[0]  # the push is along X
    out = [_one_push(k_emg, 1 + jitter * np.asarray(scale), np.asarray(noise_f), np.asarray(noise_x), arm, dt,
                     emg_fs, n_max, t_k, k0, rest_lvl, mvic_lvl) for k_emg, scale, noise_f, noise_x in draws]
    stack = lambda i: _to_jax(np.stack([o[i] for o in out]))  # noqa: E731
    return Demonstrations(stack(0), stack(1), stack(2), stack(3), stack(4), stack(5), stack(6), float(dt))


def _to_jax(a) -> jax.Array:
    """A host array on the device in its canonical dtype, without a compilation (``jnp.asarray`` of a
    NumPy array without a dtype compiles a conversion per shape)."""
    dtype = jax.dtypes.canonicalize_dtype(np.asarray(a).dtype)
    return jnp.asarray(np.asarray(a, dtype), dtype)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _draws(key, n_demos: int, n_max: int):
    """Every random draw of :func:`pushing_demonstrations` in one program (op by op they compiled ~20
    small ones): the demonstrator's key and, per demonstration, a tuple of its sEMG key, the
    segment-duration factors in ``[-1, 1)`` ``(S,)``, the force noise ``(n_max,)`` and the camera noise
    ``(n_max, 2)`` (unit normals). A Python loop, not vmap: the very draws of one call per demonstration,
    returned as separate arrays so the host needs no indexing program."""
    k_ref, k_demos = jax.random.split(key)
    out = []
    for k in jax.random.split(k_demos, n_demos):
        k_dur, k_emg, k_force, k_pos = jax.random.split(k, 4)
        out.append((k_emg, jax.random.uniform(k_dur, (len(_PUSH_SEGMENTS),), minval=-1, maxval=1),
                    jax.random.normal(k_force, (n_max,)), jax.random.normal(k_pos, (n_max, 2))))
    return k_ref, tuple(out)


_min_jerk = jax.jit(minimum_jerk)  # one program per padded length (op by op it compiled 7)


def _one_push(k_emg, scale, noise_f, noise_x, arm, dt, emg_fs, n_max, t_k, k0, rest_lvl, mvic_lvl):
    """One demonstration on the host (NumPy), from its draws (:func:`_draws`): ``scale`` ``(S,)`` the
    duration factors, ``noise_f`` ``(n_max,)`` and ``noise_x`` ``(n_max, 2)`` unit normals; ``t_k``, ``k0``
    the X map. Returns the padded fields of :class:`Demonstrations` as NumPy arrays."""
    nominal = np.array([s[1] for s in _PUSH_SEGMENTS])
    durations = nominal * scale
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    n = int(round(edges[-1] / dt)) + 1
    t = np.arange(n) * dt
    seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(durations) - 1)
    ends = np.array([s[0] for s in _PUSH_SEGMENTS])
    starts = np.concatenate([np.zeros((1, 2)), ends[:-1]])
    u = (t - edges[seg]) / durations[seg]
    # every JAX call below sees the padded length n_max, not this demonstration's n: one compilation for all
    # of them (per-length compilations took most of the function's time: 50 s against 9.5 s for 15 demos)
    on_padded = lambda a: np.concatenate([a, np.zeros((n_max - n,) + a.shape[1:])])  # noqa: E731
    pos2 = starts[seg] + (ends[seg] - starts[seg]) * np.asarray(_min_jerk(_to_jax(on_padded(u))))[:n, None]
    vel2 = np.gradient(pos2, dt, axis=0)
    pos, vel = pos2[:, 0], vel2[:, 0]
    acc = np.gradient(vel, dt)
    kinds = np.array([s[3] for s in _PUSH_SEGMENTS])[seg]
    force = np.zeros(n)
    # the button's spring pushes back while it is pressed and follows the hand out until it is released
    button = ((kinds == "button") | ((seg == 2) & (pos >= _BUTTON["contact"]))) & (pos >= _BUTTON["contact"])
    force[button] = _BUTTON["preload"] + _BUTTON["stiffness"] * (pos[button] - _BUTTON["contact"])
    bottle = kinds == "bottle"
    force[bottle] = _BOTTLE["friction"] * np.tanh(vel[bottle] / 0.01) + _BOTTLE["mass"] * acc[bottle]
    # activation leads each push by ~0.2 s and relaxes after it (smooth steps)
    act_target = np.array([s[2] for s in _PUSH_SEGMENTS])[seg]
    # sEMG on a grid of the padded length, so every demonstration reuses one compiled computation
    n_e = int(round((n_max - 1) * dt * emg_fs)) + 1
    t_e = np.arange(n_e) / emg_fs
    act = np.interp(t_e + 0.2, t, act_target)
    s_level, act_smooth = human.emg_stiffness_level(k_emg, arm, _to_jax(act), emg_fs, rest_lvl, mvic_lvl)
    # in NumPy, in the dtype of the map (as the same two ops in JAX)
    stiff = np.interp(t, t_e, t_k * np.asarray(s_level) + k0)
    stiff_true = np.interp(t, t_e, t_k * np.asarray(act_smooth) + k0)
    # the force sensor and the camera are noisy
    force = force + 0.1 * noise_f[:n]
    pos2 = pos2 + 5e-4 * noise_x[:n]
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n_max - n, axis=0)])  # noqa: E731
    mask = np.arange(n_max) < n
    bounds = np.round(edges / dt).astype(np.int32)
    return pad(pos2), pad(vel2), pad(stiff[:, None]), pad(force[:, None]), mask, bounds, pad(stiff_true[:, None])
