"""Random variates for the sampler's sweeps, drawn from two pre-drawn blocks (:class:`_Stream`).

XLA:CPU compiles every PRNG call site separately, and a sweep with one call per draw took ~20 s to
compile; so a sweep draws all its uniforms and normals at two sites and hands them out in slices. Gamma
variates (:func:`_gamma`) are built from those slices without a while loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


class _Stream:
    """Uniform (0, 1) and standard normal variates handed out in slices of two pre-drawn blocks.

    XLA:CPU compiles a separate threefry kernel for every PRNG call site (~0.25 s each), so a sweep
    draws all its randomness at two sites; the block sizes come from a counting pass (:func:`_budget`,
    ``u is None``) over the same code, and running out raises at trace time. Code under ``vmap`` takes
    its own sub-stream per instance through :func:`_vmap_rand` (a slice taken inside ``vmap`` would be
    the same for every instance).
    """

    def __init__(self, u=None, n=None, dtype=None):
        self.u, self.n = u, n
        self.n_u = self.n_n = 0
        self.dtype = (jnp.result_type(float) if dtype is None else dtype) if u is None else u.dtype

    @classmethod
    def from_key(cls, key, n_u: int, n_n: int, dtype):
        ku, kn = jax.random.split(key)
        u = jax.random.uniform(ku, (n_u,), dtype, minval=jnp.finfo(dtype).tiny)
        return cls(u, jax.random.normal(kn, (n_n,), dtype))

    def _take(self, which: str, shape):
        shape = tuple(int(v) for v in shape)
        size = int(np.prod(shape))
        start = getattr(self, "n_" + which)
        setattr(self, "n_" + which, start + size)
        if self.u is None:
            return jnp.full(shape, 0.5, self.dtype)
        block = getattr(self, which)
        if start + size > block.shape[0]:
            raise RuntimeError("random stream exhausted: the counting pass and the sweep disagree.")
        return block[start : start + size].reshape(shape)

    def uniform(self, shape):
        return self._take("u", shape)

    def normal(self, shape):
        return self._take("n", shape)

    def gumbel(self, shape):
        return -jnp.log(-jnp.log(self.uniform(shape)))


def _spec(tree):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)), tree)


def _budget(fn, *args, dtype=None):
    """Uniform and normal counts that ``fn(stream, *args)`` consumes."""
    s = _Stream(dtype=dtype)
    jax.eval_shape(lambda *a: fn(s, *a), *_spec(args))
    return s.n_u, s.n_n


def _vmap_rand(rs: _Stream, fn, *args):
    """``vmap(fn)(*args)`` over the leading axis of every argument, each instance with its own variates."""
    n = jax.tree.leaves(args)[0].shape[0]
    one = jax.tree.map(lambda x: x[0], args)
    n_u, n_n = _budget(fn, *one, dtype=rs.dtype)
    u = rs.uniform((n, n_u))
    z = rs.normal((n, n_n))
    return jax.vmap(lambda ui, zi, *a: fn(_Stream(ui, zi), *a))(u, z, *args)


_N_TRY = 8


def _gamma(rs: _Stream, a):
    """``Gamma(a, 1)`` draws of the shape of ``a`` by Marsaglia and Tsang's method with ``_N_TRY``
    vectorized trials (no while loop). Each trial is accepted with probability >= 0.95 for the shape
    ``a + 1`` used when ``a < 1`` (``Gamma(a) = Gamma(a + 1) U^(1/a)``), so all eight fail with probability
    below 0.05^8 = 4e-11; the last proposal is then kept."""
    a = jnp.asarray(a)
    dt = a.dtype
    small = a < 1.0
    ab = jnp.where(small, a + 1.0, a)
    d = ab - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)
    x = rs.normal((_N_TRY,) + a.shape)
    v = (1.0 + c * x) ** 3
    log_u = jnp.log(rs.uniform((_N_TRY,) + a.shape))
    ok = (v > 0) & (log_u < 0.5 * x**2 + d - d * v + d * jnp.log(jnp.where(v > 0, v, 1.0)))
    first = jnp.where(jnp.any(ok, axis=0), jnp.argmax(ok, axis=0), _N_TRY - 1)
    g = d * jnp.take_along_axis(jnp.maximum(v, jnp.finfo(dt).tiny), first[None], 0)[0]
    u = rs.uniform(a.shape)
    # floored at the smallest normal number so that a tiny shape never yields an all-zero Dirichlet row
    return jnp.maximum(jnp.where(small, g * u ** (1.0 / jnp.where(small, a, 1.0)), g), jnp.finfo(dt).tiny)
