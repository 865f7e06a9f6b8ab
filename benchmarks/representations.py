"""DMP, GMM and GMR throughput against the libraries a user would pick, in one run.

* DMP: fit + rollout of B 3-D demonstrations (1000 steps, 50 basis functions): jaxskill (one batched fit
  and one batched RK4 rollout, float32, jit) vs movement_primitives' `DMP.imitate` + `open_loop` in a
  Python loop. The loop is timed on `--mp-demos` demonstrations and scaled per demonstration (the full
  10,000 would take minutes); target >= 100x.
* GMM EM on 10,000 x 4 (5 components, 100 iterations): jaxskill vs gmr's `GMM.from_samples`;
  target >= 5x.
* GMR on 10,000 query points: jaxskill vs gmr's `GMM.predict`; target >= 5x.

Threads: XLA uses every core it sees; numpy/BLAS in the references as well (both libraries are
mostly single-threaded Python here). `--threads 1` restricts the process to one core (CPU affinity, which
sizes XLA's thread pool) and BLAS to one thread, for a like-for-like comparison. Prints one table and,
with --json, writes the figures.

    python benchmarks/representations.py [--demos 10000] [--mp-demos 50] [--threads N] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any


def _pin_threads(n):
    """Restrict this process (XLA's thread pool sizes itself from the CPU affinity) and BLAS to n cores."""
    if n:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = str(n)
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:n]))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--demos", type=int, default=10_000)
    p.add_argument("--mp-demos", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="pin XLA and BLAS to N threads (0: all)")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    _pin_threads(args.threads)

    from jaxskill.platform import use_fast_cpu_flags

    use_fast_cpu_flags()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import dmp, gmm

    def median_time(fn, repeats):
        jax.block_until_ready(fn())  # warm-up / compile
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    results: dict[str, Any] = {"device": str(jax.devices()[0]), "backend": jax.default_backend()}
    rng = np.random.default_rng(0)
    n_steps, dt = 1000, 0.001
    t = np.linspace(0, 1, n_steps)
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    demos = (mj[None, :, None] * rng.uniform(0.5, 1.5, (args.demos, 1, 3))
             + 0.2 * np.sin(np.pi * t)[None, :, None] ** 2 * rng.normal(size=(args.demos, 1, 3)))
    demos_j = jnp.asarray(demos, jnp.float32)

    @jax.jit
    def fit_rollout(y):
        m = dmp.fit(y, dt, n_basis=50, formulation="movement_primitives")
        return dmp.rollout(m, n_steps, dt)[0]

    t_jax = median_time(lambda: fit_rollout(demos_j), args.repeats)
    results["dmp_jax_s"] = t_jax
    results["dmp_demo_channels_per_s"] = args.demos * 3 / t_jax
    try:
        from movement_primitives.dmp import DMP as MPDMP

        T = np.arange(n_steps) * dt
        t0 = time.perf_counter()
        for i in range(args.mp_demos):
            ref = MPDMP(n_dims=3, execution_time=T[-1], dt=dt, n_weights_per_dim=50)
            ref.imitate(T, demos[i])
            ref.open_loop()
        per_demo = (time.perf_counter() - t0) / args.mp_demos
        results["dmp_mp_s_scaled"] = per_demo * args.demos
        results["dmp_ratio"] = per_demo * args.demos / t_jax
    except ImportError:
        print("movement_primitives not installed: DMP reference skipped", file=sys.stderr)

    # GMM EM and GMR
    means = rng.normal(scale=3, size=(5, 4))
    z = rng.integers(0, 5, 10_000)
    x = means[z] + rng.normal(size=(10_000, 4))
    xj = jnp.asarray(x, jnp.float32)
    em = jax.jit(lambda d: gmm.fit_gmm(jax.random.PRNGKey(0), d, 5, n_iter=100, tol=0.0)[0])
    results["gmm_jax_s"] = median_time(lambda: em(xj), args.repeats)
    fitted = em(xj)
    q = jnp.asarray(rng.normal(scale=3, size=(10_000, 1)), jnp.float32)
    reg = jax.jit(lambda qq: gmm.gmr(fitted, qq, [0], [1, 2, 3])[0])
    results["gmr_jax_s"] = median_time(lambda: reg(q), args.repeats)
    try:
        from gmr import GMM as RefGMM

        ts = []
        for _ in range(max(1, args.repeats - 1)):
            ref = RefGMM(5, random_state=0)
            t0 = time.perf_counter()
            ref.from_samples(x, n_iter=100)
            ts.append(time.perf_counter() - t0)
        results["gmm_ref_s"] = statistics.median(ts)
        ref = RefGMM(5, priors=np.asarray(fitted.weights, float), means=np.asarray(fitted.means, float),
                     covariances=np.asarray(fitted.covariances, float))
        ts = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            ref.predict(np.array([0]), np.asarray(q, float))
            ts.append(time.perf_counter() - t0)
        results["gmr_ref_s"] = statistics.median(ts)
        results["gmm_ratio"] = results["gmm_ref_s"] / results["gmm_jax_s"]
        results["gmr_ratio"] = results["gmr_ref_s"] / results["gmr_jax_s"]
    except ImportError:
        print("gmr not installed: GMM/GMR references skipped", file=sys.stderr)

    print(f"device: {results['device']}  threads: {args.threads or 'all'}")
    print(f"DMP fit+rollout, {args.demos} x 3-D x {n_steps} steps: jax {t_jax:.3f} s "
          f"({results['dmp_demo_channels_per_s']:.3g} demo-channels/s)", end="")
    if "dmp_ratio" in results:
        print(f", movement_primitives {results['dmp_mp_s_scaled']:.1f} s (from {args.mp_demos} demos) "
              f"-> {results['dmp_ratio']:.0f}x (target >= 100x)")
    else:
        print()
    ref_em = (f", gmr {results['gmm_ref_s']:.3f} s -> {results['gmm_ratio']:.1f}x (target >= 5x)"
              if "gmm_ratio" in results else "")
    ref_r = (f", gmr {results['gmr_ref_s'] * 1e3:.2f} ms -> {results['gmr_ratio']:.1f}x (target >= 5x)"
             if "gmr_ratio" in results else "")
    print(f"GMM EM 10000x4, K=5, 100 it: jax {results['gmm_jax_s']:.3f} s{ref_em}")
    print(f"GMR 10000 points: jax {results['gmr_jax_s'] * 1e3:.2f} ms{ref_r}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return results


if __name__ == "__main__":
    main()
