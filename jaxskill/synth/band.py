"""Zhang, Peng and Cai 2025's elastic-band demonstration, from the synthetic human.

The demonstrator carries an elastic band over a pole along the task's reference path
(:func:`jaxskill.sim.band.reference_path`), relaxed until the band is taut and stiffening with its
tension; a skeleton-tracking camera sees the hand, the sEMG gives the stiffness (:func:`demonstration`).
:func:`loaded_demonstration` is the same for any path and load.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..sim import band
from . import human
from .protocols import demonstrator
from .pushing import Demonstrations

__all__ = ["demonstration", "loaded_demonstration"]


def demonstration(key, geometry: band.BandGeometry = band.BandGeometry(), *, dt: float = 0.01, pounds: float = 10.0,
                  arm=None, emg_map=None):
    """Zhang et al.'s demonstration: the synthetic human carries the band along
    :func:`jaxskill.sim.band.reference_path`,
    relaxed until the band is taut and stiffening with its tension (:func:`loaded_demonstration`).
    The hand path is in the robot's frame (the camera-to-robot calibration is taken as known). ``emg_map``:
    the sEMG-to-stiffness map the stiffness is estimated with (default: the subject's true one)."""
    path = band.reference_path(geometry, dt)
    tension = _tension(path, _to_jax(geometry.anchor), band.band_stiffness(pounds, geometry), geometry.rest_length)
    return loaded_demonstration(key, path, tension, dt, arm=arm, emg_map=emg_map)


@jax.jit
def _tension(path, anchor, stiffness, rest_length):
    """The band's tension ``(T,)`` (N) along ``path`` ``(T, 3)``: one program (op by op it compiled 3)."""
    length = jnp.linalg.norm(path - anchor, axis=1)
    return stiffness * jnp.maximum(length - rest_length, 0.0)


def _host(a) -> np.ndarray:
    """``a`` as a NumPy array of the dtype JAX would give it (float32 unless x64 is on)."""
    return np.asarray(a, jax.dtypes.canonicalize_dtype(np.asarray(a).dtype))


def _to_jax(a) -> jax.Array:
    """A host array on the device in its canonical dtype, without a compilation (``jnp.asarray`` of a
    NumPy array without a dtype compiles a conversion per shape)."""
    a = _host(a)
    return jnp.asarray(a, a.dtype)


@functools.partial(jax.jit, static_argnums=1)
def _draws(key, shape: tuple):
    """The demonstrator's key, the sEMG key and the camera's unit-normal noise of ``shape``: one program."""
    k_ref, k_emg, k_cam = jax.random.split(key, 3)
    return k_ref, k_emg, jax.random.normal(k_cam, shape)


def loaded_demonstration(key, path, load, dt: float, *, arm: human.HumanArm | None = None, rest: float = 0.1,
                         peak: float = 0.7, lead: float = 0.15, emg_fs: float = 1000.0,
                         camera_noise: float = 0.003, emg_map=None) -> Demonstrations:
    """One demonstration in which the demonstrator stiffens with the task's load (Zhang et al.'s elastic band).

    The co-contraction follows the load, ``rest + (peak - rest) * load / max(load)``, a ``lead`` s ahead
    (people stiffen in anticipation); the sEMG is synthesized from it and processed by Zhang et al.'s
    pipeline, and the subject's per-axis map K = T_K S + K0 at the Zhang et al. 2025 posture gives the
    endpoint stiffness (X, Y, Z). The hand path is seen by a skeleton-tracking camera: white noise of
    ``camera_noise`` m (a Kinect v2's palm joint is ~mm-noisy).

    Args:
        key: PRNG key.
        path: ``(T, 3)`` hand path (m), sampled every ``dt`` s.
        load: ``(T,)`` the task's load (e.g. band tension, N); only its shape matters.
        dt: sample period, s.
        arm: demonstrator (default: the built-in subject).
        emg_map: the sEMG-to-stiffness map to estimate the stiffness with (an
            :class:`jaxskill.identify.EmgStiffnessMap`, e.g. identified by
            :func:`jaxskill.synth.protocols.zhang2025_protocol`); default: the subject's true map.

    Returns:
        :class:`Demonstrations` with one demonstration: ``position`` (noisy), ``velocity``, ``stiffness``
        ``(1, T, 3)`` (sEMG-estimated), ``true_stiffness`` (from the activation), ``force`` = ``load``.
    """
    arm = human.default_subject() if arm is None else arm
    path = np.asarray(path, dtype=float)
    load = np.asarray(load, dtype=float)
    n = path.shape[0]
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path must have shape (T, 3), got {path.shape}.")
    if load.shape != (n,):
        raise ValueError(f"load must have shape ({n},) to match path, got {load.shape}.")
    k_ref, k_emg, cam_noise = _draws(key, path.shape)
    t_k, k0, rest_lvl, mvic_lvl = demonstrator(k_ref, arm, _to_jax(human.POSTURE_ZHANG2025), emg_fs)
    # the maps' arithmetic on the host, in their dtype (as the same ops in JAX): no programs to compile
    t_k, k0 = np.asarray(t_k), np.asarray(k0)
    t_k_est, k0_est = (t_k, k0) if emg_map is None else (_host(emg_map.T_K), _host(emg_map.K0))
    if t_k_est.shape != (3,) or k0_est.shape != (3,):
        raise ValueError(f"emg_map must hold one (T_K, K0) per axis, shapes (3,), got {t_k_est.shape} and "
                         f"{k0_est.shape}.")
    t = np.arange(n) * dt
    t_e = np.arange(int(round((n - 1) * dt * emg_fs)) + 1) / emg_fs
    target = rest + (peak - rest) * load / max(float(load.max()), 1e-9)
    act = np.interp(t_e + lead, t, target)
    s_level, act_smooth = human.emg_stiffness_level(k_emg, arm, _to_jax(act), emg_fs, rest_lvl, mvic_lvl)
    s_level, act_smooth = np.asarray(s_level), np.asarray(act_smooth)
    stiff = np.stack([np.interp(t, t_e, t_k_est[i] * s_level + k0_est[i]) for i in range(3)], axis=1)
    stiff_true = np.stack([np.interp(t, t_e, t_k[i] * act_smooth + k0[i]) for i in range(3)], axis=1)
    seen = path + camera_noise * np.asarray(cam_noise)
    one = lambda a: _to_jax(a[None])  # noqa: E731
    return Demonstrations(one(seen), one(np.gradient(path, dt, axis=0)), one(stiff), one(load[:, None]),
                          _to_jax(np.ones((1, n), bool)), _to_jax(np.array([[0, n - 1]], np.int32)), one(stiff_true),
                          float(dt))
