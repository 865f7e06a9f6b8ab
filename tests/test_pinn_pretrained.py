"""The estimators shipped in jaxskill/pinn/pretrained/ load and predict the impedance of a subject they never saw."""

import jax
import numpy as np
import pytest

from jaxskill.pinn import training as T
from jaxskill.synth import human
from jaxskill.synth import pinn_windows as W


@pytest.fixture(scope="module")
def unseen_subject():
    """QC-passed windows of one subject outside every training population (~1 min on 2 cores)."""
    subject = human.sample_population(jax.random.PRNGKey(123), 1, n_channels=7)
    ws = W.make_dataset(jax.random.PRNGKey(7), subject, W.Protocol(poses=(1,), reps_low=2, reps_high=2,
                                                                    reps_dynamic=1, duration=30.0, pulses=6),
                        progress=False)
    return ws.select(ws.qc)


@pytest.mark.slow
@pytest.mark.parametrize("name, physics", [("tcn_pinn", "axis"), ("tcn_pinn_row", "row")])
def test_pretrained_tcn_pinn_predicts_an_unseen_subject(unseen_subject, name, physics):
    model, state, norm, meta = T.load_pretrained(name)
    assert meta["architecture"] == "TCNPINN" and meta["config"]["lam_max"] == pytest.approx(0.4)
    assert T.config_from_metadata(meta).physics == physics
    assert meta["results"]["r2"][2] > 0.9  # its recorded held-out-subject K R^2
    ws = unseen_subject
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
    with pytest.raises(FileNotFoundError, match="shipped: \\['tcn_pinn', 'tcn_pinn_row'\\]"):
        T.load_pretrained("no_such_estimator")
