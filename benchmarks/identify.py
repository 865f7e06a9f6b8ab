"""Batched one-axis impedance regression against a Python loop of numpy.linalg.lstsq, in one run.

1e5 windows of 52 samples (Srivastava's 260 ms at 200 Hz), model f = M a + B v + K e. JAX: one jitted
call of `jaxskill.identify.fit_impedance` (float32, XLA on all cores); numpy: `lstsq` per window
(float64, what a user would write). Prints the medians and the ratio (target >= 50x).

    python benchmarks/identify.py [--windows N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from jaxskill.platform import use_fast_cpu_flags  # noqa: E402

use_fast_cpu_flags()

import jax  # noqa: E402
import numpy as np  # noqa: E402


def make_windows(n, T=52, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 200.0
    e = 0.005 * (np.sin(2 * np.pi * rng.uniform(1.5, 3, (n, 1)) * t) + 0.5 * np.sin(2 * np.pi * 7 * t))
    v = np.gradient(e, 1 / 200, axis=1)
    a = np.gradient(v, 1 / 200, axis=1)
    f = 0.8 * a + 20 * v + 400 * e + 0.05 * rng.standard_normal((n, T))
    return f, a, v, e


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--windows", type=int, default=100_000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", type=str, default=None, help="write the figures to this file")
    args = p.parse_args(argv)

    from jaxskill.identify import fit_impedance

    f, a, v, e = make_windows(args.windows)
    fj = [jax.device_put(np.asarray(x, np.float32)) for x in (f, a, v, e)]
    kernel = jax.jit(lambda f, a, v, e: fit_impedance(f, a, v, e).K)
    kernel(*fj).block_until_ready()  # compile
    jax_times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        k_jax = kernel(*fj).block_until_ready()
        jax_times.append(time.perf_counter() - t0)

    np_times = []
    for _ in range(max(1, args.repeats // 2)):
        t0 = time.perf_counter()
        k_np = np.empty(args.windows)
        for i in range(args.windows):
            X = np.column_stack([a[i], v[i], e[i]])
            k_np[i] = np.linalg.lstsq(X, f[i], rcond=None)[0][2]
        np_times.append(time.perf_counter() - t0)

    err = float(np.max(np.abs(np.asarray(k_jax) - k_np) / np.abs(k_np)))
    t_jax, t_np = statistics.median(jax_times), statistics.median(np_times)
    out = {"windows": args.windows, "jax_s": t_jax, "numpy_loop_s": t_np, "ratio": t_np / t_jax,
           "max_rel_diff_K": err, "device": str(jax.devices()[0]), "cpu_count": os.cpu_count()}
    print(f"fit_impedance, {args.windows} windows x 52 samples (median of repeats)")
    print(f"  jax (jit, batched, float32): {t_jax * 1e3:9.2f} ms")
    print(f"  numpy lstsq loop (float64):  {t_np * 1e3:9.2f} ms")
    print(f"  ratio: {t_np / t_jax:.0f}x   (target >= 50x)   max rel. diff of K: {err:.1e}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
