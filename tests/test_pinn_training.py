"""Srivastava's window dataset from synthetic subjects, training with early stopping, orbax checkpoints."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import checkpoint
from jaxskill.pinn import dataset as D
from jaxskill.pinn import models as pinn_models
from jaxskill.pinn import training as T
from jaxskill.synth import human, perturb, trials
from jaxskill.synth import pinn_windows as W

SMALL = W.Protocol(poses=(0,), reps_low=2, reps_high=1, reps_dynamic=1, duration=30.0, pulses=6)


@pytest.fixture(scope="module")
def windows():
    subjects = human.sample_population(jax.random.PRNGKey(0), 2, n_channels=7)
    return W.make_dataset(jax.random.PRNGKey(1), subjects, SMALL, progress=False)


def test_dataset_follows_the_protocol(windows):
    ws = windows
    assert len(ws) == 2 * (3 + 1) * 6 and ws.x.shape[1:] == (49, 37)
    assert np.isfinite(ws.x).all()
    np.testing.assert_array_equal(np.bincount(ws.subject), [24, 24])
    assert ws.high.sum() == 2 * 6 and ws.dynamic.sum() == 2 * 6
    assert set(ws.axis[ws.dynamic]) <= {1, 2}  # dynamic trials: pulses perpendicular to the motion along x
    assert (ws.pose[ws.dynamic] == -1).all() and (ws.pose[~ws.dynamic] == 0).all()
    # axis channels: the signed one-hot direction, constant over the window
    ax = ws.x[:, :, 22:25]
    np.testing.assert_array_equal(np.abs(ax[:, 0]).argmax(1), ws.axis)
    assert (ax == ax[:, :1]).all()
    # the projected force along the axis is the motion channels' force projected by the same direction
    f3 = ws.x[:, :, 34:37]
    np.testing.assert_allclose(np.einsum("ntd,nd->nt", f3, ax[:, 0]), ws.force, atol=1e-4)
    # co-contraction: high trials above the thesis's split at C = 0.1, and their K larger
    assert ws.cocontraction[ws.high].min() > 0.1 > ws.cocontraction[~ws.high].max()
    # ground truth is the subject's directional impedance at the onset, positive; the OLS estimate tracks it
    assert (ws.target_true > 0).all()
    arm = jax.tree.map(lambda a: a[0], human.sample_population(jax.random.PRNGKey(0), 2, n_channels=7))
    i = int(np.nonzero((ws.subject == 0) & ~ws.dynamic)[0][0])
    m, b, k = human.directional_impedance(
        human.endpoint_impedance(arm, jnp.asarray(human.POSES_SRIVASTAVA2025[0]), ws.cocontraction[i]))
    a = ws.axis[i]
    np.testing.assert_allclose(ws.target_true[i], [m[a], b[a], k[a]], rtol=0.02)  # the onset's small displacement
    ok = ws.qc
    assert ok.mean() > 0.8
    r = np.corrcoef(np.log(ws.target_ols[ok, 2]), np.log(ws.target_true[ok, 2]))[0, 1]
    assert r > 0.8, r
    assert np.median(np.abs(ws.target_ols[ok, 2] / ws.target_true[ok, 2] - 1)) < 0.4
    # the pulse frame: column 0 is the along-axis signal; the others the signed off-axis motion channels
    acc3, vel3, disp3 = D.pulse_frame(ws)
    for three, along in ((acc3, ws.acc), (vel3, ws.vel), (disp3, ws.disp)):
        np.testing.assert_allclose(three[..., 0], along, atol=1e-5)
    j = int(np.nonzero(ws.axis == 1)[0][0])
    sign = ws.x[j, 0, 23]
    np.testing.assert_allclose(disp3[j, :, 1:], sign * ws.x[j][:, [25, 27]], atol=1e-7)


def test_dynamic_trial_follows_the_path_and_keeps_the_physics():
    """Without pulses, tremor or noise the hand follows the path exactly; the force along the motion is
    what the robot's spring, damper and handle mass take, and the joint angles reach the path."""
    arm = human.default_subject(7)
    arm = dataclasses.replace(arm, tremor_force=jnp.asarray(0.0), activation_jitter=jnp.asarray(0.0))
    fs, n = 1000.0, 4000
    t = jnp.arange(n) / fs
    path = jnp.stack([0.05 * (1 - jnp.cos(2 * jnp.pi * t / 2.0)), 0 * t, 0 * t], 1)
    sched = perturb.force_pulse_schedule(jax.random.PRNGKey(0), n / fs, fs, magnitude=1e-9, lead_in=1.0)
    q = jnp.asarray(human.POSES_SRIVASTAVA2025[0])
    noise = trials.SensorNoise(force=0.0, force_offset=0.0, position=0.0)
    rec = trials.simulate_perturbation_trial(jax.random.PRNGKey(1), arm, q, 0.05, sched, path=path, noise=noise)
    np.testing.assert_allclose(rec.position, path, atol=1e-6)
    rig = trials.RobotRig()
    d_s = 2 * rig.damping_ratio * np.sqrt(rig.impedance_stiffness * rig.mass)
    v = np.gradient(np.asarray(path), 1 / fs, axis=0)
    a = np.gradient(v, 1 / fs, axis=0)
    want = -rig.impedance_stiffness * np.asarray(path) - d_s * v - rig.mass * a
    np.testing.assert_allclose(rec.force[50:-50], want[50:-50], atol=1e-3)
    fk = jax.vmap(lambda qq: human.forward_kinematics(arm, qq))(rec.joint_angles[::200])
    fk = fk - human.forward_kinematics(arm, q)
    np.testing.assert_allclose(fk, path[::200], atol=2e-4)
    # the closed-form slope of the impedance in c is the autodiff one
    d = human.impedance_slope(arm, q, 0.2)
    ref = jax.jacfwd(lambda c: human.endpoint_impedance(arm, q, c))(jnp.asarray(0.2))
    np.testing.assert_allclose(d.K, ref.K, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(d.B, ref.B, rtol=1e-4, atol=1e-4)


def test_dataset_round_trip_and_errors(windows, tmp_path):
    path = D.save(windows, tmp_path / "w.npz")
    back = D.load(path)
    for f in dataclasses.fields(D.WindowSet):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(windows, f.name))
    with pytest.raises(FileNotFoundError):
        D.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="too short"):
        W.Protocol(duration=20.0)
    with pytest.raises(ValueError, match="7 sEMG channels"):
        W.make_dataset(jax.random.PRNGKey(0), human.sample_population(jax.random.PRNGKey(0), 1), SMALL)
    with pytest.raises(ValueError, match="unknown channel group"):
        D.channel_indices(["emg", "eeg"])


def _split(ws):
    idx = np.random.default_rng(0).permutation(len(ws))
    return ws.select(idx[:36]), ws.select(idx[36:])


def test_fit_learns_checkpoints_and_resumes(windows, tmp_path):
    train, val = _split(windows)
    cfg = T.TrainConfig(kind="pinn", lam_max=0.4, batch_size=16, max_epochs=6, patience=6, warmup_epochs=2)
    full = T.fit(train, val, cfg, progress=False)
    h = full.history
    assert len(h["train_total"]) == 6 and full.epochs == 6
    assert h["train_data"][-1] < h["train_data"][0]  # the data loss falls (the total grows with lambda)
    assert h["lam"][0] < h["lam"][-1] == pytest.approx(0.4)  # cosine warm-up of lambda
    # interrupted after 3 epochs, then resumed: continues from the saved step, and ends where the full run did
    ckpt = tmp_path / "ckpt"
    part = T.fit(train, val, cfg, checkpoint_dir=ckpt, progress=False, max_epochs_this_call=3)
    assert part.epochs == 3 and checkpoint.latest_step(ckpt) == 2
    resumed = T.fit(train, val, cfg, checkpoint_dir=ckpt, progress=False)
    assert resumed.epochs == 6 and len(resumed.history["train_total"]) == 6
    np.testing.assert_allclose(resumed.history["val_total"], h["val_total"], rtol=1e-5)
    pred = T.predict(resumed.model, resumed.state, resumed.norm, val.x)
    np.testing.assert_allclose(pred, T.predict(full.model, full.state, full.norm, val.x), rtol=1e-5)
    # a checkpoint of another architecture is refused, naming what differs
    with pytest.raises(ValueError, match="refusing to resume .* config.kind: saved 'pinn', given 'mlp'"):
        T.fit(train, val, dataclasses.replace(cfg, kind="mlp"), checkpoint_dir=ckpt, progress=False)
    # the estimator round-trips bit-exactly through save / load
    T.save_estimator(tmp_path / "est", resumed, cfg)
    model, state, norm, meta = T.load_estimator(tmp_path / "est")
    np.testing.assert_array_equal(T.predict(model, state, norm, val.x), pred)
    assert meta["architecture"] == "TCNPINN"


@pytest.mark.slow  # two compilations of the full TCN-PINN step (~1-2 min on 2 cores)
def test_scanned_and_host_looped_epochs_agree(windows):
    """The epoch as one lax.scan (GPU default) and as a host loop over the jitted step (CPU default) run the
    same steps on the same batches with the same keys."""
    import equinox as eqx
    import optax

    from jaxskill.pinn.models import TCNPINN

    train, _ = _split(windows)
    norm = T.normalization(train, T.TrainConfig().channels, "true")
    data = T.batch_of(train, np.arange(len(train)), "true")
    order = jnp.asarray(np.random.default_rng(0).permutation(len(train))[:24].reshape(3, 8), jnp.int32)
    model = TCNPINN(jax.random.PRNGKey(0), n_channels=37)
    opt = optax.adam(1e-3)
    step = T.make_train_step(opt, lam_max=0.4, warmup_steps=2)
    outs = [T.make_epoch(step, scan=scan)(model, None, opt.init(eqx.filter(model, eqx.is_array)), norm, data, order,
                                          jnp.asarray(0, jnp.int32), jax.random.PRNGKey(1)) for scan in (True, False)]
    np.testing.assert_allclose(outs[0][3], outs[1][3], rtol=1e-5)
    # float32: the two programs round differently, and Adam turns a near-zero gradient's rounding into a
    # step of up to lr, so a rare weight may differ by a fraction of lr (CI saw 1 of 49152 off by 4e-5)
    for a, b in zip(jax.tree.leaves(eqx.filter(outs[0][0], eqx.is_array)),
                    jax.tree.leaves(eqx.filter(outs[1][0], eqx.is_array))):
        diff = np.abs(np.asarray(a) - np.asarray(b))
        assert np.mean(diff > 3e-5 + 1e-4 * np.abs(np.asarray(b))) < 1e-3 and diff.max() < 3 * 1e-3


def test_physics_params_stop_eq8_gradient_into_the_excluded_estimates(windows):
    """physics_params=("M", "K"): eq. 8 has the same value, but its gradient no longer reaches the D head,
    while it still reaches the M and K heads; the data loss reaches all three."""
    import equinox as eqx

    from jaxskill.pinn.models import TCNPINN

    train, _ = _split(windows)
    norm = T.normalization(train, T.TrainConfig().channels, "true")
    batch = T.batch_of(train, np.arange(16), "true")
    model = TCNPINN(jax.random.PRNGKey(0), n_channels=37)

    def grads(lam, params):
        f = lambda m: T.objective(m, None, norm, batch, jax.random.PRNGKey(1), lam, inference=True,  # noqa: E731
                                  physics_params=params)
        (total, (l_data, l_phys, _)), g = eqx.filter_value_and_grad(f, has_aux=True)(model)
        return float(l_phys), [float(jnp.abs(h.lin2.weight).sum()) for h in g.heads]

    phys_all, g_all = grads(1.0, ("M", "D", "K"))
    phys_mk, g_mk = grads(1.0, ("M", "K"))
    _, g_data = grads(0.0, ("M", "K"))
    assert phys_mk == pytest.approx(phys_all, rel=1e-6)
    # heads 0 / 1 / 2 are M / D / K: with lambda = 1 the D head gets the data gradient alone
    assert g_mk[1] == pytest.approx(g_data[1], rel=1e-5) and abs(g_all[1] - g_data[1]) > 1e-3 * g_data[1]
    for i in (0, 2):
        assert g_mk[i] == pytest.approx(g_all[i], rel=1e-5) and abs(g_mk[i] - g_data[i]) > 1e-3 * g_data[i]
    with pytest.raises(ValueError, match="physics_params must be a non-empty subset"):
        T.TrainConfig(physics_params=("M", "B"))
    with pytest.raises(ValueError, match="physics_params must be a non-empty subset"):
        T.TrainConfig(physics_params=())


def test_fit_mlp_and_ablation_inputs(windows):
    train, val = _split(windows)
    cfg = T.TrainConfig(kind="mlp", groups=("emg", "axis"), lam_max=0.0, batch_size=16, max_epochs=2)
    res = T.fit(train, val, cfg, progress=False)
    assert res.norm.channels == tuple(range(7)) + (22, 23, 24)
    m, pred = T.evaluate(res.model, res.state, res.norm, val, "true")
    assert pred.shape == (len(val), 3) and np.isfinite(np.asarray(m.r2)).all()
    # axis channels are left raw by the normalization
    np.testing.assert_array_equal(np.asarray(res.norm.mean)[-3:], 0.0)
    np.testing.assert_array_equal(np.asarray(res.norm.std)[-3:], 1.0)


def test_bad_training_input_is_named(windows):
    train, val = _split(windows)
    bad = dataclasses.replace(train, x=train.x.copy())
    bad.x[3, 5, 0] = np.nan
    with pytest.raises(ValueError, match=r"train.x has non-finite values .* \[3\]"):
        T.fit(bad, val, T.TrainConfig(batch_size=16, max_epochs=1), progress=False)
    short = eqx.tree_at(lambda w: w.x, train, train.x[:, :40])  # as if built by hand, past the annotation
    with pytest.raises(ValueError, match=r"\(N, 49, 37\)"):
        T.fit(short, val, T.TrainConfig(batch_size=16, max_epochs=1), progress=False)
    with pytest.raises(ValueError, match="fewer than one batch"):
        T.fit(train.select(np.arange(8)), val, T.TrainConfig(batch_size=16), progress=False)
    with pytest.raises(ValueError, match="targets"):
        T.TrainConfig(targets="measured")


def test_diverging_training_is_stopped_before_anything_is_saved(windows, tmp_path):
    train, val = _split(windows)
    cfg = T.TrainConfig(kind="mlp", groups=("emg", "axis"), lam_max=0.0, batch_size=16, max_epochs=2, lr=1e30)
    with pytest.raises(FloatingPointError, match="non-finite .* epoch 0.*nothing of this epoch was saved"):
        T.fit(train, val, cfg, checkpoint_dir=tmp_path / "ckpt", progress=False)
    assert checkpoint.latest_step(tmp_path / "ckpt") is None


def test_train_pinn_command_writes_a_resumable_estimator(windows, tmp_path, capsys):
    from jaxskill import cli

    path = D.save(windows, tmp_path / "w.npz")
    # (the row form of eq. 8, the one that beat lambda = 0 at full size; the axis form is the other tests')
    argv = ["train-pinn", str(tmp_path / "run"), "--windows", str(path), "--epochs", "2", "--batch-size", "16",
            "--physics", "row"]
    assert cli.main(argv) == 0
    first = (tmp_path / "run" / "metrics.json").read_text()
    model, state, norm, meta = T.load_estimator(tmp_path / "run" / "estimator")
    assert meta["architecture"] == "TCNPINN" and meta["config"]["max_epochs"] == 2
    assert meta["config"]["physics"] == "row"
    assert (tmp_path / "run" / "loss_curves.png").stat().st_size > 10_000
    assert "held-out windows" in capsys.readouterr().out
    # the same command again finds the finished run in its checkpoints and trains no further
    assert cli.main(argv) == 0
    assert (tmp_path / "run" / "metrics.json").read_text() == first
    assert checkpoint.latest_step(tmp_path / "run" / "checkpoints") == 1
    assert cli.main(["train-pinn", str(tmp_path / "x"), "--windows", str(tmp_path / "none.npz")]) == 2


def test_row_form_physics_is_consistent_with_the_true_impedance(windows):
    """With the subject's true 3x3 rows the row form of eq. 8 explains the measured force far better than the
    axis form explains it with the true diagonal: the axis form misses the off-axis motion's force, which is
    why it biases the estimate (benchmarks/BENCHMARKS.md, Accuracy runs)."""
    ws = windows.select(~windows.dynamic & windows.qc)
    subjects = human.sample_population(jax.random.PRNGKey(0), 2, n_channels=7)
    q = jnp.asarray(human.POSES_SRIVASTAVA2025[0])
    order = np.array([[0, 1, 2], [1, 0, 2], [2, 0, 1]])

    def rows(n):
        arm = jax.tree.map(lambda a: a[ws.subject[n]], subjects)
        imp = human.endpoint_impedance(arm, q, ws.cocontraction[n])
        o = order[ws.axis[n]]
        return np.stack([np.asarray(m)[o[0], o] for m in (imp.M, imp.B, imp.K)])  # (3 params, 3 axes)

    r = np.stack([rows(n) for n in range(len(ws))])
    acc3, vel3, disp3 = (jnp.asarray(a) for a in D.pulse_frame(ws))
    f = jnp.asarray(ws.force)
    f_scale = float(np.median(np.abs(ws.force)))
    row = float(pinn_models.physics_loss(jnp.asarray(r[:, :, 0]), acc3, vel3, disp3, f, f_scale,
                                         coupling=jnp.asarray(r[:, :, 1:])))
    axis = float(pinn_models.physics_loss(jnp.asarray(r[:, :, 0]), acc3[..., 0], vel3[..., 0], disp3[..., 0], f,
                                          f_scale))
    assert row < 0.3 * axis, (row, axis)
