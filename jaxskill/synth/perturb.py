"""Perturbation schedules for endpoint-impedance identification.

* :func:`sin2_schedule`: Zhang et al. 2025 eq. 11, random squared-sine position perturbations
  ``f(t) = y0 + (A - y0) sin^2(pi t / T)``: every cycle of ``period`` seconds moves the hand out and
  back along one random signed axis (+-X, +-Y, +-Z) in ``active`` seconds (reversal at ``active / 2``)
  and holds still for the rest of the cycle; velocity is zero at both ends of the motion.
* :func:`force_pulse_schedule`: Srivastava 2025 section II-A.2, rectangular force steps of 8 N for 80 ms along
  a random signed axis, at least 4 s apart, spaced at random so the subject cannot anticipate them.

Schedules are pure functions of a PRNG key with static sizes, so they vmap over subjects and trials. Each
function checks its options on the host and runs one jitted kernel: sizes (samples, slots) are static, the
floats (rate, durations, amplitudes) traced.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._checks import check_positive, to_device

__all__ = ["Schedule", "sin2_schedule", "force_pulse_schedule", "sin2_profile", "random_directions"]


class Schedule(eqx.Module):
    """A perturbation schedule sampled at ``fs``.

    Attributes:
        signal: ``(T, 3)`` commanded displacement from the rest position (m, position protocol) or
            commanded force (N, force protocol).
        onset: ``(n,)`` onset sample index of each perturbation.
        axis: ``(n,)`` perturbation axis, 0 = X, 1 = Y, 2 = Z.
        sign: ``(n,)`` +1 or -1.
        valid: ``(n,)`` False for slots that did not fit in the trial.
        fs: sample rate in Hz (static).
        kind: ``"position"`` or ``"force"`` (static).
    """

    signal: Float[Array, "time 3"]
    onset: Int[Array, " n"]
    axis: Int[Array, " n"]
    sign: Int[Array, " n"]
    valid: Bool[Array, " n"]
    fs: float = eqx.field(static=True)
    kind: str = eqx.field(static=True)


def sin2_profile(t, amplitude: float, active: float, y0: float = 0.0):
    """Zhang et al. 2025 eq. 11 on ``0 <= t <= active``, zero outside: ``y0 + (A - y0) sin^2(pi t / active)``."""
    return _sin2_profile_kernel(to_device(t), amplitude, active, y0)


@jax.jit
def _sin2_profile_kernel(t, amplitude, active, y0):
    return _sin2_profile(t, amplitude, active, y0)


def _sin2_profile(t, amplitude, active, y0):
    inside = (t >= 0) & (t <= active)
    return jnp.where(inside, y0 + (amplitude - y0) * jnp.sin(jnp.pi * t / active) ** 2, 0.0)


def random_directions(key, n: int, *, balanced: bool = True, axes=(0, 1, 2)):
    """Random signed axes ``(axis, sign)`` of length ``n``.

    ``balanced=True`` cycles through the signed directions of ``axes`` (by default the six +-X, +-Y, +-Z)
    in shuffled blocks, as both protocols do (equal counts per direction, unpredictable order). Srivastava's
    dynamic trials push only perpendicular to the motion: ``axes=(1, 2)``.
    """
    axes = tuple(int(a) for a in axes)
    if not axes or len(set(axes)) != len(axes) or not set(axes) <= {0, 1, 2}:
        raise ValueError(f"axes must be distinct values from (0, 1, 2), got {axes}.")
    return _random_directions_kernel(key, n=int(n), balanced=bool(balanced), axes=axes)


@functools.partial(jax.jit, static_argnames=("n", "balanced", "axes"))
def _random_directions_kernel(key, *, n: int, balanced: bool, axes: tuple[int, ...]):
    return _random_directions(key, n, balanced, axes)


def _random_directions(key, n: int, balanced: bool, axes: tuple[int, ...]):
    n_dir = 2 * len(axes)
    if balanced:
        blocks = math.ceil(n / n_dir)
        keys = jax.random.split(key, blocks)
        perms = jax.vmap(lambda k: jax.random.permutation(k, n_dir))(keys).reshape(-1)[:n]
    else:
        perms = jax.random.randint(key, (n,), 0, n_dir)
    return jnp.asarray(axes)[perms // 2], 1 - 2 * (perms % 2)


def sin2_schedule(key, duration: float, fs: float = 1000.0, *, period: float = 1.0,
                  active: float = 0.4, amplitude: float = 0.01, balanced: bool = True) -> Schedule:
    """Zhang et al.'s random sin^2 position perturbations.

    Args:
        key: PRNG key.
        duration: trial length in seconds.
        fs: sample rate in Hz.
        period: cycle length in seconds (1 s in the paper).
        active: duration of the out-and-back motion (0.4 s; reversal at 0.2 s).
        amplitude: peak displacement in metres (0.01 = the paper's +-10 mm).
        balanced: equal counts of the six directions.

    Returns:
        A position :class:`Schedule` with one perturbation per cycle starting at ``k * period``.
    """
    for name, val in (("duration", duration), ("fs", fs), ("period", period), ("active", active),
                      ("amplitude", amplitude)):
        check_positive(name, val)
    if active > period:
        raise ValueError(f"active ({active} s) must not exceed period ({period} s).")
    n_samples = int(round(duration * fs))
    n_cycles = int(math.floor(duration / period + 1e-9))
    if n_cycles < 1:
        raise ValueError(f"duration {duration} s holds no full perturbation cycle of {period} s.")
    # n_cycles * period on the host (float64, as before the kernel): the end of the last cycle
    signal, onset, axis, sign, valid = _sin2_kernel(key, fs, period, active, amplitude, n_cycles * period,
                                                    n_samples=n_samples, n_cycles=n_cycles, balanced=bool(balanced))
    return Schedule(signal, onset, axis, sign, valid, float(fs), "position")


@functools.partial(jax.jit, static_argnames=("n_samples", "n_cycles", "balanced"))
def _sin2_kernel(key, fs, period, active, amplitude, end, *, n_samples: int, n_cycles: int, balanced: bool):
    axis, sign = _random_directions(key, n_cycles, balanced, (0, 1, 2))
    t = jnp.arange(n_samples) / fs
    cycle = jnp.clip(jnp.floor(t / period).astype(jnp.int32), 0, n_cycles - 1)
    in_cycle = t - cycle * period
    mag = _sin2_profile(in_cycle, amplitude, active, 0.0) * (t < end)
    direction = jax.nn.one_hot(axis, 3) * sign[:, None]
    signal = mag[:, None] * direction[cycle]
    onset = jnp.round(jnp.arange(n_cycles) * period * fs).astype(jnp.int32)
    return signal, onset, axis, sign, jnp.ones(n_cycles, bool)


def force_pulse_schedule(key, duration: float, fs: float = 1000.0, *, magnitude: float = 8.0,
                         width: float = 0.08, min_gap: float = 4.0, jitter: float = 1.0,
                         lead_in: float = 1.0, balanced: bool = True, max_pulses: int | None = None,
                         axes=(0, 1, 2)) -> Schedule:
    """Srivastava's force pulses: ``magnitude`` N for ``width`` s along a random signed axis of ``axes``.

    Gaps between onsets are ``min_gap + U(0, jitter)`` seconds; the first onset is at
    ``lead_in + U(0, jitter)``. The number of slots is fixed by ``duration / min_gap`` (at most
    ``max_pulses``; Srivastava 2025 applies 18 per 90 s trial) so shapes are static; slots whose pulse would end
    after the trial are marked invalid and carry no force.
    """
    for name, val in (("duration", duration), ("fs", fs), ("magnitude", magnitude), ("width", width),
                      ("min_gap", min_gap)):
        check_positive(name, val)
    if jitter < 0 or lead_in < 0:
        raise ValueError(f"jitter and lead_in must be >= 0, got {jitter} and {lead_in}.")
    if width >= min_gap:
        raise ValueError(f"width ({width} s) must be shorter than min_gap ({min_gap} s).")
    n_samples = int(round(duration * fs))
    n_slots = max(1, int(math.floor((duration - lead_in) / min_gap)) + 1)
    if max_pulses is not None:
        if int(max_pulses) < 1:
            raise ValueError(f"max_pulses must be a positive integer, got {max_pulses!r}.")
        n_slots = min(n_slots, int(max_pulses))
    axes = tuple(int(a) for a in axes)
    if not axes or len(set(axes)) != len(axes) or not set(axes) <= {0, 1, 2}:
        raise ValueError(f"axes must be distinct values from (0, 1, 2), got {axes}.")
    n_width = max(1, int(round(width * fs)))
    signal, onset, axis, sign, valid = _pulse_kernel(
        key, fs, magnitude, min_gap, jitter, lead_in, n_samples=n_samples, n_slots=n_slots, n_width=n_width,
        balanced=bool(balanced), axes=axes)
    return Schedule(signal, onset, axis, sign, valid, float(fs), "force")


@functools.partial(jax.jit, static_argnames=("n_samples", "n_slots", "n_width", "balanced", "axes"))
def _pulse_kernel(key, fs, magnitude, min_gap, jitter, lead_in, *, n_samples: int, n_slots: int, n_width: int,
                  balanced: bool, axes: tuple[int, ...]):
    k_dir, k_gap = jax.random.split(key)
    axis, sign = _random_directions(k_dir, n_slots, balanced, axes)
    gaps = min_gap + jitter * jax.random.uniform(k_gap, (n_slots,))
    onset_s = lead_in + jnp.cumsum(gaps) - min_gap
    onset = jnp.round(onset_s * fs).astype(jnp.int32)
    valid = onset + n_width <= n_samples
    idx = jnp.arange(n_samples)
    active = (idx[None, :] >= onset[:, None]) & (idx[None, :] < onset[:, None] + n_width) & valid[:, None]
    direction = jax.nn.one_hot(axis, 3) * (sign * magnitude)[:, None]
    signal = jnp.einsum("nt,nd->td", active.astype(direction.dtype), direction)
    return signal, onset, axis, sign, valid
