"""The estimator shipped in checkpoints/ loads and predicts the impedance of a subject it never saw."""

import jax
import numpy as np
import pytest

from jaxskill import human
from jaxskill.pinn import dataset as D
from jaxskill.pinn import training as T


@pytest.mark.slow  # makes a subject's windows (~1 min on 2 cores)
def test_pretrained_tcn_pinn_predicts_an_unseen_subject():
    model, state, norm, meta = T.load_pretrained()
    assert meta["architecture"] == "TCNPINN" and meta["config"]["lam_max"] == pytest.approx(0.4)
    assert meta["results"]["r2"][2] > 0.9  # its recorded held-out-subject K R^2
    subject = human.sample_population(jax.random.PRNGKey(123), 1, n_channels=7)
    ws = D.make_dataset(jax.random.PRNGKey(7), subject, D.Protocol(poses=(1,), reps_low=2, reps_high=2,
                                                                    reps_dynamic=1, duration=30.0, pulses=6),
                        progress=False)
    ws = ws.select(ws.qc)
    pred = T.predict(model, state, norm, ws.x)
    truth = ws.targets("true")
    assert pred.shape == truth.shape and np.all(pred > 0)
    # K: well inside the training median's error on this subject, and ordered with the co-contraction level
    err = np.abs(pred[:, 2] - truth[:, 2]).mean()
    const = np.abs(np.asarray(norm.median)[2] - truth[:, 2]).mean()
    assert err < 0.5 * const, (err, const)
    static = ~ws.dynamic
    assert pred[static & ws.high, 2].mean() > pred[static & ~ws.high, 2].mean()


def test_unknown_pretrained_name_is_named():
    with pytest.raises(FileNotFoundError, match="shipped: \\['tcn_pinn'\\]"):
        T.load_pretrained("no_such_estimator")
