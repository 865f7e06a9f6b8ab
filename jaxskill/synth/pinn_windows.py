"""Training windows for the impedance estimators from the synthetic population, by Srivastava's protocol
(Srivastava 2025, "Physics-Informed Multimodal Framework for Estimating Human Arm Endpoint Impedance During
Physical Human-Robot Interaction", MSc thesis, TU Delft).

Per subject (section II-A.2, Appendix A): six static poses, each held at low co-contraction (10 trials)
and high co-contraction (5 trials), plus 5 dynamic trials at low co-contraction in which the hand moves
back and forth along x while the pulses push perpendicular to the motion (y, z). Every trial lasts 90 s:
2 s of baseline, 18 force pulses of 8 N for 80 ms at least 4 s apart, in balanced random directions.
Each trial is cut into windows by :func:`jaxskill.pinn.dataset.pulse_windows` (the joint angles seen by a
motion-capture system with 2 mrad noise), and each window also gets ``target_true``: the subject's
directional impedance along the pulse axis at the posture and co-contraction of the onset
(:func:`jaxskill.synth.human.directional_impedance`). (On a clean trial the 1-D OLS fit measures an
apparent impedance between it and the diagonal of the 3-D endpoint impedance.)
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import signals
from ..pinn.dataset import N_EMG, WindowSet, concatenate, pulse_windows
from . import human, perturb, protocols, trials

__all__ = ["Protocol", "make_dataset"]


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


@eqx.filter_jit  # one program per subject shape (op by op: ~60 small ones per call)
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
    return trials.simulate_perturbation_trial(k_sim, arm, q, level, schedule, path=path, along_path=along_path)


def _trial_windows(key, rec, arm: human.HumanArm, mvic, proto: Protocol):
    """Cut one trial's pulses into windows (motion capture's noise added to the joint angles first) and add
    the ground truth at each onset: the directional impedance at that posture and co-contraction."""
    noisy = eqx.tree_at(lambda r: r.joint_angles, rec, rec.joint_angles + proto.mocap_noise * jax.random.normal(
        key, rec.joint_angles.shape, rec.joint_angles.dtype))
    out = pulse_windows(noisy, mvic)
    on = out.pop("onset")

    def truth(q_on, c_on, ax):
        m, b, k = human.directional_impedance(human.endpoint_impedance(arm, q_on, c_on))
        return jnp.stack([m[ax], b[ax], k[ax]])

    out["target_true"] = jax.vmap(truth)(rec.joint_angles[on], rec.activation[on], out["axis"])
    out["cocontraction"] = rec.activation[on]
    return out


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


@eqx.filter_jit  # the index traced: one program for every subject (op by op: a gather per field and subject)
def _subject(subjects: human.HumanArm, s) -> human.HumanArm:
    return jax.tree.map(lambda a: a[s], subjects)


def make_dataset(key, subjects: human.HumanArm, protocol: Protocol = Protocol(), *, first_subject: int = 0,
                 progress: bool = True) -> WindowSet:
    """Windows of every subject by Srivastava's protocol (see the module docstring).

    Args:
        key: PRNG key.
        subjects: a batch of subjects (:func:`jaxskill.synth.human.sample_population` with ``n_channels=7``).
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

                def run_vmapped(keys, arm, q, levels, amps, mvic):
                    k_sim, k_cut = jax.vmap(jax.random.split, out_axes=1)(keys)
                    return cut(k_cut, sim(k_sim, arm, q, levels), arm, mvic)

                cache[dynamic] = run_vmapped
            else:
                along_fn = jax.jit(lambda arm, q, lv, amp: trials.path_impedance(
                    arm, q, _dynamic_path(amp, protocol), lv, protocol.fs))
                sim = jax.jit(lambda k, arm, q, lv, amp, along: _simulate_trial(
                    k, arm, q, lv, protocol, _dynamic_path(amp, protocol), along))

                def run_one_by_one(keys, arm, q, levels, amps, mvic):
                    k_sim, k_cut = jax.vmap(jax.random.split, out_axes=1)(keys)
                    outs = []
                    for i in range(len(keys)):
                        along = jax.block_until_ready(along_fn(arm, q, levels[i], amps[i]))
                        rec = jax.block_until_ready(sim(k_sim[i], arm, q, levels[i], amps[i], along))
                        outs.append(jax.block_until_ready(cut(k_cut[i], rec, arm, mvic)))
                    return jax.tree.map(lambda *x: np.stack(x), *outs)  # on the host, as _to_set wants

                cache[dynamic] = run_one_by_one
        return cache[dynamic]

    from tqdm.auto import tqdm

    sets = []
    for s in tqdm(range(n_subjects), desc="windows", unit="subject", disable=not progress):
        arm = _subject(subjects, np.int32(s))
        sid = first_subject + s  # keyed by the id, so a population made in slices equals one made at once
        sets.append(_subject_windows(jax.random.fold_in(key, sid), arm, protocol, trial_fn, sid))
    return concatenate(sets)
