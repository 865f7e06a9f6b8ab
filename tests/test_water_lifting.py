import jax
import numpy as np
import pytest
from conftest import float64, raises_naming

from jaxskill.synth import water


@pytest.fixture(autouse=True)
def _strict(x64):
    with jax.numpy_dtype_promotion("strict"), jax.numpy_rank_promotion("raise"):
        yield


def _float64(fn):
    with float64():
        return fn()


@pytest.fixture(scope="module")
def seed_demos():
    return _float64(lambda: water.water_lifting_demonstrations(jax.random.key(0), 6, load=water.SEED_LOADS))


@pytest.fixture(scope="module")
def half_third():
    return _float64(lambda: tuple(water.water_lifting_demonstrations(jax.random.key(3), 6, load=load)
                                  for load in ("half", "third")))


def test_shapes_lengths_and_padding(seed_demos):
    d = seed_demos
    n_canon = int(round(100.0 * sum(water.NOMINAL_DURATIONS))) + 1
    n_max = int(round(100.0 * 1.1 * 1.2 * sum(water.NOMINAL_DURATIONS))) + 1
    assert d.q.shape == (6, n_max, 7) and d.stiffness.shape == (6, n_max)
    assert d.warps.shape == (6, n_canon) and d.observations().shape == (6, n_max, 8)
    assert d.q.dtype == np.float64 and d.fs == 100.0 and d.dt == pytest.approx(0.01)
    lengths = np.asarray(d.lengths)
    assert len(set(lengths.tolist())) == 6 and lengths.max() <= n_max
    assert np.all(np.asarray(d.boundaries)[:, -1] == lengths)
    mask = np.asarray(d.mask)
    assert np.array_equal(mask.sum(1), lengths)
    q, k = np.asarray(d.q), np.asarray(d.stiffness)
    for i, n in enumerate(lengths):  # padding holds the last sample
        assert np.all(q[i, n:] == q[i, n - 1]) and np.all(k[i, n:] == k[i, n - 1])
    assert d.loads == water.SEED_LOADS
    np.testing.assert_allclose(d.payload, [water.LOADS[name] for name in water.SEED_LOADS])
    # phase durations differ between demonstrations
    durations = np.diff(np.asarray(d.boundaries), axis=1)
    assert np.all(durations.std(0) > 3)


def test_labels_match_boundaries_and_three_primitives(seed_demos):
    d = seed_demos
    labels, phases, bounds = np.asarray(d.labels), np.asarray(d.phases), np.asarray(d.boundaries)
    assert tuple(np.asarray(d.primitives)) == water.PHASE_PRIMITIVE == (0, 1, 0, 2, 2)
    for i in range(6):
        for k in range(5):
            assert np.all(phases[i, bounds[i, k]:bounds[i, k + 1]] == k)
            assert np.all(labels[i, bounds[i, k]:bounds[i, k + 1]] == water.PHASE_PRIMITIVE[k])
        assert np.all(labels[i, bounds[i, -1]:] == -1) and np.all(phases[i, bounds[i, -1]:] == -1)
    assert set(np.unique(labels[labels >= 0]).tolist()) == {0, 1, 2}
    # reach and approach are one primitive; lift and place one segment: 4 segments of 3 primitives
    seg = np.asarray(d.segment_boundaries())
    assert seg.shape == (6, 5)
    np.testing.assert_array_equal(seg, bounds[:, [0, 1, 2, 3, 5]])
    np.testing.assert_array_equal(d.canonical_segment_boundaries(), np.asarray(d.canonical_boundaries)[[0, 1, 2, 3, 5]])


def test_warps_are_monotone_and_reproduce_the_boundaries(seed_demos):
    d = seed_demos
    w, lengths = np.asarray(d.warps), np.asarray(d.lengths)
    cb, bounds = np.asarray(d.canonical_boundaries), np.asarray(d.boundaries)
    assert np.all(np.diff(w, axis=1) > 0)
    assert np.all(w[:, 0] == 0) and np.array_equal(w[:, -1], lengths - 1)
    np.testing.assert_array_equal(w[:, cb[:-1]], bounds[:, :-1])  # exact at every phase boundary
    # the phase at the warped sample is the canonical phase (up to the rounding next to a boundary)
    canon_phase = np.clip(np.searchsorted(cb, np.arange(w.shape[1]), side="right") - 1, 0, 4)
    for i in range(6):
        at = np.asarray(d.phases)[i, np.floor(w[i]).astype(int)]
        assert np.array_equal(at, canon_phase)
    # the true warps align the demonstrations: the spread across them collapses
    aligned = np.asarray(d.aligned())
    n_min = lengths.min()
    naive = np.asarray(d.observations())[:, :n_min]
    # (what remains is the bottle's place along the sweep, s.d. 0.02 rad in j1, and the motor noise)
    assert aligned[..., :7].std(0).mean() < 0.35 * naive[..., :7].std(0).mean()
    spread = aligned[..., :7].std(0).mean(0)
    assert spread[0] < 0.035 and np.all(spread[1:] < 0.015)
    # within a phase the rate varies (the warps are not piecewise linear)
    for i in range(6):
        lin = np.interp(np.arange(w.shape[1]), cb[:-1], bounds[i, :-1])
        assert np.max(np.abs(w[i] - lin)) > 2.0


def test_load_sets_the_holding_level_and_the_lift_adds_to_it(half_third):
    half, third = half_third
    diff = np.asarray(half.stiffness) - np.asarray(third.stiffness)
    gap = water.lift_stiffness("half") - water.lift_stiffness("third")
    for i in range(6):
        b, d = np.asarray(half.boundaries[i]), diff[i]
        # reach: identical (the operator's low stiffness)
        assert np.all(d[:b[1]] == 0.0)
        # the grip steps up to a level set by the payload: the heavier load higher, by the payload's
        # share of the lift's peak (times the demonstration's +-20 % spread of the grip)
        assert np.all(np.diff(d[b[1]:b[2]]) >= -1e-12)
        assert 0.75 * gap < d[b[2]] < 1.25 * gap
        # carrying, lifting and placing: the loads differ by that constant, so the lift's dynamics (what
        # the BP-AR-HMM's one feature must explain) do not depend on the load
        np.testing.assert_allclose(d[b[2]:b[-1]], d[b[2]], atol=1e-12)
    assert water.lift_stiffness("third") < water.lift_stiffness("half") < water.lift_stiffness("full")
    assert water.lift_stiffness(water.LOADS["half"]) == water.lift_stiffness("half")


def test_stiffness_levels_per_phase(half_third):
    half, _ = half_third
    k = np.asarray(half.stiffness)
    hold_level = water.lift_stiffness("half") - water._RISE + 0.5 * water._RELEASE
    for i in range(6):
        b = np.asarray(half.boundaries[i])
        # first two steps low: the base while reaching, at most the holding level in the pick
        assert np.all(np.abs(k[i, :b[1]] - water.BASE_STIFFNESS) < 0.05)
        assert np.all(k[i, :b[2]] < hold_level + 0.06)
        # the grip's step up to the holding level, held while approaching the obstacle
        hold = k[i, b[2]:b[3]]
        assert abs(np.median(hold) - hold_level) < 0.05 and np.ptp(hold) < 0.06
        # over the obstacle (the apex, the lift/place boundary) the lift's peak, rising from the hold
        assert abs(k[i, b[4]] / water.lift_stiffness("half") - 1) < 0.15
        assert abs(k[i, b[4]] - np.median(hold) - (water._RISE - 0.5 * water._RELEASE)) < 0.03
        assert k[i, b[3]:b[4]].min() > np.median(hold) - 0.03
        assert abs(k[i, b[-1] - 1] - water.BASE_STIFFNESS) < 0.06  # released after placing


def test_primitives_differ_in_their_first_difference_dynamics(seed_demos):
    # the seed's preprocessing: 20 Hz, first differences normalized per channel; the energy per
    # channel of each phase is a fingerprint of which joints move (what a VAR(1) state's noise sees)
    d = seed_demos
    obs, phases = np.asarray(d.observations()), np.asarray(d.phases)
    diffs, labels = [], []
    for i in range(6):
        n = int(d.lengths[i])
        diffs.append(np.diff(obs[i, :n:5], axis=0))
        labels.append(phases[i, :n:5][1:])
    dy, lab = np.concatenate(diffs), np.concatenate(labels)
    energy = np.stack([np.mean((dy[lab == k] / dy.std(0)) ** 2, axis=0) for k in range(5)])
    unit = energy / np.linalg.norm(energy, axis=1, keepdims=True)
    sim = unit @ unit.T
    assert sim[0, 2] > 0.9 and sim[3, 4] > 0.8  # same primitive
    for a, b in [(0, 1), (0, 3), (0, 4), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4)]:
        assert sim[a, b] < 0.5, (a, b, sim[a, b])


def test_joint_paths_lift_over_the_obstacle(seed_demos):
    from jaxskill.sim.arms import IIWA7, dh_forward_kinematics

    d = seed_demos
    b = np.asarray(d.boundaries[0])
    q = np.asarray(d.q[0])
    z = np.array([dh_forward_kinematics(IIWA7, q[t])[2, 3] for t in range(0, int(d.lengths[0]), 5)])
    t = np.arange(0, int(d.lengths[0]), 5)
    carry = (t >= b[2]) & (t < b[3])
    # transports stay level, the apex is ~0.3 m above the approach, the goal back at table height
    assert np.ptp(z[carry]) < 0.03
    apex = z[np.argmin(np.abs(t - b[4]))]
    assert apex - z[carry].mean() > 0.2 and abs(z[-1] - z[carry].mean()) < 0.03


def test_deterministic_for_a_key_and_stable_in_n_demos(seed_demos):
    again = water.water_lifting_demonstrations(jax.random.key(0), 6, load=water.SEED_LOADS)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(seed_demos)):
        np.testing.assert_array_equal(a, b)
    first = water.water_lifting_demonstrations(jax.random.key(0), 2, load=("half", "third"))
    np.testing.assert_array_equal(first.q, seed_demos.q[:2])
    np.testing.assert_array_equal(first.warps, seed_demos.warps[:2])
    other = water.water_lifting_demonstrations(jax.random.key(1), 2, load=("half", "third"))
    assert not np.array_equal(other.lengths, first.lengths) or not np.allclose(other.q, first.q)
    legacy = water.water_lifting_demonstrations(jax.random.PRNGKey(0), 1)
    assert legacy.q.shape[0] == 1


@pytest.mark.parametrize("kwargs,exc,name", [
    (dict(n_demos=0), ValueError, "n_demos"),
    (dict(n_demos=2.0), ValueError, "n_demos"),
    (dict(load="quarter"), ValueError, "load"),
    (dict(n_demos=2, load=("half",)), ValueError, "load"),
    (dict(n_demos=1, load=(0.3,)), TypeError, "load"),
    (dict(load=3), TypeError, "load"),
    (dict(fs=-100.0), ValueError, "fs"),
    (dict(fs=5.0), ValueError, "fs"),
    (dict(fs="100"), TypeError, "fs"),
    (dict(jitter=0.5), ValueError, "jitter"),
    (dict(joint_noise=float("nan")), ValueError, "joint_noise"),
    (dict(stiffness_noise=-1.0), ValueError, "stiffness_noise"),
])
def test_bad_input_names_the_argument(kwargs, exc, name):
    args = dict(n_demos=1)
    args.update(kwargs)
    n = args.pop("n_demos")
    with raises_naming(name, name, exc):
        water.water_lifting_demonstrations(jax.random.key(0), n, **args)


def test_bad_key_and_load_name():
    with pytest.raises(TypeError, match="key"):
        water.water_lifting_demonstrations(42, 1)
    with pytest.raises(TypeError, match="key"):
        water.water_lifting_demonstrations(jax.random.split(jax.random.key(0), 2), 1)
    with pytest.raises(ValueError, match="load"):
        water.lift_stiffness("empty")
    with pytest.raises(ValueError, match="load"):
        water.lift_stiffness(-0.1)


def _collapsed_scores(d, ar_order=1, n_features=12, difference_basis=True):
    """The sampler's collapsed score ``log p(y, z, F)`` (:mod:`jaxskill.segment`, at :func:`segment`'s
    defaults) of the true labeling and of alternatives, on the demonstrations as the sampler sees them
    (``difference_basis=False``: with the lags themselves as regressors)."""
    import jax.numpy as jnp

    from jaxskill import segment as S
    from jaxskill.segment import model

    r = ar_order
    pre = S.preprocess(d.observations(), d.fs, lengths=np.asarray(d.lengths), ar_order=r)
    prior = S.mniw_prior(pre.data, pre.mask, ar_order=r, bias=True, k0=0.1, s0=0.75, random_walk=True, scaled=True)
    if difference_basis:
        prior, data, _ = model._prepare_in_difference_basis(pre, prior, r, True)
    else:
        data = model._prepare(pre, prior, r, True)
    cfg = model._SweepConfig(n_features, 1.0, 1.0, 50.0, 20, 3, 64, True)
    valid = np.asarray(data.valid)
    n, t = valid.shape
    # the true phase of every model step (step j predicts the sample at 20 Hz index j + r)
    src = np.round(np.arange(r, r + t) * d.fs / pre.fs).astype(int)
    ph = np.stack([np.asarray(d.phases)[i, np.minimum(src, int(d.lengths[i]) - 1)] for i in range(n)])
    truth = np.asarray(water.PHASE_PRIMITIVE)[ph]
    change = np.zeros_like(valid)
    change[:, 1:] = truth[:, 1:] != truth[:, :-1]
    near = change | np.roll(change, -1, axis=1)  # the step before and the step after every change
    third = np.array([name == "third" for name in d.loads])[:, None]
    demo = np.arange(n)[:, None]
    labelings = {"truth": truth, "five phases": ph, "reach and approach apart": np.where(ph == 2, 3, truth),
                 "lift and place apart": np.where(ph == 4, 3, truth),
                 "per-demonstration primitives": truth + 3 * demo, "per-load primitives": truth + 3 * third,
                 "lift and place split by load": np.where((truth == 2) & third, 3, truth),
                 "transport and lift merged": np.where(truth == 2, 0, truth),
                 "a transition feature": np.where(near, 3, truth), "one feature per demonstration": demo + 0 * truth}

    def score(z):
        nf = max(n_features, int(z.max()) + 1)
        zj = jnp.asarray(np.where(valid, z, 0), jnp.int32)
        f = jnp.asarray(np.stack([np.isin(np.arange(nf), z[i][valid[i]]) for i in range(n)]))
        post = model._posteriors(prior, data, zj, nf)
        return float(model._score(cfg._replace(n_features=nf), prior, post, f, zj, data.valid))

    return {name: score(z) for name, z in labelings.items()}


def test_true_labels_have_the_best_collapsed_score(seed_demos):
    # what the BP-AR-HMM maximizes: the generator's primitives are separate linear systems, so under the
    # seed's VAR(1) the truth (3 features, reach = approach) beats splitting, merging and per-demo
    # features, and a feature for the steps around the switches (see benchmarks/BENCHMARKS.md, water lifting)
    # segment's internals mix bool masks into float sums and broadcast ranks (as the sampler runs them)
    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        scores = _float64(lambda: _collapsed_scores(seed_demos))
    truth = scores.pop("truth")
    for name, value in scores.items():
        assert value < truth - 10.0, (name, value - truth)
    assert scores["per-demonstration primitives"] < truth - 500 and scores["transport and lift merged"] < truth - 500


def test_var2_scores_are_accurate_in_float32(seed_demos):
    # at VAR(2) the lags of these smooth demonstrations are nearly collinear (cond(K0) ~ 8e6); the sampler's
    # difference basis keeps every float32 score within 2.4 nats of float64 (the labelings differ by hundreds),
    # where the lags themselves were 2-29 nats off, NaN for one labeling, and gave the sampler's first sweeps
    # NaN scores and stuck chains (benchmarks/BENCHMARKS.md, platform facts)
    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        exact = _float64(lambda: _collapsed_scores(seed_demos, ar_order=2))
        lags = _float64(lambda: _collapsed_scores(seed_demos, ar_order=2, difference_basis=False))
        with float64(False):
            single = _collapsed_scores(seed_demos, ar_order=2)
    for name, value in exact.items():
        assert abs(lags[name] - value) < 1e-6 * abs(value), name
        assert abs(single[name] - value) < 3.0, (name, single[name] - value)
