import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import float64

from jaxskill import skills
from jaxskill.paths import waypoint_path
from jaxskill.synth import water


@pytest.fixture(autouse=True)
def _strict(x64):
    # strict dtypes; rank promotion stays allowed: jaxskill.dmp broadcasts (D,) against (T, D)
    with jax.numpy_dtype_promotion("strict"):
        yield


@pytest.fixture(scope="module")
def lift():
    """The adaptive-skills paper's pipeline on the ground truth: six half-bottle demonstrations aligned by their true
    warps, the mean encoded segment by segment; and the full-bottle truth for Fig. 7(a)."""
    with float64():
        demos = water.water_lifting_demonstrations(jax.random.key(0), 6, load="half")
        mean = np.asarray(demos.aligned()).mean(0)
        bounds = skills.boundaries_on_axis(demos.warps, demos.segment_boundaries())
        skill = skills.build(mean, bounds, demos.dt, smooth=3.0)
        full = water.water_lifting_demonstrations(jax.random.key(0), 6, load="full")
        full_mean = np.asarray(full.aligned()).mean(0)
        return dict(demos=demos, mean=mean, bounds=bounds, skill=skill, full_mean=full_mean,
                    repro=skills.reproduce(skill))


def test_boundaries_on_axis_recover_the_canonical_segments(lift):
    np.testing.assert_array_equal(lift["bounds"], lift["demos"].canonical_segment_boundaries())
    assert lift["bounds"].tolist() == [0, 150, 250, 400, 651]


def test_segments_reproduce_the_aligned_mean(lift):
    skill, mean, b, p = lift["skill"], lift["mean"], lift["bounds"], lift["repro"]
    assert skill.n_segments == 4 and skill.n_channels == 8 and skill.length == mean.shape[0]
    assert p.x.shape == mean.shape and p.xd.shape == mean.shape and p.gap.shape == (4, 8)
    # stiffness: the flat reach and approach fall back to park, the grip's step (pick) and the lift keep
    # the adaptive-skills paper's eq. 10
    assert skill.formulations == (("park", "park"), ("park", "ijspeert"), ("park", "park"), ("park", "ijspeert"))
    rng = np.ptp(mean, axis=0)
    err = np.abs(np.asarray(p.x) - mean) / rng
    for k in range(4):
        seg = err[b[k]:b[k + 1] + 1]
        assert seg.max() < 0.02, (k, seg.max(axis=0))
        assert np.sqrt(np.mean(seg**2)) < 0.005
    assert np.all(np.abs(np.asarray(p.gap)) < 3e-3 * rng)  # the closed DMP end gaps are small
    # the whole profile starts at the demonstrated start and every segment ends at its goal
    goals = np.asarray(skills.segment_goals(skill))
    np.testing.assert_allclose(np.asarray(p.x)[b[1:-1]], goals[:-1], atol=1e-12)
    np.testing.assert_allclose(np.asarray(p.x)[-1], goals[-1], atol=1e-12)


def _continuity(x, xd, b, step, vmax):
    # (the demonstrations' aligned mean still moves at 13-15 % of its peak speed at the boundaries; each
    # segment's DMP ends at its goal, nearly at rest)
    for k in b[1:-1]:
        assert np.all(np.abs(x[k + 1] - x[k]) <= 1.5 * step)  # no jump in value
        assert np.all(np.abs(xd[k]) <= 0.1 * vmax)  # the left segment ends (nearly) at rest ...
        assert np.all(np.abs(xd[k + 1] - xd[k]) <= 0.1 * vmax)  # ... and the right one starts from rest


def _unchanged(a, b):
    """Equal to rounding: the untouched segments are the same computation, though not always the same compiled
    program (XLA may fuse the two rollouts differently; 1e-17 apart was seen at -O0)."""
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("segment", [0, 1, 2, 3])
def test_generalize_changes_only_the_segment_and_the_next_start(lift, segment):
    skill, b, p = lift["skill"], lift["bounds"], lift["repro"]
    goals = np.asarray(skills.segment_goals(skill))
    new = goals[segment] + np.r_[0.05 * np.ones(7), 0.1]
    q = skills.generalize(skill, segment, new)
    x, x0 = np.asarray(q.x), np.asarray(p.x)
    _unchanged(x[:b[segment] + 1], x0[:b[segment] + 1])
    if segment + 2 < len(b):
        _unchanged(x[b[segment + 2]:], x0[b[segment + 2]:])
    end = b[segment + 1] if segment + 1 < skill.n_segments else b[-1] - 1
    np.testing.assert_allclose(x[end], new, atol=1e-12)
    assert np.all(np.abs(x[end] - x0[end]) > 0.04)
    step = np.abs(np.diff(lift["mean"], axis=0)).max(axis=0)
    # (at rest relative to the generalized profile's own speed: eq. 10 scales a segment with its new span)
    _continuity(x, np.asarray(q.xd), b, step, np.abs(np.asarray(q.xd)).max(axis=0))


def test_continuity_of_the_reproduction(lift):
    p, b = lift["repro"], lift["bounds"]
    step = np.abs(np.diff(lift["mean"], axis=0)).max(axis=0)
    _continuity(np.asarray(p.x), np.asarray(p.xd), b, step, np.abs(np.asarray(p.xd)).max(axis=0))
    # velocities agree with the positions' finite differences
    fd = np.gradient(np.asarray(p.x), lift["demos"].dt, axis=0)
    assert np.abs(fd - np.asarray(p.xd))[1:-1].max() < 0.05 * np.abs(np.asarray(p.xd)).max()


def test_fig7a_full_bottle_keeps_the_first_two_steps_low(lift):
    # the adaptive-skills paper Fig. 7(a): generalize the goal of the third sequence (the approach), i.e. the start of
    # the
    # fourth (lift and place), so the lift reaches a full bottle's stiffness
    skill, b, p, truth = lift["skill"], lift["bounds"], lift["repro"], lift["full_mean"]
    target = water.lift_stiffness("full")
    goal = skills.goal_for_peak(skill, 2, target, channel=7)
    q = skills.generalize(skill, 2, np.asarray(goal).reshape(1), channels=[7])
    x, x0 = np.asarray(q.x), np.asarray(p.x)
    assert x[b[3]:, 7].max() == pytest.approx(target, abs=1e-9)
    _unchanged(x[:, :7], x0[:, :7])  # the motion as demonstrated
    _unchanged(x[:b[2] + 1], x0[:b[2] + 1])  # reach and pick untouched ...
    # ... so they stay far more compliant than a full-bottle demonstration's (which grips for the payload)
    assert x[:b[2] + 1, 7].max() < 0.6 * truth[:b[2] + 1, 7].max()
    # the lift reaches what a full-bottle demonstration shows, which the half-bottle skill does not
    assert abs(x[b[3]:, 7].max() - truth[b[3]:, 7].max()) < 0.03
    assert truth[b[3]:, 7].max() - x0[b[3]:, 7].max() > 0.15
    # three goals (Fig. 7(a)'s three planned profiles): higher goal, higher lift plateau
    g = np.asarray(skills.segment_goals(skill))[2, 7]
    peaks = [np.asarray(skills.generalize(skill, 2, jnp.array([g * f]), channels=[7]).x)[b[3]:, 7].max()
             for f in (1.2, 1.4, 1.6)]
    assert peaks[0] < peaks[1] < peaks[2]


def test_jit_vmap_and_grad_wrt_goal(lift):
    skill, b = lift["skill"], lift["bounds"]
    # goals and reference math in numpy: eager jnp operations (and indexing) would each compile a program
    g = np.asarray(skills.segment_goals(skill))[2]
    eager = skills.generalize(skill, 2, g + 0.02)
    jitted = jax.jit(lambda goal: skills.generalize(skill, 2, goal))(g + 0.02)
    np.testing.assert_allclose(jitted.x, eager.x, rtol=1e-12, atol=1e-12)
    batch = g[None, :] + np.linspace(-0.05, 0.05, 3)[:, None]
    out = jax.vmap(lambda goal: skills.generalize(skill, 2, goal))(batch)
    assert out.x.shape == (3, skill.length, 8) and out.gap.shape == (3, 4, 8)
    np.testing.assert_allclose(np.asarray(out.x)[2], skills.generalize(skill, 2, batch[2]).x, rtol=1e-10,
                               atol=1e-12)
    # vmap over the stiffness goal alone, as in Fig. 7(a) (under jit: the indexing joins the program)
    ks = jax.jit(jax.vmap(lambda k: skills.generalize(skill, 2, k[None], channels=[7]).x[:, 7]))(
        np.array([0.5, 0.6, 0.7]))
    assert ks.shape == (3, skill.length)

    def loss(goal):
        x = skills.generalize(skill, 2, goal).x
        return jnp.sum(x[b[2]:, :] ** 2) * 1e-3

    grad = jax.grad(loss)(g)
    assert np.all(np.isfinite(grad)) and np.all(np.abs(grad) > 0)
    eps = 1e-5
    grad = np.asarray(grad)
    for c in (0, 3, 7):
        e = np.zeros(8)
        e[c] = eps
        fd = (float(loss(g + e)) - float(loss(g - e))) / (2 * eps)
        assert float(grad[c]) == pytest.approx(fd, rel=1e-6)
    # d goal / d peak of the closed form, against finite differences
    dpk = jax.grad(lambda pk: skills.goal_for_peak(skill, 2, pk, channel=7))(0.8)
    fd = (float(skills.goal_for_peak(skill, 2, 0.8 + eps, channel=7))
          - float(skills.goal_for_peak(skill, 2, 0.8 - eps, channel=7))) / (2 * eps)
    assert float(dpk) == pytest.approx(fd, rel=1e-6)


def test_small_motion_only_skill_and_start_change():
    # two channels through three waypoints, no stiffness group (every channel is motion)
    path = np.asarray(waypoint_path(np.array([[0.0, 0.0], [0.3, 0.1], [0.35, 0.4], [0.0, 0.2]]),
                                    (0.5, 0.4, 0.6), 0.01))
    b = np.array([0, 50, 90, path.shape[0]])
    skill = skills.build(path, b, 0.01, n_stiffness=0, n_basis=20)
    assert skill.groups == ((0, 2),) and skill.formulations == (("park",),) * 3
    p = skills.reproduce(skill)
    assert np.abs(np.asarray(p.x) - path).max() < 5e-3
    moved = skills.reproduce(skill, start=np.array([0.05, -0.05]))
    moved_x, p_x = np.asarray(moved.x), np.asarray(p.x)  # (indexing JAX arrays compiles)
    np.testing.assert_allclose(moved_x[0], [0.05, -0.05])
    np.testing.assert_array_equal(moved_x[b[1]:], p_x[b[1]:])  # only the first segment moves
    # the ijspeert form everywhere, where every segment's start and goal differ
    ij = skills.build(path, b, 0.01, n_stiffness=2, n_basis=20, stiffness_formulation="ijspeert", min_span=0.0)
    assert ij.formulations == (("ijspeert",),) * 3


def test_bad_input_names_the_argument(lift):
    skill, mean = lift["skill"], lift["mean"]
    n = mean.shape[0]
    good = np.array([0, 150, 250, 400, n])
    cases = [
        (lambda: skills.build(mean[:, 0], good, 0.01), ValueError, "trajectory"),
        (lambda: skills.build(mean, np.array([1, 150, 250, 400, n]), 0.01), ValueError, "boundaries"),
        (lambda: skills.build(mean, np.array([0, 150, 250, 400, n - 1]), 0.01), ValueError, "boundaries"),
        (lambda: skills.build(mean, np.array([0, 250, 150, 400, n]), 0.01), ValueError, "boundaries"),
        (lambda: skills.build(mean, np.array([0.0, 150.0, n]), 0.01), ValueError, "boundaries"),
        (lambda: skills.build(mean, np.array([0, 10, n]), 0.01), ValueError, "n_basis"),
        (lambda: skills.build(mean, good, -0.01), ValueError, "dt"),
        (lambda: skills.build(mean, good, 0.01, n_stiffness=9), ValueError, "n_stiffness"),
        (lambda: skills.build(mean, good, 0.01, motion_formulation="spline"), ValueError, "motion_formulation"),
        (lambda: skills.build(mean, good, 0.01, smooth=-1.0), ValueError, "smooth"),
        (lambda: skills.build(np.where(np.arange(n)[:, None] == 3, np.nan, mean), good, 0.01), ValueError,
         "trajectory"),
        (lambda: skills.generalize(skill, 4, np.zeros(8)), ValueError, "segment"),
        (lambda: skills.generalize(skill, 1.0, np.zeros(8)), TypeError, "segment"),  # pyright: ignore[reportArgumentType]
        (lambda: skills.generalize(skill, 1, np.zeros(7)), ValueError, "goal"),
        (lambda: skills.generalize(skill, 1, np.zeros(2), channels=[7, -1]), ValueError, "channels"),
        (lambda: skills.generalize(skill, 1, np.zeros(1), channels=[8]), ValueError, "channels"),
        (lambda: skills.reproduce(skill, goals=np.zeros((3, 8))), ValueError, "goals"),
        (lambda: skills.reproduce(skill, start=np.zeros(3)), ValueError, "start"),
        (lambda: skills.goal_for_peak(skill, 3, 1.0), ValueError, "segment"),
        (lambda: skills.goal_for_peak(skill, 2, np.ones(2)), ValueError, "peak"),
        (lambda: skills.boundaries_on_axis(np.zeros((2, 10)), np.zeros((3, 4), int)), ValueError, "boundaries"),
        (lambda: skills.boundaries_on_axis(np.zeros(10), np.zeros((1, 4), int)), ValueError, "warps"),
    ]
    for fn, exc, name in cases:
        with pytest.raises(exc, match=name):
            fn()
