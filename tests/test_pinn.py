"""TCN-MLP / TCN-PINN models, the losses of Srivastava 2025 eq. 5-8 and the metrics of eq. 9-11."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxskill import pinn


def _windows(key, n, c):
    return jax.random.normal(key, (n, pinn.WINDOW, c))


@pytest.mark.parametrize("kind,c", [("mlp", pinn.CHANNELS_MLP), ("pinn", pinn.CHANNELS_PINN)])
def test_models_shapes_positive_outputs_and_jit(kind, c):
    model, state = pinn.init(kind, jax.random.PRNGKey(0))
    x = _windows(jax.random.PRNGKey(1), 8, c)
    out, new_state = eqx.filter_jit(pinn.apply)(model, state, x, jax.random.PRNGKey(2))
    assert out.shape == (8, 3) and bool(jnp.all(out > 0)) and bool(jnp.all(jnp.isfinite(out)))
    # inference is deterministic (no dropout) and, for the BatchNorm model, uses the running statistics
    a, _ = pinn.apply(model, new_state, x, jax.random.PRNGKey(3), inference=True)
    b, _ = pinn.apply(model, new_state, x, jax.random.PRNGKey(4), inference=True)
    np.testing.assert_array_equal(a, b)
    single, _ = pinn.apply(model, new_state, x[:1], jax.random.PRNGKey(5), inference=True)
    np.testing.assert_allclose(single[0], a[0], rtol=1e-5, atol=1e-5)  # one window does not see the others


def test_causal_convolution_sees_only_the_past():
    conv = pinn.CausalConv(4, 5, 3, 4, key=jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (4, 30))
    y = conv(x)
    assert y.shape == (5, 30)
    t = 17
    x2 = x.at[:, t:].add(1.0)  # change the present and future of sample t
    y2 = conv(x2)
    np.testing.assert_allclose(y2[:, :t], y[:, :t], atol=1e-6)
    assert not np.allclose(y2[:, t], y[:, t])
    # the receptive field of one conv is (k - 1) d + 1 = 9 samples
    x3 = x.at[:, t - 9].add(1.0)
    np.testing.assert_allclose(conv(x3)[:, t], y[:, t], atol=1e-6)


def _np_causal_conv(h, w, d):
    """float64 numpy: ``y[b, t, o] = sum_j sum_c h[b, t - (k - 1 - j) d, c] w[o, c, j]``, zero before the window."""
    k = w.shape[-1]
    padded = np.concatenate([np.zeros((h.shape[0], (k - 1) * d, h.shape[2])), h], axis=1)
    return sum(padded[:, j * d:j * d + h.shape[1]] @ w[:, :, j].T for j in range(k))


@pytest.mark.parametrize("d", [1, 2, 4, 8])
def test_projected_convolution_equals_projecting_first(d):
    """The encoder's first convolution, run on the un-projected input with composed weights (the faster form),
    against a float64 numpy projection followed by the causal convolution; under jit, vmap and grad."""
    from jaxskill.pinn.models import _projected_conv

    k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(d), 4)
    conv = pinn.CausalConv(16, 12, 3, d, key=k1)
    proj_w = jax.random.normal(k2, (16, 5))
    proj_b = jax.random.normal(k3, (16,))  # a large bias: the taps before the window must not see it
    x = jax.random.normal(k4, (3, 2 * d + 11, 5))
    ref = _np_causal_conv(np.asarray(x, np.float64) @ np.asarray(proj_w, np.float64).T + np.asarray(proj_b),
                          np.asarray(conv.conv.weight, np.float64), d)
    out = jax.jit(_projected_conv)(x, proj_w, proj_b, conv)
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())
    stacked = jax.vmap(_projected_conv, in_axes=(0, None, None, None))(jnp.stack([x, -x]), proj_w, proj_b, conv)
    np.testing.assert_allclose(stacked[1], _projected_conv(-x, proj_w, proj_b, conv), rtol=1e-6, atol=1e-6)

    def loss(fn, p_w, p_b, c):
        return jnp.sum(jnp.sin(fn(x, p_w, p_b, c)))

    def project_first(x, p_w, p_b, c):
        return c.batched(x @ p_w.T + p_b, add_bias=False)

    grads = eqx.filter_grad(lambda args: loss(_projected_conv, *args))((proj_w, proj_b, conv))
    grads_ref = eqx.filter_grad(lambda args: loss(project_first, *args))((proj_w, proj_b, conv))
    for a, b in zip(jax.tree.leaves(grads), jax.tree.leaves(grads_ref)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(jnp.max(jnp.abs(b))))


def test_data_loss_matches_eq7_by_hand():
    pred = jnp.array([[1.0, 10.0, 300.0], [2.0, 30.0, 500.0]])
    target = jnp.array([[1.5, 20.0, 400.0], [1.5, 20.0, 400.0]])
    median = jnp.array([1.5, 20.0, 400.0])
    y, y_hat = np.asarray(pred) / np.asarray(median), np.asarray(target) / np.asarray(median)
    err = np.abs(y - y_hat)
    alpha = np.where(y < y_hat, 0.6, 0.4)
    per = np.mean(alpha * err / (np.abs(y_hat) + 1e-6) + 0.1 * err, axis=0)
    np.testing.assert_allclose(pinn.data_loss(pred, target, median), np.mean(per), rtol=1e-6)
    # the physical-unit reading of "inverse-median weights"
    w = (1 / np.asarray(median)) / np.sum(1 / np.asarray(median))
    np.testing.assert_allclose(pinn.data_loss(pred, target, median, weights=1 / median), np.sum(w * per), rtol=1e-6)
    # underestimation costs more than the same overestimation (tau = 0.6)
    lo = pinn.data_loss(target * 0.8, target, median)
    hi = pinn.data_loss(target * 1.2, target, median)
    assert float(lo) > float(hi)


def test_physics_loss_matches_eq8_by_hand():
    params = jnp.array([[1.0, 2.0, 3.0]])
    acc, vel, disp = jnp.array([[1.0, 0.0]]), jnp.array([[0.0, 1.0]]), jnp.array([[1.0, 1.0]])
    f_exact = jnp.array([[4.0, 5.0]])  # eq. 5: 1*1 + 2*0 + 3*1, 1*0 + 2*1 + 3*1
    np.testing.assert_allclose(pinn.reconstructed_force(params, acc, vel, disp), f_exact)
    assert float(pinn.physics_loss(params, acc, vel, disp, f_exact, 2.0)) == 0.0
    # w(t): |a|/mean|a| + |v|/mean|v| + |e|/mean|e| = [2+0+1, 0+2+1] = [3, 3] -> normalized [1, 1]
    loss = pinn.physics_loss(params, acc, vel, disp, f_exact + jnp.array([[1.0, -2.0]]), 2.0)
    np.testing.assert_allclose(loss, np.mean(np.array([0.5, -1.0]) ** 2 * np.array([1.0, 1.0])), rtol=1e-6)
    w = pinn.excitation_weights(jnp.array([[2.0, 0.0]]), jnp.array([[0.0, 0.0]]), jnp.array([[1.0, 1.0]]))
    np.testing.assert_allclose(w, np.array([[3.0, 1.0]]) / 2.0, rtol=1e-5)


def test_row_form_of_eq8_by_hand():
    """F_i = sum_j (M_ij a_j + D_ij v_j + K_ij e_j): the diagonal from params, the off-axis entries from
    coupling; with zero coupling it is the axis form on the first column."""
    params = jnp.array([[1.0, 2.0, 3.0]])
    coupling = jnp.array([[[0.5, -1.0], [0.0, 2.0], [10.0, 0.0]]])  # M_ij, M_ik; D_ij, D_ik; K_ij, K_ik
    acc = jnp.array([[[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]]])  # (B=1, T=2, 3): along, other, other
    vel = jnp.array([[[0.0, 0.0, 1.0], [1.0, 1.0, 0.0]]])
    disp = jnp.array([[[1.0, 0.1, 0.0], [1.0, 0.0, 0.0]]])
    # t0: M: 1*1 + 0.5*2 = 2; D: 2*1 (v_k=1) = 2; K: 3*1 + 10*0.1 = 4 -> 8
    # t1: M: -1*1 = -1; D: 2*1 + 0*1 = 2; K: 3 -> 4
    np.testing.assert_allclose(pinn.reconstructed_force(params, acc, vel, disp, coupling), [[8.0, 4.0]], rtol=1e-6)
    np.testing.assert_allclose(pinn.reconstructed_force(params, acc, vel, disp, jnp.zeros_like(coupling)),
                               pinn.reconstructed_force(params, acc[..., 0], vel[..., 0], disp[..., 0]))
    f = jnp.array([[8.0, 4.0]])
    assert float(pinn.physics_loss(params, acc, vel, disp, f, 1.0, coupling=coupling)) == 0.0
    # the weights come from the along-axis signals, as in the axis form
    np.testing.assert_allclose(pinn.physics_loss(params, acc, vel, disp, f + 1.0, 2.0, coupling=coupling),
                               jnp.mean(0.25 * pinn.excitation_weights(acc[..., 0], vel[..., 0], disp[..., 0])),
                               rtol=1e-6)
    g = jax.grad(lambda c: pinn.physics_loss(params, acc, vel, disp, f + 1.0, 2.0, coupling=c))(coupling)
    assert np.all(np.isfinite(g)) and np.abs(np.asarray(g)).sum() > 0


def test_coupling_outputs_leave_the_estimate_path_alone():
    x = jax.random.normal(jax.random.PRNGKey(0), (4, 49, 37))
    m = pinn.TCNPINN(jax.random.PRNGKey(1), coupling=True)
    diag, coup, _ = m.batched_full(x, None, key=jax.random.PRNGKey(2), inference=True)
    assert diag.shape == (4, 3) and coup.shape == (4, 3, 2) and bool(jnp.all(diag > 0))
    np.testing.assert_array_equal(pinn.apply(m, None, x, jax.random.PRNGKey(2), inference=True)[0], diag)
    one, _ = jax.jit(lambda w: m(w, None, key=jax.random.PRNGKey(2), inference=True))(x[1])
    np.testing.assert_allclose(one, diag[1], rtol=1e-5, atol=1e-6)
    assert pinn.TCNPINN(jax.random.PRNGKey(1)).batched_full(x, None, key=jax.random.PRNGKey(2))[1] is None


def test_cosine_warmup():
    lam = [float(pinn.physics_weight(s, 100)) for s in (0, 50, 100, 500)]
    np.testing.assert_allclose(lam, [0.0, 0.2, 0.4, 0.4], atol=1e-6)


def test_metrics_eq9_11():
    rng = np.random.default_rng(0)
    target = rng.uniform(1, 2, (50, 3))
    pred = target + rng.normal(0, 0.1, (50, 3))
    m = pinn.metrics(pred, target, np.median(target, axis=0))
    np.testing.assert_allclose(m.mae, np.mean(np.abs(pred - target), 0), rtol=1e-5)
    np.testing.assert_allclose(m.nmae, np.mean(np.abs(pred - target), 0) / np.median(target, 0), rtol=1e-5)
    r2 = 1 - np.sum((pred - target) ** 2, 0) / np.sum((target - target.mean(0)) ** 2, 0)
    np.testing.assert_allclose(m.r2, r2, rtol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        pinn.metrics(pred[:, :2], target[:, :2], [1.0, 1.0])


def test_bad_windows_are_named():
    model, state = pinn.init("pinn", jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"window must have shape \(49, 37\)"):
        pinn.apply(model, state, jnp.zeros((2, 40, 37)), jax.random.PRNGKey(1))
    with pytest.raises(ValueError, match=r"\(49, 37\)"):
        pinn.apply(model, state, jnp.zeros((2, 49, 25)), jax.random.PRNGKey(1))
    with pytest.raises(ValueError, match="kind"):
        pinn.init("lstm", jax.random.PRNGKey(0))


def test_pinn_loss_falls_on_a_tiny_dataset():
    """A hundred Adam steps on windows whose force obeys eq. 5 with window-specific M, D, K:
    the total loss (eq. 6) falls and the gradients stay finite."""
    key = jax.random.PRNGKey(0)
    n = 16
    k1, k2, k3 = jax.random.split(key, 3)
    true = jnp.stack([jax.random.uniform(k1, (n,), minval=0.8, maxval=1.6),
                      jax.random.uniform(k2, (n,), minval=10.0, maxval=40.0),
                      jax.random.uniform(k3, (n,), minval=150.0, maxval=600.0)], 1)
    t = jnp.arange(pinn.WINDOW) / 200.0
    disp = 0.01 * jnp.sin(2 * jnp.pi * 3 * t)[None] * jnp.ones((n, 1))
    vel, acc = jnp.gradient(disp, 1 / 200.0, axis=1), jnp.gradient(jnp.gradient(disp, 1 / 200.0, axis=1), 1 / 200.0,
                                                                   axis=1)
    force = pinn.reconstructed_force(true, acc, vel, disp)
    feats = jnp.stack([disp * 100, vel * 10, acc, force / 5.0], -1)  # (n, T, 4) informative channels
    x = jnp.concatenate([feats, jnp.zeros((n, pinn.WINDOW, pinn.CHANNELS_PINN - 4))], -1)
    median = jnp.median(true, 0)
    model, _ = pinn.init("pinn", jax.random.PRNGKey(1))
    opt = optax.adam(3e-3)
    opt_state = opt.init(eqx.filter(model, eqx.is_inexact_array))
    f_scale = jnp.median(jnp.abs(force))

    def loss_fn(m, k, lam):
        pred, _ = pinn.apply(m, None, x, k)
        return pinn.data_loss(pred, true, median) + lam * pinn.physics_loss(pred, acc, vel, disp, force, f_scale)

    @eqx.filter_jit
    def step(m, s, k, i):
        lam = pinn.physics_weight(i, 40)
        loss, g = eqx.filter_value_and_grad(loss_fn)(m, k, lam)
        updates, s = opt.update(g, s, eqx.filter(m, eqx.is_inexact_array))
        return eqx.apply_updates(m, updates), s, loss, g

    losses = []
    for i in range(100):
        model, opt_state, loss, g = step(model, opt_state, jax.random.fold_in(key, i), jnp.asarray(i))
        losses.append(float(loss))
    assert all(np.isfinite(losses))
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:5]), (losses[:5], losses[-20:])
    leaves = jax.tree.leaves(eqx.filter(g, eqx.is_inexact_array))
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in leaves)


def _reference_forward(model, state, x):
    """One window ``(49, C)`` at inference through the equinox layers themselves, channels first, as the
    models were first written (per-window ``Conv1d`` with its left padding, ``GroupNorm`` / ``BatchNorm``)."""
    from jaxskill.pinn.models import TCNMLP

    enc = model.encoder
    act = jax.nn.relu if enc.act_name == "relu" else jax.nn.silu
    h = enc.proj(x.T)
    for blk in enc.blocks:
        r = h
        for conv, norm in ((blk.conv1, blk.norm1), (blk.conv2, blk.norm2)):
            r = conv.conv(r)
            r = norm(r, state, inference=True)[0] if blk.norm == "batch" else norm(r)
            r = act(r)
        h = h + r
    h = jnp.mean(h, axis=1)
    heads = (model.head,) if isinstance(model, TCNMLP) else model.heads
    out = jnp.concatenate([hd.lin2(act(hd.lin1(h))) for hd in heads])
    return jax.nn.softplus(out)


@pytest.mark.parametrize("kind,c", [("mlp", pinn.CHANNELS_MLP), ("pinn", pinn.CHANNELS_PINN)])
def test_batched_forward_matches_per_window_reference(kind, c):
    model, state = pinn.init(kind, jax.random.PRNGKey(0))
    # non-trivial weights everywhere (norm affine parameters included)
    params, static = eqx.partition(model, eqx.is_inexact_array)
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.PRNGKey(7), len(leaves))
    leaves = [v + 0.1 * jax.random.normal(k, v.shape, v.dtype) for v, k in zip(leaves, keys)]
    model = eqx.combine(jax.tree.unflatten(treedef, leaves), static)
    x = 2.0 * _windows(jax.random.PRNGKey(1), 6, c) + 0.5
    if state is not None:  # running statistics away from their initial values
        _, state = pinn.apply(model, state, x, jax.random.PRNGKey(2))
    batched, _ = pinn.apply(model, state, x, jax.random.PRNGKey(3), inference=True)
    ref = jnp.stack([_reference_forward(model, state, w) for w in x])
    np.testing.assert_allclose(batched, ref, rtol=1e-5, atol=1e-7)
    # a window alone (the single-window __call__ and a batch of one) gives the same output as in the batch
    alone, _ = model(x[2], state, key=jax.random.PRNGKey(4), inference=True)
    np.testing.assert_allclose(alone, batched[2], rtol=1e-5, atol=1e-7)
    mixed = x.at[3:].set(-x[3:] * 3.0)
    np.testing.assert_allclose(pinn.apply(model, state, mixed, jax.random.PRNGKey(5), inference=True)[0][:3],
                               batched[:3], rtol=1e-5, atol=1e-7)
    if state is None:  # and the gradients (GroupNorm's hand-written backward against autodiff of equinox's layer)
        weights = jnp.asarray([1.0, -0.5, 0.01])

        def batched_loss(m):
            return jnp.sum(pinn.apply(m, None, x, jax.random.PRNGKey(3), inference=True)[0] * weights)

        def reference_loss(m):
            return jnp.sum(jnp.stack([_reference_forward(m, None, w) for w in x]) * weights)

        g, g_ref = eqx.filter_grad(batched_loss)(model), eqx.filter_grad(reference_loss)(model)
        for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g_ref)):
            np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-4 * float(jnp.max(jnp.abs(b))))


def test_batchnorm_training_matches_vmapped_single_window_calls():
    """The MLP's BatchNorm in training: the batched forward equals the single-window ``__call__`` vmapped with
    ``axis_name="batch"`` (dropout switched off so both are deterministic), outputs and running statistics."""
    model, state = pinn.init("mlp", jax.random.PRNGKey(0))
    model = eqx.tree_at(lambda m: [b.dropout for b in m.encoder.blocks] + [m.head.dropout], model,
                        [eqx.nn.Dropout(0.0)] * 6)
    x = _windows(jax.random.PRNGKey(1), 8, pinn.CHANNELS_MLP)
    clone = jax.tree.unflatten(jax.tree.structure(state), jax.tree.leaves(state))
    a, sa = pinn.apply(model, state, x, jax.random.PRNGKey(2))
    fn = lambda w, k: model(w, clone, key=k)  # noqa: E731
    b, sb = jax.vmap(fn, out_axes=(0, None), axis_name="batch")(x, jax.random.split(jax.random.PRNGKey(2), 8))
    np.testing.assert_allclose(a, b, rtol=1e-6)
    for u, v in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        np.testing.assert_allclose(u, v, rtol=1e-5, atol=1e-7)


def test_batchnorm_trains_on_batch_statistics_like_pytorch():
    """Training normalizes with the batch's own statistics (PyTorch's BatchNorm1d, the thesis's layer), and the
    running statistics move by momentum 0.1 towards them; inference uses the running ones."""
    from jaxskill.pinn.models import _batch_norm

    layer, state = eqx.nn.make_with_state(eqx.nn.BatchNorm)(5, axis_name="batch", mode="ema", momentum=0.9)
    layer = eqx.tree_at(lambda m: (m.weight, m.bias), layer, (jnp.arange(1.0, 6.0), jnp.linspace(-1.0, 1.0, 5)))
    rng = np.random.default_rng(0)
    first = jnp.asarray(rng.normal(3.0, 2.0, (4, 7, 5)))
    _, state = _batch_norm(layer, first, state, False, None)  # the first batch sets the running statistics
    h = rng.normal(-1.0, 0.5, (6, 7, 5))
    out, state = _batch_norm(layer, jnp.asarray(h), state, False, None)
    mu, var = h.mean(axis=(0, 1)), h.var(axis=(0, 1))
    np.testing.assert_allclose(out, (h - mu) / np.sqrt(var + 1e-5) * np.arange(1, 6) + np.linspace(-1, 1, 5),
                               rtol=1e-5, atol=1e-5)
    f = np.asarray(first)
    run_mu, run_var = 0.9 * f.mean(axis=(0, 1)) + 0.1 * mu, 0.9 * f.var(axis=(0, 1)) + 0.1 * var
    np.testing.assert_allclose(state.get(layer.ema_state_index)[0], run_mu, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(state.get(layer.ema_state_index)[1], run_var, rtol=1e-5, atol=1e-5)
    inf, _ = _batch_norm(layer, jnp.asarray(h), state, True, None)
    np.testing.assert_allclose(inf, (h - run_mu) / np.sqrt(run_var + 1e-5) * np.arange(1, 6) + np.linspace(-1, 1, 5),
                               rtol=1e-5, atol=1e-5)


def test_dropout_rates_and_independence():
    from jaxskill.pinn.models import _Dropout

    h = jnp.ones((64, 49, 128))
    drop = _Dropout(jax.random.PRNGKey(0), inference=False)
    a, b = drop(h, 0.1), drop(h, 0.1)
    heads = drop(jnp.ones((4096, 128)), 0.2)
    assert abs(float(jnp.mean(a == 0)) - 0.1) < 0.003 and abs(float(jnp.mean(heads == 0)) - 0.2) < 0.005
    np.testing.assert_allclose(jnp.max(a), 1 / 0.9)  # kept units scaled by 1 / (1 - p)
    assert bool(jnp.any(a[0] != a[1])) and bool(jnp.any(a != b))  # per window and per layer
    za, zb = (a == 0).astype(float).ravel(), (b == 0).astype(float).ravel()
    assert abs(float(jnp.corrcoef(za, zb)[0, 1])) < 0.01 and abs(float(jnp.corrcoef(za[:-1], za[1:])[0, 1])) < 0.01
    again = _Dropout(jax.random.PRNGKey(0), inference=False)(h, 0.1)
    np.testing.assert_array_equal(again, a)  # a function of the key
    other = _Dropout(jax.random.PRNGKey(1), inference=False)(h, 0.1)
    assert bool(jnp.any(other != a))
    np.testing.assert_array_equal(_Dropout(jax.random.PRNGKey(0), inference=True)(h, 0.1), h)
    # in a model: training outputs differ from inference, and per key
    model, _ = pinn.init("pinn", jax.random.PRNGKey(0))
    x = _windows(jax.random.PRNGKey(1), 4, pinn.CHANNELS_PINN)
    t1, t2 = (pinn.apply(model, None, x, jax.random.PRNGKey(k))[0] for k in (2, 3))
    assert not np.allclose(t1, t2) and not np.allclose(t1, pinn.apply(model, None, x, jax.random.PRNGKey(2),
                                                                      inference=True)[0])
