"""Published identification protocols run end to end on synthetic subjects.

:func:`zhang2025_protocol` is Zhang et al. 2025 section 3.1 / 4.1: at each muscle-activation level (10, 30,
50 %) the subject holds the UR5 handle through ``n_trials`` trials of 30 s of random sin^2 position
perturbations; the first 5 s are discarded; each trial gives per-axis B, K (and M) by least squares over
the first 200 ms of every cycle and a mean preprocessed sEMG level ``S`` (the six-step pipeline,
normalized between the subject's rest and MVIC levels); the sEMG-to-stiffness map
``K = T_K S + K0`` is fitted over all trials (eq. 8, Tables 1-2).

Everything is a pure function of the key and the subject, so it vmaps over a population.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import identify, signals
from . import human, perturb, trials

__all__ = ["ProtocolResult", "zhang2025_protocol", "reference_emg", "true_emg_stiffness_map", "demonstrator"]


class ProtocolResult(eqx.Module):
    """Per-trial estimates ``(levels, trials, 3)`` of M, B, K with their accepted-window counts, the
    sEMG level ``S`` ``(levels, trials)``, the fitted :class:`~jaxskill.identify.EmgStiffnessMap`, and the
    ground truth: diagonal ``true_M``, ``true_B``, ``true_K`` ``(levels, 3)`` and the true map
    ``true_T_K``, ``true_K0`` ``(3,)``."""

    M: Float[Array, "levels trials 3"]
    B: Float[Array, "levels trials 3"]
    K: Float[Array, "levels trials 3"]
    count: Array
    S: Float[Array, "levels trials"]
    emg_map: identify.EmgStiffnessMap
    true_M: Float[Array, "levels 3"]
    true_B: Float[Array, "levels 3"]
    true_K: Float[Array, "levels 3"]
    true_T_K: Float[Array, " 3"]
    true_K0: Float[Array, " 3"]


def reference_emg(key, arm: human.HumanArm, fs: float, duration: float = 30.0):
    """Raw sEMG of a rest recording (activation 0) and an MVIC recording (activation 1), ``(T, C)`` each.

    30 s each: the mean envelope of band-limited sEMG over 5 s still varies by ~4 %, which would pass
    straight into T_K (and, amplified, into K0).
    """
    n = int(round(duration * fs))
    k_rest, k_mvic = jax.random.split(key)
    dtype = arm.emg_mvic.dtype
    rest = human.synthesize_emg(k_rest, arm, jnp.zeros(n, dtype), fs)
    mvic = human.synthesize_emg(k_mvic, arm, jnp.ones(n, dtype), fs)
    return rest, mvic


@eqx.filter_jit
def demonstrator(key, arm: human.HumanArm, q, emg_fs: float):
    """What a synthetic demonstration needs of its demonstrator, compiled as one (op by op it made ~300 small
    compilations): the true per-axis sEMG-to-stiffness map ``(T_K, K0)`` ``(3,)`` at posture ``q`` ``(5,)``, and
    the rest and MVIC envelope levels ``(C,)`` of 10 s of its sEMG at ``emg_fs`` Hz."""
    t_k = jnp.diag(jax.jacfwd(lambda c: human.endpoint_impedance(arm, q, c).K)(0.0))
    k0 = jnp.diag(human.endpoint_impedance(arm, q, 0.0).K)
    rest, mvic = reference_emg(key, arm, emg_fs, duration=10.0)
    return t_k, k0, signals.emg_envelope_levels(rest, emg_fs), signals.emg_envelope_levels(mvic, emg_fs)


def true_emg_stiffness_map(arm: human.HumanArm, q):
    """Ground-truth ``(T_K, K0)`` ``(3,)``: slope and intercept of the diagonal endpoint K in the
    co-contraction level (the model is linear in it, so this is exact)."""
    k_of = lambda c: jnp.diag(human.endpoint_impedance(arm, q, c).K)  # noqa: E731
    zero = jnp.asarray(0.0, arm.k_gain.dtype)
    return jax.jacfwd(k_of)(zero), k_of(zero)


def zhang2025_protocol(key, arm: human.HumanArm, *, q=None, levels=(0.1, 0.3, 0.5), n_trials: int = 3,
                       duration: float = 30.0, discard: float = 5.0, fs: float = 1000.0,
                       model: str = "mbk", window_options: dict | None = None) -> ProtocolResult:
    """Run Zhang et al.'s identification protocol on one subject.

    Args:
        key: PRNG key.
        arm: one subject.
        q: posture ``(5,)`` (default :data:`jaxskill.synth.human.POSTURE_ZHANG2025`).
        levels: held activation levels (fractions of MVIC).
        n_trials: trials per level.
        duration: trial length, s.
        discard: initial seconds discarded.
        fs: sample rate, Hz.
        model: ``"mbk"`` (Zhang et al. 2025 eq. 6, default) or ``"bk"`` (eq. 7, the paper's final choice; biased
            when the hand's inertial force is not negligible, see experiments/identification.py).
        window_options: overrides of :data:`jaxskill.identify.PROTOCOLS` ``["sin2"]``.
    """
    q = jnp.asarray(human.POSTURE_ZHANG2025 if q is None else q, arm.k_gain.dtype)
    levels = jnp.asarray(levels, arm.k_gain.dtype)
    window_options = window_options or {}
    k_ref, k_trials = jax.random.split(key)
    rest, mvic = reference_emg(k_ref, arm, fs)
    lo = signals.emg_envelope_levels(rest, fs)
    hi = signals.emg_envelope_levels(mvic, fs)
    start = int(round(discard * fs))

    def trial(k, level):
        k_s, k_t = jax.random.split(k)
        schedule = perturb.sin2_schedule(k_s, duration, fs)
        rec = trials.simulate_perturbation_trial(k_t, arm, q, level, schedule)
        fit = identify.identify(rec, model=model, discard=discard, **window_options)
        s = signals.emg_envelope(rec.emg, fs, pipeline="zhang2025", rest=lo, mvic=hi)
        return fit.M, fit.B, fit.K, fit.count, jnp.mean(s[start:])

    keys = jax.random.split(k_trials, levels.shape[0] * n_trials).reshape(levels.shape[0], n_trials, -1)
    M, B, K, count, S = jax.vmap(lambda ks, lv: jax.vmap(lambda k: trial(k, lv))(ks))(keys, levels)
    ok = jnp.all(jnp.isfinite(K), axis=-1)
    emg_map = identify.fit_emg_stiffness(S.reshape(-1), jnp.where(ok[..., None], K, 0.0).reshape(-1, 3),
                                         mask=ok.reshape(-1))
    truth = jax.vmap(lambda c: human.endpoint_impedance(arm, q, c))(levels)
    diag = lambda m: jnp.diagonal(m, axis1=-2, axis2=-1)  # noqa: E731
    t_k, k0 = true_emg_stiffness_map(arm, q)
    return ProtocolResult(M, B, K, count, S, emg_map, diag(truth.M), diag(truth.B), diag(truth.K), t_k, k0)
