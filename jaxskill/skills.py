"""Segmented skills: one DMP per segment of motion and stiffness, regulated segment by segment (the adaptive-skills
paper).

The adaptive-skills paper (Sec. II-A, II-D, III-C) segments the demonstrations into subskills, aligns them
(GTW), averages the aligned profiles and encodes each segment with DMPs: a transform system for the motion and one for
the stiffness, driven by one phase (eq. 18-20), "each set of the movement trajectories as well as the
stiffness profiles is determined whether to be generalized or not according to the requirements of the
task". Its Fig. 7(a) generalizes "the goal of the third sequence, i.e., the initial point of the fourth
sequence" of the stiffness so the robot lifts a full bottle while the first two steps keep the
demonstrated low stiffness.

A :class:`SegmentSkill` holds, for every segment, one :class:`jaxskill.dmp.DMP` for the motion channels
and one for the stiffness channels, fitted on that segment of the aligned mean (:func:`build`). A
segment spans ``boundaries[k] .. boundaries[k + 1]`` inclusive, so neighbours share their boundary
sample: segment ``k``'s goal is segment ``k + 1``'s start. :func:`reproduce` rolls every segment out
from rest (:func:`jaxskill.dmp.rollout`) between the start and goals it is given and concatenates them;
:func:`generalize` changes one segment's goal, hence the next segment's start, and leaves every other
segment as demonstrated.

Formulations. The motion uses the ``"park"`` DMP by default (robust when a joint barely moves within a
segment); the stiffness uses the adaptive-skills paper's eq. 10, the ``"ijspeert"`` form, whose forcing term is scaled
by ``g - x0``: moving a segment's goal stretches its demonstrated shape about its start, and moving its
start stretches the shape about its goal, so a lift segment that starts higher keeps its demonstrated
plateau-and-release shape at a proportionally higher level (Fig. 7(a)). That form cannot encode a
segment whose start and goal (nearly) coincide, so such a segment (span below ``min_span`` of the
channel's range over the whole profile) falls back to ``"park"``; :attr:`SegmentSkill.formulations`
reports the choice.

Continuity. A DMP ends close to, not exactly at, its goal; :func:`reproduce` adds the remaining gap
``r = g - x(tau)`` back as ``r * mj(t / tau)`` (``mj`` the minimum-jerk profile, zero value and slope at
``t = 0`` and zero slope at ``tau``), so each segment ends exactly at its goal with its own end velocity,
the profile is continuous in value at every boundary and every segment still starts from rest. The gaps
are returned (:attr:`Profile.gap`) so that a poor fit is visible.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import dmp as dmp_mod
from ._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete

__all__ = ["SegmentSkill", "Profile", "build", "reproduce", "generalize", "segment_goals", "goal_for_peak",
           "boundaries_on_axis"]


class Profile(NamedTuple):
    """A reproduced profile.

    Attributes:
        x: ``(L, D)`` positions (motion channels in their units, then the stiffness channels).
        xd: ``(L, D)`` velocities, per s.
        gap: ``(S, D)`` the terminal gap ``g - x(tau)`` of every segment's DMP that was closed.
    """

    x: Float[Array, "L D"]
    xd: Float[Array, "L D"]
    gap: Float[Array, "S D"]


class SegmentSkill(eqx.Module):
    """A skill of ``S`` segments over ``D`` channels (motion channels first, then stiffness channels).

    Attributes:
        dmps: ``dmps[k]`` the DMPs of segment ``k``, one per channel group (motion, stiffness; an empty
            group has none).
        boundaries: ``(S + 1,)`` segment boundaries in samples (static; last = ``L``).
        groups: channel ranges ``(lo, hi)`` of the groups (static).
        dt: sample period, s (static).
    """

    dmps: tuple
    boundaries: tuple = eqx.field(static=True)
    groups: tuple = eqx.field(static=True)
    dt: float = eqx.field(static=True)

    @property
    def n_segments(self) -> int:
        return len(self.boundaries) - 1

    @property
    def n_channels(self) -> int:
        return self.groups[-1][1]

    @property
    def length(self) -> int:
        return self.boundaries[-1]

    @property
    def formulations(self) -> tuple:
        """``formulations[k][j]``: the DMP formulation of group ``j`` in segment ``k``."""
        return tuple(tuple(m.formulation for m in seg) for seg in self.dmps)

    def segment_samples(self, k: int) -> int:
        """Samples of segment ``k`` (both boundary samples included)."""
        end = self.boundaries[k + 1] + (0 if k == self.n_segments - 1 else 1)
        return end - self.boundaries[k]


def _check_int(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be a Python integer (it fixes shapes), got {type(value).__name__}.")
    if not low <= value < high:
        raise ValueError(f"{name} must lie in [{low}, {high}), got {value}.")
    return int(value)


def build(trajectory, boundaries, dt: float, *, n_stiffness: int = 1, n_basis: int = 30,
          motion_formulation: str = "park", stiffness_formulation: str = "ijspeert", min_span: float = 0.05,
          smooth: float = 0.0, reg: float = 0.0) -> SegmentSkill:
    """Fit one motion DMP and one stiffness DMP to every segment of an aligned mean profile.

    Args:
        trajectory: ``(L, D)`` the aligned mean (e.g. :attr:`jaxskill.align.GTWResult.mean`): motion
            channels first, the last ``n_stiffness`` channels are stiffness.
        boundaries: ``(S + 1,)`` increasing segment boundaries in samples on the same axis, ``0`` first
            and ``L`` last (e.g. :func:`boundaries_on_axis`); segment ``k`` is fitted on samples
            ``boundaries[k] .. boundaries[k + 1]`` (the last on ``.. L - 1``). Concrete integers.
        dt: sample period, s.
        n_stiffness: how many trailing channels are stiffness, in ``[0, D]``.
        n_basis: kernels per DMP; every segment needs at least this many samples.
        motion_formulation, stiffness_formulation: a :data:`jaxskill.dmp.FORMULATIONS` entry per group.
        min_span: an ``"ijspeert"`` group whose segment moves less than ``min_span`` times the channel's
            range over the whole profile on some channel (start ~ goal) is fitted with ``"park"``.
        smooth: s.d., in samples, of a Gaussian that smooths the trajectory before the fits (0: none;
            edges reflected). The DMP target contains the second derivative, which amplifies sample
            noise and, near a segment's start, bends the rollout: for the mean of a few noisy
            demonstrations at 100 Hz, 2-3 samples.
        reg: ridge regularization of the DMP fits.

    Returns:
        A :class:`SegmentSkill`.
    """
    y = as_float_array("trajectory", trajectory)
    if y.ndim != 2 or y.shape[0] < 2 or y.shape[1] < 1:
        raise ValueError(f"trajectory must have shape (L, D) with L >= 2, D >= 1, got {y.shape}.")
    check_finite("trajectory", y)
    if not is_concrete(y):
        raise ValueError("trajectory must be concrete (build fits outside jit; the rollouts are jit-able).")
    n, d = y.shape
    check_positive("dt", dt)
    check_choice("motion_formulation", motion_formulation, set(dmp_mod.FORMULATIONS))
    check_choice("stiffness_formulation", stiffness_formulation, set(dmp_mod.FORMULATIONS))
    n_stiffness = _check_int("n_stiffness", n_stiffness, 0, d + 1)
    if not np.isfinite(min_span) or min_span < 0:
        raise ValueError(f"min_span must be a finite number >= 0, got {min_span!r}.")
    if not np.isfinite(smooth) or smooth < 0:
        raise ValueError(f"smooth must be a finite number >= 0 (samples), got {smooth!r}.")
    if not is_concrete(boundaries):
        raise ValueError("boundaries must be concrete integers (they fix the segments' shapes).")
    b = np.asarray(boundaries)
    if b.ndim != 1 or b.shape[0] < 2 or not np.issubdtype(b.dtype, np.integer):
        raise ValueError(f"boundaries must be a 1-D integer array of S + 1 >= 2 entries, got {b.dtype} {b.shape}.")
    if b[0] != 0 or b[-1] != n or np.any(np.diff(b) <= 0):
        raise ValueError(f"boundaries must increase strictly from 0 to L = {n}, got {b.tolist()}.")
    groups = tuple((lo, hi, f) for lo, hi, f in ((0, d - n_stiffness, motion_formulation),
                                                  (d - n_stiffness, d, stiffness_formulation)) if hi > lo)
    # the segments are cut in numpy: slicing the JAX array compiled a program per slice
    y_np = np.asarray(y)
    if smooth > 0:
        y_np = _gaussian_smooth(y_np, float(smooth)).astype(y_np.dtype)
    span_ref = np.ptp(y_np, axis=0)
    segments = []
    for k in range(len(b) - 1):
        end = b[k + 1] + 1 if k < len(b) - 2 else n
        if end - b[k] < max(n_basis, 3):
            raise ValueError(f"boundaries give segment {k} {end - b[k]} samples, fewer than n_basis = {n_basis}.")
        seg = y_np[b[k]:end]
        fits = []
        for lo, hi, form in groups:
            part = seg[:, lo:hi]
            if form == "ijspeert":
                span = np.abs(part[-1] - part[0])
                if np.any(span <= min_span * np.maximum(span_ref[lo:hi], 1e-12)):
                    form = "park"
            fits.append(_fit(part, float(dt), n_basis=n_basis, formulation=form, reg=float(reg)))
        segments.append(tuple(fits))
    return SegmentSkill(tuple(segments), tuple(int(v) for v in b), tuple((lo, hi) for lo, hi, _ in groups),
                        float(dt))


# the fits stay traced as before (dmp.fit is one program per shape either way): dmp.fit's concrete-only
# start-equals-goal warning stays off, build's min_span test picks the formulation instead
_fit = eqx.filter_jit(dmp_mod.fit)


def _gaussian_smooth(y: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (s.d. ``sigma`` samples, 4 s.d. of support), edges mirrored about
    the end samples (scipy's ``mode="mirror"``)."""
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(y, sigma, axis=0, mode="mirror", truncate=4.0)


@eqx.filter_jit
def segment_goals(skill: SegmentSkill) -> Float[Array, "S D"]:
    """The demonstrated goal of every segment, ``(S, D)`` (segment ``k``'s goal is ``k + 1``'s start)."""
    return jnp.stack([jnp.concatenate([m.goal for m in seg]) for seg in skill.dmps])


def _start(skill: SegmentSkill):
    return jnp.concatenate([m.start for m in skill.dmps[0]])


def _mj(u):
    return 10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4


def _segment(skill: SegmentSkill, k: int, start, goal):
    """Roll segment ``k`` out from rest at ``start`` to ``goal`` (``(D,)`` each) and close its gap."""
    n = skill.segment_samples(k)
    xs, xds = [], []
    for (lo, hi), m in zip(skill.groups, skill.dmps[k]):
        x, xd, _ = dmp_mod.rollout(m, n, skill.dt, start=start[lo:hi], goal=goal[lo:hi])
        xs.append(x)
        xds.append(xd)
        tau = m.tau
    x, xd = jnp.concatenate(xs, axis=1), jnp.concatenate(xds, axis=1)
    gap = goal - x[-1]
    mj, mjd = _mj(jnp.linspace(0.0, 1.0, n, dtype=x.dtype))
    return x + mj[:, None] * gap[None, :], xd + (mjd / tau)[:, None] * gap[None, :], gap


def _reproduce(skill: SegmentSkill, start, goals) -> Profile:
    xs, xds, gaps = [], [], []
    for k in range(skill.n_segments):
        x, xd, gap = _segment(skill, k, start if k == 0 else goals[k - 1], goals[k])
        xs.append(x if k == 0 else x[1:])
        xds.append(xd if k == 0 else xd[1:])
        gaps.append(gap)
    return Profile(jnp.concatenate(xs), jnp.concatenate(xds), jnp.stack(gaps))


def _dtype(skill: SegmentSkill):
    return skill.dmps[0][0].goal.dtype


def _as_vector(name: str, value, shape):
    """``value`` as a float array of ``shape`` (checked here; cast to the skill's dtype in the kernel)."""
    v = as_float_array(name, value)
    if v.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {v.shape}.")
    return v


def reproduce(skill: SegmentSkill, *, start=None, goals=None) -> Profile:
    """Roll out every segment and concatenate them into one profile.

    Args:
        skill: the segmented skill.
        start: ``(D,)`` start of the first segment (default: demonstrated).
        goals: ``(S, D)`` goal of every segment (default :func:`segment_goals`); segment ``k`` starts at
            ``goals[k - 1]``.

    Returns:
        :class:`Profile` of ``L`` samples. Differentiable w.r.t. ``start``, ``goals`` and the DMPs;
        ``vmap`` over a batch of starts or goals.
    """
    # the checks run outside the compiled function: filter_jit's cache would skip them on a hit
    start = None if start is None else _as_vector("start", start, (skill.n_channels,))
    goals = None if goals is None else _as_vector("goals", goals, (skill.n_segments, skill.n_channels))
    return _reproduce_jit(skill, start, goals)


@eqx.filter_jit
def _reproduce_jit(skill: SegmentSkill, start, goals) -> Profile:
    """``start``, ``goals`` ``None`` for the demonstrated ones."""
    start = _start(skill) if start is None else start.astype(_dtype(skill))
    goals = segment_goals(skill) if goals is None else goals.astype(_dtype(skill))
    return _reproduce(skill, start, goals)


def _channels(channels, d: int) -> tuple:
    if channels is None:
        return tuple(range(d))
    if isinstance(channels, (int, np.integer)):
        channels = (channels,)
    out = []
    for c in channels:
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not -d <= c < d:
            raise ValueError(f"channels must be integers in [-{d}, {d}), got {c!r}.")
        out.append(int(c) % d)
    if len(set(out)) != len(out):
        raise ValueError(f"channels must not repeat, got {list(channels)}.")
    return tuple(out)


def generalize(skill: SegmentSkill, segment: int, goal, *, channels=None) -> Profile:
    """Move one segment's goal (and so the next segment's start); every other segment as demonstrated.

    Args:
        skill: the segmented skill.
        segment: index of the segment whose goal changes (a Python integer).
        goal: the new goal, ``(D,)``, or ``(len(channels),)`` with ``channels``.
        channels: channel indices that take ``goal`` (the others keep the demonstrated goal), e.g. the
            stiffness channel alone (the adaptive-skills paper Fig. 7(a)).

    Returns:
        :class:`Profile`: segments before ``segment`` and after ``segment + 1`` are unchanged,
        ``segment`` ends exactly at ``goal`` and ``segment + 1`` starts there from rest. Jit-able with a
        traced ``goal``, ``vmap`` over a batch of goals, differentiable w.r.t. ``goal``.
    """
    segment = _check_int("segment", segment, 0, skill.n_segments)
    chans = _channels(channels, skill.n_channels)
    goal = _as_vector("goal", goal, (len(chans),))
    # segment and channels as int32 arrays, not static: one program serves every segment
    return _generalize_jit(skill, np.asarray(segment, np.int32), goal, np.asarray(chans, np.int32))


@eqx.filter_jit
def _generalize_jit(skill, segment, goal, chans):
    goals = segment_goals(skill).at[segment, chans].set(goal.astype(_dtype(skill)))
    return _reproduce(skill, _start(skill), goals)


def goal_for_peak(skill: SegmentSkill, segment: int, peak, *, channel: int = -1) -> Float[Array, ""]:
    """The goal of ``segment`` on ``channel`` that makes the next segment's maximum equal ``peak``.

    The next segment's rollout is affine in its start (the DMP is a linear system driven by the start and
    goal, and so is the gap closure), ``x(t; a) = x(t; a0) + (a - a0) h(t)``; the returned goal solves
    ``x(t*; a) = peak`` at the demonstrated maximum ``t*``. For an ``"ijspeert"`` segment that stays
    above its goal, ``h = (x - g) / (a0 - g) > 0``, the maximum stays at ``t*`` and the result is exact
    (the adaptive-skills paper Fig. 7(a): set the lift's stiffness peak through the approach's goal); for ``"park"`` it
    is first order. Differentiable w.r.t. ``peak``.
    """
    segment = _check_int("segment", segment, 0, skill.n_segments - 1)
    (c,) = _channels(channel, skill.n_channels)
    peak = jnp.asarray(peak)  # an array, so that filter_jit traces it (a Python float would be static)
    if peak.shape != ():
        raise ValueError(f"peak must be a scalar, got shape {peak.shape}.")
    return _goal_for_peak_jit(skill, segment, peak, c)


@eqx.filter_jit
def _goal_for_peak_jit(skill, segment, peak, c):
    goals = segment_goals(skill)
    peak = peak.astype(goals.dtype)
    a0 = goals[segment, c]

    def next_segment(a):
        start = goals[segment].at[c].set(a)
        return _segment(skill, segment + 1, start, goals[segment + 1])[0][:, c]

    x0, h = jax.jvp(next_segment, (a0,), (jnp.ones_like(a0),))
    t_star = jnp.argmax(x0)
    h_star = eqx.error_if(h[t_star], jnp.abs(h[t_star]) < 1e-12,
                          "the next segment's peak does not depend on this goal.")
    return a0 + (peak - x0[t_star]) / h_star


def boundaries_on_axis(warps, boundaries) -> np.ndarray:
    """Carry per-demonstration boundaries onto the common axis of an alignment.

    Args:
        warps: ``(m, L)`` fractional sample index of each demonstration at every common sample
            (:attr:`jaxskill.align.GTWResult.warps`, or :attr:`jaxskill.synth.water.WaterDemos.warps`).
        boundaries: ``(m, S + 1)`` segment boundaries of each demonstration in its samples (first 0,
            last its length).

    Returns:
        ``(S + 1,)`` int boundaries on the common axis for :func:`build`: for every interior boundary the
        median over demonstrations of the common time where its warp reaches it (rounded), then ``0``
        and ``L``.

    Raises:
        ValueError: if the inputs disagree in shape, are traced, or the result does not increase.
    """
    if not (is_concrete(warps) and is_concrete(boundaries)):
        raise ValueError("warps and boundaries must be concrete (the boundaries fix shapes).")
    w = np.asarray(warps, dtype=float)
    b = np.asarray(boundaries)
    if w.ndim != 2 or w.shape[1] < 2:
        raise ValueError(f"warps must have shape (m, L) with L >= 2, got {w.shape}.")
    if b.ndim != 2 or b.shape[0] != w.shape[0] or b.shape[1] < 2:
        raise ValueError(f"boundaries must have shape ({w.shape[0]}, S + 1) to match warps, got {b.shape}.")
    if not np.all(np.isfinite(w)) or np.any(np.diff(w, axis=1) < 0):
        raise ValueError("warps must be finite and non-decreasing along the common axis.")
    length = w.shape[1]
    axis = np.arange(length, dtype=float)
    inner = np.stack([np.interp(b[i, 1:-1].astype(float), w[i], axis) for i in range(w.shape[0])])
    out = np.concatenate([[0], np.round(np.median(inner, axis=0)).astype(np.int64), [length]])
    if np.any(np.diff(out) <= 0):
        raise ValueError(f"the boundaries on the common axis do not increase: {out.tolist()}.")
    return out
