"""The sEMG-to-stiffness map of Zhang et al. 2025 (eq. 8, Table 2): per axis, the line ``K = T_K S + K0`` from the
normalized sEMG level ``S`` to the identified stiffness ``K``, fitted by least squares
(:func:`fit_emg_stiffness`, :func:`~jaxskill.identify.ols.fit_impedance` with ``model="k"`` and an offset) and
evaluated by :class:`EmgStiffnessMap`. The fit checks its inputs on the host and runs one jitted kernel.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import as_float_array, check_finite, is_concrete, to_device
from .ols import fit_impedance

__all__ = ["EmgStiffnessMap", "fit_emg_stiffness"]


class EmgStiffnessMap(eqx.Module):
    """``K = T_K S + K0`` per axis (Zhang et al. 2025 eq. 8): ``T_K``, ``K0`` ``(..., 3)`` in N/m, ``r2`` ``(...,
    3)``."""

    T_K: Float[Array, "... 3"]
    K0: Float[Array, "... 3"]
    r2: Float[Array, "... 3"]

    def __call__(self, S):
        """Stiffness ``(..., 3)`` for normalized sEMG ``S`` ``(...)``."""
        return self.T_K * jnp.asarray(S)[..., None] + self.K0


def fit_emg_stiffness(S, K, mask=None) -> EmgStiffnessMap:
    """Least-squares line ``K_axis = T_K S + K0`` for each of the 3 axes (Zhang et al. 2025 eq. 8, Table 2).

    Args:
        S: ``(..., n)`` preprocessed sEMG level of each observation (e.g. per trial or window).
        K: ``(..., n, 3)`` identified stiffness, N/m.
        mask: optional ``(..., n)`` or ``(..., n, 3)`` boolean of observations to use (NaN where False is
            allowed).
    """
    S = as_float_array("S", S, min_ndim=1)
    K = as_float_array("K", K, min_ndim=2)
    if K.shape[-1] != 3 or K.shape[:-1] != S.shape:
        raise ValueError(f"K must have shape {S.shape + (3,)} to match S {S.shape}, got {K.shape}.")
    if S.shape[-1] < 2:
        raise ValueError(f"S needs at least 2 observations to fit a line, got {S.shape[-1]}.")
    if mask is None:
        keep = np.ones(K.shape, bool)
    else:  # on the host when concrete
        keep = np.asarray(mask, bool) if is_concrete(mask) else jnp.asarray(mask, bool)
    xp = np if isinstance(keep, np.ndarray) else jnp
    if keep.shape == S.shape:
        keep = xp.broadcast_to(keep[..., None], K.shape)
    if keep.shape != K.shape:
        raise ValueError(f"mask must have shape {S.shape} or {K.shape}, got {keep.shape}.")
    S = check_finite("S", S, xp.any(keep, axis=-1))  # traced: the error travels with the array
    K = check_finite("K", K, keep)
    return _emg_map_kernel(S, K, to_device(keep))


@jax.jit
def _emg_map_kernel(S, K, keep) -> EmgStiffnessMap:
    Sb = jnp.broadcast_to(S[..., None], K.shape)
    fit = fit_impedance(
        jnp.moveaxis(K, -1, -2), jnp.zeros_like(jnp.moveaxis(K, -1, -2)),
        jnp.zeros_like(jnp.moveaxis(K, -1, -2)), jnp.moveaxis(Sb, -1, -2), model="k",
        mask=jnp.moveaxis(keep, -1, -2), fit_offset=True,
    )
    return EmgStiffnessMap(T_K=fit.K, K0=fit.offset, r2=fit.r2)
