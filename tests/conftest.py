from jaxskill._platform import use_fast_cpu_flags

use_fast_cpu_flags()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def x64():
    """Run a test in float64 (references are float64 numpy/scipy)."""
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def assert_close(a, b, rtol, atol=0.0):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


def quiet_subject():
    """The default subject without tremor, voluntary correction or activation jitter."""
    import equinox as eqx
    import jax.numpy as jnp

    from jaxskill import human

    return eqx.tree_at(lambda a: (a.reflex_gain, a.tremor_force, a.activation_jitter), human.default_subject(),
                       (jnp.array(0.0), jnp.array(0.0), jnp.array(0.0)))
