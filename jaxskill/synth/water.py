"""Synthetic demonstrations of the adaptive-skills paper's water-lifting task, with their ground truth.

The adaptive-skills paper (Sec. III-C) records six teleoperated demonstrations on a 7-DOF arm at 100 Hz: the joint
angles
and a 1-DOF stiffness indicator from the operator's sEMG, four lifting half a bottle of water and two
lifting one third of a bottle, each of a different duration, the start and the goal fixed. Its
BP-AR-HMM finds *four* sequences, "reach the bottle; pick up the handle of the bottle; get close to the
obstacle; and lift the bottle to pass over the obstacle and place it to the goal", and "the first and
third phases are considered as the same subskill ... these two steps of the task have similar
characteristics, only differing in reaching to different objectives" (three distinct features). Fig.
7(a) then generalizes "the goal of the third sequence, i.e., the initial point of the fourth sequence"
of the stiffness, so the operator is already stiffer where the approach ends and the lift begins.

The generator follows that account. Five phases (:data:`PHASES`) map onto three primitives
(:data:`PRIMITIVES`, :data:`PHASE_PRIMITIVE` = ``(0, 1, 0, 2, 2)``). Each primitive is a linear dynamical
system of its own, so that the paper's model, a VAR(1) per feature on the paper's preprocessing (20 Hz,
first differences normalized per channel), tells them apart, and the two transports share one:

* **transport** (reach the bottle, approach the obstacle): a horizontal sweep around the base, joints
  ``j1`` and ``j3`` along one fixed joint-space direction at one cruise speed (a trapezoidal velocity
  profile: ``x_t = x_{t-1} + v``, translation-invariant, so the two transports are one system that
  only starts and ends elsewhere, the paper's "differing in reaching to different objectives"); the
  indicator is held (at the base while reaching, at the holding level while carrying the bottle).
* **grasp** (pick the handle): the hand settles onto the handle, every offset from the grasp posture
  decaying at ``_SETTLE`` per second while the wrist circles in the (``j5``, ``j7``) plane at ``_TURN``
  rad/s (a decaying spiral, ``x_t - c = rho R (x_{t-1} - c)``); the indicator steps up to the holding
  level with first-order activation dynamics (the co-contraction that holds the payload: the load's
  one effect). Both run in real time (a longer
  pick ends in a longer still hold), and the wrist and the indicator are the noisiest here.
* **lift and place** (lift over the obstacle, place at the goal): half an ellipse at constant angular
  rate in the plane of the carry (``j1``, ``j3``) and the raise (``j2``/``j4``/``j6``, ~0.3 m over the
  obstacle): a rotation, ``x_t - c = M (x_{t-1} - c)`` with complex eigenvalues; the apex is the phase
  boundary. The indicator is the level held at the lift's start plus a load-independent affine function
  of the arc's state (up by ``_RISE`` over the obstacle, down by ``_RELEASE`` at the goal), so the lift
  is one linear system for every load: its peak follows from its start (the adaptive-skills paper Fig. 7(a) generalizes
  exactly that start, the approach's goal). A load-dependent rise instead (the first version) made the
  sampler give a one-third-bottle lift a feature of its own: from the same state, one VAR(1) cannot rise
  to two peaks. As in the paper, lift and place are one
  sequence, so the demonstrations hold four segments of three distinct primitives.

Motions start and stop with short ramps, and every primitive adds colored (first-order, correlation
time ``_NOISE_TAU``) motor noise with its own spread over the joints and the indicator
(``_JOINT_GAIN``, ``_STIFF_GAIN``). The stiffness indicator is dimensionless (0 relaxed, 1 fully
co-contracted); its lift peak grows with the payload (:func:`lift_stiffness`, one third < half < full)
through the holding level (third 0.24, half 0.34, full 0.64), while the reach is load-independent and
the pick stays below the holding level, as in the adaptive-skills paper's Fig. 7 ("keeping low in the first and the
second steps").

**Time warps.** Every demonstration is the canonical task (nominal phase durations
:data:`NOMINAL_DURATIONS`) played through a smooth monotone time map: a monotone cubic (Fritsch-Butland
PCHIP) through the phase boundaries and a jittered point inside every phase, so the phase durations
differ and the rate varies within a phase. The inverse map is stored as ``warps``: for every canonical
sample, the fractional sample index of the demonstration (the convention of
:class:`jaxskill.align.GTWResult`), so ``warps[i, canonical_boundaries[k]] == boundaries[i, k]``
exactly. Per demonstration the bottle's place along the sweep, the base and holding stiffness and the
noise vary; all random draws are independent of the load, so the same key with another load changes
only the stiffness from the grip on, by a constant from the end of the pick on.

The monotone cubic is written here (a few lines of numpy) rather than taken from
``scipy.interpolate.PchipInterpolator``: scipy's end slopes differ from this one's, which would shift every
synthetic demonstration and the figures measured on them; the interior slopes are the same.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._checks import check_choice, is_concrete

__all__ = ["WaterDemos", "water_lifting_demonstrations", "lift_stiffness", "PHASES", "PRIMITIVES",
           "PHASE_PRIMITIVE", "NOMINAL_DURATIONS", "LOADS", "SEED_LOADS", "BASE_STIFFNESS"]

PHASES = ("reach", "pick", "approach", "lift", "place")
PRIMITIVES = ("transport", "grasp", "lift_and_place")
PHASE_PRIMITIVE = (0, 1, 0, 2, 2)
NOMINAL_DURATIONS = (1.5, 1.0, 1.5, 1.25, 1.25)  # s
# payload in kg: a 0.05 kg bottle and a fraction of 0.5 kg of water (as jaxskill.sim.lifting.PAYLOADS)
LOADS = {"third": 0.05 + 0.5 / 3, "half": 0.05 + 0.5 / 2, "full": 0.05 + 0.5}
# the paper's order: demonstrations 1, 3, 5, 6 with half a bottle, 2 and 4 with one third
SEED_LOADS = ("half", "third", "half", "third", "half", "half")
BASE_STIFFNESS = 0.15  # indicator while moving freely
_LIFT_OFFSET, _LIFT_PER_KG = 0.2, 1.2  # peak indicator = offset + per_kg * payload
# lifting and placing add to the level held since the grip: up by _RISE over the obstacle (sin of the
# arc), down by _RELEASE at the goal (1 - cos): load-independent, so lift_stiffness - _RISE + _RELEASE / 2
# is the level held while carrying the payload (third 0.24, half 0.34, full 0.64)
_RISE, _RELEASE = 0.30, 0.16
_TAU_GRIP = 0.15  # s, first-order time constant of the grip co-contraction
_SETTLE = 5.0  # 1/s, decay rate of the pick's spiral onto the handle
_TURN = 2 * np.pi * 0.8  # rad/s, angular rate of the wrist while seating the handle
_RAMP = 0.15  # fraction of a phase spent accelerating (and decelerating): trapezoidal velocity
_LIFT_RAMP = 0.1  # the same for the lift-and-place arc (of both phases)
_PICK_ONSET = 0.35  # s, the pick's spiral takes this long to reach its rate
_NOISE_TAU = 0.1  # s, correlation time of the motor noise
_MAX_JITTER = 0.5

# iiwa 7 joint space (rad). Start and goal are fixed (the adaptive-skills paper: "the start point and the goal are both
# fixed in all demonstrations"); the interior waypoints vary per demonstration.
_START = np.array([-0.55, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0])
_SWEEP = np.array([1.0, 0.0, 0.35, 0.0, 0.0, 0.0, 0.0])  # transport direction: j1 with j3
_REACH, _APPROACH = 0.42, 0.42  # sweep amplitudes of the two transports (one cruise speed, as the durations)
_PICK = np.array([0.0, 0.08, 0.0, 0.0, 0.15, -0.08, 0.6])  # drop onto the handle, turn the wrist
_CARRY = np.array([0.35, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0])  # sweep over the obstacle to the goal
_HUMP = np.array([0.0, -0.35, 0.0, 0.25, 0.0, 0.6, 0.0])  # raise over the obstacle (tool kept ~vertical)
_WRIST = (4, 6)  # j5, j7: the plane the wrist circles in while seating the handle
# motor-noise gains per primitive and joint (x joint_noise) and on the indicator (x stiffness_noise)
_JOINT_GAIN = np.array([[1.0, 0.3, 0.6, 0.3, 0.3, 0.3, 0.3],   # transport: speed fluctuations along the sweep
                        [0.3, 0.6, 0.3, 0.3, 1.5, 1.0, 1.5],   # grasp: fine positioning of the wrist
                        [0.5, 1.5, 0.3, 1.2, 0.3, 1.5, 0.3]])  # lift and place: the payload's sway
_STIFF_GAIN = np.array([1.0, 2.5, 2.0])  # the grip's co-contraction is the noisiest


def lift_stiffness(load) -> float:
    """Peak stiffness indicator over the obstacle for a payload: ``0.2 + 1.2 * m_payload``.

    Args:
        load: ``"third"``, ``"half"`` or ``"full"`` (a bottle of 0.5 L), or a payload in kg.

    Returns:
        The dimensionless indicator (third 0.46, half 0.56, full 0.86); :data:`BASE_STIFFNESS` is 0.15.
    """
    if isinstance(load, str):
        check_choice("load", load, set(LOADS))
        load = LOADS[load]
    load = float(load)
    if not np.isfinite(load) or load < 0:
        raise ValueError(f"load must be a non-negative payload in kg or one of {sorted(LOADS)}, got {load!r}.")
    return _LIFT_OFFSET + _LIFT_PER_KG * load


class WaterDemos(eqx.Module):
    """A padded batch of water-lifting demonstrations with their ground truth (``N`` demonstrations,
    ``T`` padded samples, ``P = 5`` phases, ``L`` canonical samples).

    Attributes:
        q: ``(N, T, 7)`` joint angles (rad); padding holds the last sample.
        stiffness: ``(N, T)`` stiffness indicator (dimensionless); padding holds the last sample.
        lengths: ``(N,)`` valid samples.
        mask: ``(N, T)`` True on valid samples.
        labels: ``(N, T)`` true primitive of every sample (index into :data:`PRIMITIVES`), -1 on padding.
        phases: ``(N, T)`` true phase of every sample (index into :data:`PHASES`), -1 on padding.
        boundaries: ``(N, P + 1)`` phase starts in samples and the length: phase ``k`` is
            ``boundaries[:, k] <= t < boundaries[:, k + 1]``.
        primitives: ``(P,)`` the primitive of each phase (:data:`PHASE_PRIMITIVE`).
        warps: ``(N, L)`` fractional sample index of each demonstration at every canonical sample
            (monotone, ``warps[:, 0] = 0``, ``warps[i, -1] = lengths[i] - 1``).
        canonical_boundaries: ``(P + 1,)`` the phase boundaries on the canonical axis (last = ``L``).
        payload: ``(N,)`` payload in kg.
        loads: per-demonstration load names (static).
        fs: sample rate, Hz (static).
    """

    q: Float[Array, "N T 7"]
    stiffness: Float[Array, "N T"]
    lengths: Int[Array, " N"]
    mask: Bool[Array, "N T"]
    labels: Int[Array, "N T"]
    phases: Int[Array, "N T"]
    boundaries: Int[Array, "N P1"]
    primitives: Int[Array, " P"]
    warps: Float[Array, "N L"]
    canonical_boundaries: Int[Array, " P1"]
    payload: Float[Array, " N"]
    loads: tuple = eqx.field(static=True)
    fs: float = eqx.field(static=True)

    @property
    def dt(self) -> float:
        return 1.0 / self.fs

    def observations(self) -> Float[Array, "N T 8"]:
        """The paper's 8-dimensional observations: the 7 joint angles then the stiffness indicator."""
        return _observations(self.q, self.stiffness)

    def aligned(self) -> Float[Array, "N L 8"]:
        """Every demonstration's observations resampled on the canonical axis through its true warp."""
        return _aligned(self.q, self.stiffness, self.warps, self.lengths)

    def segment_boundaries(self) -> Int[Array, "N S1"]:
        """Boundaries of the segments (maximal runs of phases with one primitive): ``(N, S + 1)``."""
        return _take_columns(self.boundaries, _segment_starts(self.primitives))

    def canonical_segment_boundaries(self) -> Int[Array, " S1"]:
        """The segment boundaries on the canonical axis: ``(S + 1,)`` (the last is ``L``)."""
        return _take_columns(self.canonical_boundaries, _segment_starts(self.primitives))


# the methods' array work as one program each (op by op, aligned() alone compiled ~20 small ones)
@jax.jit
def _observations(q, stiffness):
    return jnp.concatenate([q, stiffness[..., None]], axis=-1)


@jax.jit
def _aligned(q, stiffness, warps, lengths):
    from ..align import apply_warp

    return jax.vmap(lambda x, w, n: apply_warp(x, w, x_len=n))(_observations(q, stiffness), warps, lengths)


def _take_columns(a, idx: np.ndarray):
    """``a[..., idx]``: on the host for a concrete ``a`` (no program), else in JAX."""
    if not is_concrete(a):
        return a[..., idx]
    return _to_jax(np.asarray(a)[..., idx])


def _segment_starts(primitives) -> np.ndarray:
    """Indices into a ``(P + 1,)`` boundary vector of the segment starts and the end."""
    p = np.asarray(primitives)
    keep = np.concatenate([[True], p[1:] != p[:-1], [True]])
    return np.flatnonzero(keep)


def _pchip(xk, yk, x):
    """Monotone piecewise-cubic Hermite interpolation (Fritsch & Butland 1984) of increasing data.

    Interior slopes are the weighted harmonic means of the neighbouring secants, so every slope lies in
    ``(0, 3 min(secants)]``, inside Fritsch & Carlson's monotonicity region: the interpolant is strictly
    increasing and passes through the knots exactly."""
    h = np.diff(xk)
    m = np.diff(yk) / h
    d = np.empty_like(yk)
    w1, w2 = 2 * h[1:] + h[:-1], h[1:] + 2 * h[:-1]
    d[1:-1] = (w1 + w2) / (w1 / m[:-1] + w2 / m[1:])
    d[0], d[-1] = m[0], m[-1]
    k = np.clip(np.searchsorted(xk, x, side="right") - 1, 0, len(h) - 1)
    t = (x - xk[k]) / h[k]
    return ((2 * t**3 - 3 * t**2 + 1) * yk[k] + (t**3 - 2 * t**2 + t) * h[k] * d[k]
            + (-2 * t**3 + 3 * t**2) * yk[k + 1] + (t**3 - t**2) * h[k] * d[k + 1])


def _clock(u, ramp: float = _RAMP):
    """Progress ``[0, 1] -> [0, 1]`` of a trapezoidal velocity profile that spends ``ramp`` of the time
    accelerating and as much decelerating: a cruise at constant rate in between."""
    u = np.clip(u, 0.0, 1.0)
    v = 1.0 / (1.0 - ramp)
    return np.where(u < ramp, 0.5 * v * u**2 / ramp,
                    np.where(u > 1 - ramp, 1.0 - 0.5 * v * (1 - u) ** 2 / ramp, v * (u - 0.5 * ramp)))


def _phase_of(c, edges):
    """Phase index and the fraction through it of canonical (fractional) samples ``c``."""
    p = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, len(edges) - 2)
    return p, (c - edges[p]) / (edges[p + 1] - edges[p])


def _soft(s, ramp: float = _PICK_ONSET):
    """Time ``s`` (s) with a soft start: the clock of a motion that takes ``ramp`` s to reach its rate."""
    s = np.maximum(s, 0.0)
    return np.where(s < ramp, 0.5 * s**2 / ramp, s - 0.5 * ramp)


def _spiral(s, e0):
    """The pick's settling onto the handle: the offset from the grasp posture after ``s`` seconds
    ``(n, 7)``, decaying at ``_SETTLE`` per second and, in the wrist plane ``_WRIST``, turning at ``_TURN``."""
    decay = np.exp(-_SETTLE * s)
    e = decay[:, None] * e0[None, :]
    a, b = _WRIST
    cos, sin = np.cos(_TURN * s), np.sin(_TURN * s)
    e[:, a] = decay * (cos * e0[a] - sin * e0[b])
    e[:, b] = decay * (sin * e0[a] + cos * e0[b])
    return e


def _template(c, edges, way, hump, since, pick_dur):
    """Noise-free joints ``(n, 7)`` and the lift's arc angle ``(n,)`` (0 where the lift starts, pi at the
    goal, NaN before) at canonical samples ``c`` (phase edges ``edges``, nominal durations
    :data:`NOMINAL_DURATIONS`); ``way`` = start, bottle, grasp posture, the approach's displacement and
    the goal. The pick runs in real time: ``since`` ``(n,)`` s since the pick began (used in the pick),
    ``pick_dur`` its duration, s; the approach and the lift start where it ends."""
    p, u = _phase_of(c, edges)
    q = np.empty((c.shape[0], 7))
    start, bottle, grasp, approach, goal = way
    sel = p == 0  # reach: a sweep at cruise speed
    q[sel] = start + (bottle - start) * _clock(u[sel])[:, None]
    sel = p == 1  # pick: a decaying spiral onto the handle
    q[sel] = grasp + _spiral(_soft(since[sel]), bottle - grasp)
    picked = grasp + _spiral(_soft(np.array([pick_dur])), bottle - grasp)[0]
    sel = p == 2  # approach: the same sweep at the same cruise speed
    obstacle = picked + approach
    q[sel] = picked + approach * _clock(u[sel])[:, None]
    sel = p >= 3  # lift and place: half an ellipse at constant angular rate, the apex at the phase boundary
    phi = np.full(c.shape[0], np.nan)
    phi[sel] = np.pi * _clock((c[sel] - edges[3]) / (edges[5] - edges[3]), _LIFT_RAMP)
    half = 0.5 * (goal - obstacle)
    q[sel] = obstacle + half + np.outer(-np.cos(phi[sel]), half) + np.outer(np.sin(phi[sel]), hump)
    return q, phi


def _stiffness(b, fs, phi, base, hold):
    """The indicator ``(n,)`` of a demonstration with phase starts ``b`` (samples at ``fs``) and the
    lift's arc angle ``phi``: at ``base`` while reaching; at the grip a first-order step up to ``hold``
    (activation dynamics, time constant ``_TAU_GRIP`` s of real time: the co-contraction that holds the
    payload), held while carrying the bottle to the obstacle; lifting and placing, the level reached at
    the lift's start plus a load-independent function of the arc's state (``cos phi``, ``sin phi``):
    up by ``_RISE`` over the obstacle, down by ``_RELEASE`` at the goal."""
    n = int(b[-1])
    t = np.arange(n, dtype=float)
    p = np.clip(np.searchsorted(b, t, side="right") - 1, 0, len(PHASES) - 1)
    # the pick's clock (a soft start, as the spiral's)
    step = 1.0 - np.exp(-_soft(np.clip(t - b[1], 0, b[2] - b[1]) / fs) / _TAU_GRIP)
    k = base + (hold - base) * step
    k_lift = k[b[3] - 1]
    sel = p >= 3
    k[sel] = k_lift + _RISE * np.sin(phi[sel]) - _RELEASE * 0.5 * (1 - np.cos(phi[sel]))
    return k


def _hold_stiffness(load) -> float:
    """The indicator while holding the payload (pick to approach): the lift's peak less the lift's rise."""
    return lift_stiffness(load) - (_RISE - 0.5 * _RELEASE)


def _check_key(key):
    try:
        arr = jnp.asarray(key)
    except TypeError as err:
        raise TypeError(f"key must be a jax.random key, got {type(key).__name__}.") from err
    typed = jnp.issubdtype(arr.dtype, jax.dtypes.prng_key)
    if not (typed and arr.shape == ()) and not (arr.dtype == jnp.uint32 and arr.shape == (2,)):
        raise TypeError(f"key must be one jax.random key, got dtype {arr.dtype} and shape {arr.shape}.")
    return key


def _resolve_loads(load, n_demos: int) -> tuple:
    if isinstance(load, str):
        check_choice("load", load, set(LOADS))
        return (load,) * n_demos
    if not isinstance(load, Sequence):
        raise TypeError(f"load must be one of {sorted(LOADS)} or a sequence of them, got {type(load).__name__}.")
    loads = tuple(load)
    if len(loads) != n_demos:
        raise ValueError(f"load must name one load per demonstration ({n_demos}), got {len(loads)}.")
    for item in loads:
        if not isinstance(item, str):
            raise TypeError(f"load entries must be strings from {sorted(LOADS)}, got {item!r}.")
        check_choice("load", item, set(LOADS))
    return loads


def water_lifting_demonstrations(key, n_demos: int = 6, *, load: str | Sequence[str] = "half", fs: float = 100.0,
                                 jitter: float = 0.2, joint_noise: float = 2e-3,
                                 stiffness_noise: float = 4e-3) -> WaterDemos:
    """Synthetic water-lifting demonstrations (the adaptive-skills paper, Sec. III): 7 joint angles and a stiffness
    indicator.

    Args:
        key: PRNG key. Demonstration ``i`` uses ``fold_in(key, i)``, so the first demonstrations do not
            change with ``n_demos``, and no draw depends on ``load``.
        n_demos: number of demonstrations (6 in the paper).
        load: ``"half"`` or ``"third"`` (the paper's two conditions; ``"full"`` is accepted as the ground
            truth of the paper's generalization target), or one name per demonstration, e.g.
            :data:`SEED_LOADS` (four half, two third, in the paper's order).
        fs: sample rate, Hz (the paper records at 100 Hz).
        jitter: spread of the phase durations: each is scaled by a factor in ``[1 - jitter, 1 + jitter]``
            and the whole demonstration by one in ``[0.9, 1.1]``; in ``[0, 0.5)``.
        joint_noise: s.d. of the colored motor noise on the joint angles, rad (times the primitive's
            gain per joint, ``_JOINT_GAIN``).
        stiffness_noise: s.d. of the colored noise on the indicator (times ``_STIFF_GAIN``).

    Returns:
        :class:`WaterDemos`, padded to ``T = round(fs * 1.1 * (1 + jitter) * sum(NOMINAL_DURATIONS)) + 1``
        samples (a shape that depends on the arguments only); the canonical axis has
        ``L = round(fs * sum(NOMINAL_DURATIONS)) + 1`` samples.
    """
    key = _check_key(key)
    if isinstance(n_demos, bool) or not isinstance(n_demos, (int, np.integer)) or n_demos < 1:
        raise ValueError(f"n_demos must be a positive integer, got {n_demos!r}.")
    n_demos = int(n_demos)
    for name, value in (("fs", fs), ("jitter", jitter), ("joint_noise", joint_noise),
                        ("stiffness_noise", stiffness_noise)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise TypeError(f"{name} must be a real number, got {type(value).__name__}.")
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
    fs = float(fs)
    if not jitter < _MAX_JITTER:
        raise ValueError(f"jitter must lie in [0, {_MAX_JITTER}), got {jitter!r}.")
    nominal = np.asarray(NOMINAL_DURATIONS)
    shortest = fs * nominal.min() * (1 - jitter) * 0.9
    if shortest < 8:
        raise ValueError(f"fs must give every phase at least 8 samples (fs >= "
                         f"{8 / (nominal.min() * (1 - jitter) * 0.9):.3g} Hz with jitter {jitter}), got {fs!r}.")
    loads = _resolve_loads(load, n_demos)

    edges_s = np.concatenate([[0.0], np.cumsum(nominal)])
    n_canon = int(round(edges_s[-1] * fs)) + 1
    canon_b = np.round(edges_s * fs).astype(np.int64)
    canon_b[-1] = n_canon
    c_edges = canon_b.astype(float)
    c_edges[-1] = n_canon - 1
    n_max = int(round(fs * 1.1 * (1 + jitter) * edges_s[-1])) + 1

    uni, nrm = (np.asarray(a, dtype=float) for a in _draws(key, n_demos, n_max))
    out = [_one_demo(uni[i], nrm[i], loads[i], fs, jitter, joint_noise, stiffness_noise, c_edges, n_canon, n_max)
           for i in range(n_demos)]
    stack = lambda j: _to_jax(np.stack([o[j] for o in out]))  # noqa: E731
    n_phase = len(PHASES)
    lengths = np.array([o[2][-1] for o in out])
    t = np.arange(n_max)
    bounds = np.stack([o[2] for o in out])
    phase = np.stack([np.clip(np.searchsorted(b, t, side="right") - 1, 0, n_phase - 1) for b in bounds])
    mask = t[None, :] < lengths[:, None]
    phase = np.where(mask, phase, -1)
    labels = np.where(mask, np.asarray(PHASE_PRIMITIVE)[np.maximum(phase, 0)], -1)
    i32 = lambda a: _to_jax(np.asarray(a, np.int32))  # noqa: E731
    return WaterDemos(q=stack(0), stiffness=stack(1), lengths=i32(lengths), mask=_to_jax(mask), labels=i32(labels),
                      phases=i32(phase), boundaries=i32(bounds), primitives=i32(PHASE_PRIMITIVE), warps=stack(3),
                      canonical_boundaries=i32(canon_b), payload=_to_jax(np.array([LOADS[name] for name in loads])),
                      loads=loads, fs=fs)


def _to_jax(a: np.ndarray) -> jax.Array:
    """A host array on the device in its canonical dtype (float32 unless x64 is on), without a compilation
    (``jnp.asarray`` of a NumPy array without a matching dtype compiles a conversion per shape)."""
    dtype = jax.dtypes.canonicalize_dtype(a.dtype)
    return jnp.asarray(np.asarray(a, dtype), dtype)


_N_UNIFORM, _N_NORMAL = 11, 4  # per demonstration, besides the noise


@functools.partial(jax.jit, static_argnums=(1, 2))
def _draws(key, n_demos: int, n_max: int):
    """All random numbers of every demonstration in one call: uniforms in [0, 1) ``(N, 11)`` and
    normals ``(N, 4 + 8 n_max)``; demonstration ``i`` draws from ``fold_in(key, i)``."""

    def one(i):
        k_u, k_n = jax.random.split(jax.random.fold_in(key, i))
        return (jax.random.uniform(k_u, (_N_UNIFORM,), jnp.float32),
                jax.random.normal(k_n, (_N_NORMAL + 8 * n_max,), jnp.float32))

    return jax.vmap(one)(jnp.arange(n_demos))


def _colored(white, fs):
    """Unit-variance first-order (Ornstein-Uhlenbeck) noise of correlation time ``_NOISE_TAU`` along
    the first axis of ``white``, stationary from the first sample."""
    from scipy.signal import lfilter

    a = math.exp(-1.0 / (fs * _NOISE_TAU))
    out = lfilter([math.sqrt(1 - a * a)], [1.0, -a], white, axis=0, zi=a * white[:1])[0]
    return out


def _one_demo(uni, nrm, load, fs, jitter, joint_noise, stiffness_noise, c_edges, n_canon, n_max):
    sym = 2 * uni - 1  # uniforms in [-1, 1)
    # durations and the within-phase rate
    scale = (1 + jitter * sym[:5]) * (1 + 0.1 * sym[5])
    edges_s = np.concatenate([[0.0], np.cumsum(np.asarray(NOMINAL_DURATIONS) * scale)])
    n = int(round(edges_s[-1] * fs)) + 1
    b = np.round(edges_s * fs).astype(np.int64)
    b[-1] = n
    d_edges = b.astype(float)
    d_edges[-1] = n - 1
    mid = 0.5 + 0.08 * sym[6:11]
    d_knots = np.sort(np.concatenate([d_edges, d_edges[:-1] + mid * np.diff(d_edges)]))
    c_knots = np.sort(np.concatenate([c_edges, c_edges[:-1] + 0.5 * np.diff(c_edges)]))
    t = np.arange(n, dtype=float)
    c = _pchip(d_knots, c_knots, t)  # demonstration sample -> canonical sample
    # the warp (canonical -> demonstration), inverted on a fine grid that holds every integer sample
    fine = np.linspace(0.0, n - 1.0, 8 * (n - 1) + 1)
    warp = np.interp(np.arange(n_canon, dtype=float), _pchip(d_knots, c_knots, fine), fine)
    # waypoints: start and goal fixed; the bottle (and so the obstacle's approach) a little further or
    # closer along the sweep; the grasp posture relative to the bottle and the hump fixed
    sweep = 0.02 * nrm[:2]
    bottle = _START + (_REACH + sweep[0]) * _SWEEP
    grasp = bottle + _PICK
    approach = (_APPROACH + sweep[1]) * _SWEEP
    goal = _START + (_REACH + _APPROACH) * _SWEEP + _PICK + _CARRY
    s = nrm[2:4]
    hump = _HUMP
    # stiffness: a load-independent base; the load sets the level the grip steps up to (with a spread
    # per demonstration), and the lift adds a load-independent rise to it
    base = BASE_STIFFNESS + 0.01 * s[0]
    hold = base + (_hold_stiffness(load) - BASE_STIFFNESS) * (1 + 0.1 * np.clip(s[1], -2, 2))
    since = (t - b[1]) / fs
    q, phi = _template(c, c_edges, np.stack([_START, bottle, grasp, approach, goal]), hump, since,
                       (b[2] - b[1]) / fs)
    k = _stiffness(b, fs, phi, base, hold)
    # motor noise: colored, in the demonstration's time, its spread per primitive and joint
    prim = np.asarray(PHASE_PRIMITIVE)[np.clip(np.searchsorted(b, t, side="right") - 1, 0, len(PHASES) - 1)]
    noise = _colored(nrm[_N_NORMAL:].reshape(n_max, 8)[:n], fs)
    q = q + joint_noise * _JOINT_GAIN[prim] * noise[:, :7]
    k = k + stiffness_noise * _STIFF_GAIN[prim] * noise[:, 7]
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n_max - n, axis=0)])  # noqa: E731
    return pad(q), pad(k), b, warp
