"""The foundation's accuracy target at full size: 100 subjects x 3 activation levels x 3 trials x 30 s.

Slow (about 8 minutes on 2 cores): run with `make test-slow`. The reduced version in
test_identify.py runs in the default suite.
"""

import jax
import numpy as np
import pytest

from jaxskill.synth import human, protocols


@pytest.mark.slow
def test_population_identification_meets_targets():
    n = 100
    arms = human.sample_population(jax.random.PRNGKey(100), n)
    run = jax.jit(jax.vmap(lambda k, a: protocols.zhang2025_protocol(k, a)))
    keys = jax.random.split(jax.random.PRNGKey(101), n)
    # in chunks, to bound memory (each trial holds 30 s of 8-channel sEMG at 1 kHz)
    chunks = [run(keys[i:i + 10], jax.tree.map(lambda x, i=i: x[i:i + 10], arms)) for i in range(0, n, 10)]
    r = jax.tree.map(lambda *x: np.concatenate(x), *chunks)
    rel = lambda est, tru: np.abs(np.asarray(est) / np.asarray(tru) - 1)  # noqa: E731
    errors = {
        "K": np.median(rel(r.K.mean(2), r.true_K)),
        "B": np.median(rel(r.B.mean(2), r.true_B)),
        "M": np.median(rel(r.M.mean(2), r.true_M)),
        "T_K": np.median(rel(r.emg_map.T_K, r.true_T_K)),
        "K0": np.median(rel(r.emg_map.K0, r.true_K0)),
    }
    print("median relative errors over 100 subjects:", {k: f"{v:.2%}" for k, v in errors.items()})
    assert errors["K"] <= 0.02 and errors["B"] <= 0.05 and errors["M"] <= 0.15
    assert errors["T_K"] <= 0.05 and errors["K0"] <= 0.05
