"""Does `--xla_cpu_use_fusion_emitters=false` slow any of the foundation's kernels? Same run, both ways.

Each setting runs in its own subprocess (XLA reads the flag when the backend starts), alternating
A/B/A/B; prints compile and median run times of: batched fit_impedance (1e5 x 52), one 30 s perturbation
trial (RK4 at 1 kHz), and an 8-channel 30 s zero-phase band-pass.

    python benchmarks/cpu_flags.py [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = r"""
import json, statistics, time, jax, jax.numpy as jnp, numpy as np
from jaxskill import identify as I, signals as S
from jaxskill.synth import human as H, perturb as P, trials
rng = np.random.default_rng(0)
t = np.arange(52) / 200.0
e = 0.005 * (np.sin(2 * np.pi * rng.uniform(1.5, 3, (100000, 1)) * t) + 0.5 * np.sin(2 * np.pi * 7 * t))
v = np.gradient(e, 1 / 200, axis=1); a = np.gradient(v, 1 / 200, axis=1); f = 0.8 * a + 20 * v + 400 * e
args = [jnp.asarray(x, jnp.float32) for x in (f, a, v, e)]
arm = H.default_subject(); q = jnp.asarray(H.POSTURE_ZHANG2025); sch = P.sin2_schedule(jax.random.PRNGKey(0), 30.0)
x = jax.random.normal(jax.random.PRNGKey(0), (30000, 8)); sos = S.butter(4, (20.0, 450.0), 1000.0, "bandpass")
kernels = {
    "fit_impedance": (jax.jit(lambda *z: I.fit_impedance(*z).K), args),
    "perturbation_trial": (jax.jit(lambda k: trials.simulate_perturbation_trial(k, arm, q, 0.3, sch).force),
                           [jax.random.PRNGKey(1)]),
    "sosfiltfilt": (jax.jit(lambda z: S.sosfiltfilt(sos, z)), [x]),
}
out = {}
for name, (fn, inp) in kernels.items():
    t0 = time.perf_counter(); jax.block_until_ready(fn(*inp)); compile_s = time.perf_counter() - t0
    ts = []
    for _ in range(7):
        t0 = time.perf_counter(); jax.block_until_ready(fn(*inp)); ts.append(time.perf_counter() - t0)
    out[name] = {"compile_s": compile_s, "run_s": statistics.median(ts)}
print(json.dumps(out))
"""


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    results = {"on": [], "off": []}
    for _ in range(args.rounds):
        for setting, value in (("on", "false"), ("off", "true")):
            env = dict(os.environ, XLA_FLAGS=f"--xla_cpu_use_fusion_emitters={value}")
            proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
            results[setting].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    print(f"{'kernel':>20} {'run, flag on':>14} {'run, default':>14} {'ratio':>7} {'compile on':>11} {'default':>9}")
    for name in results["on"][0]:
        on = statistics.median(r[name]["run_s"] for r in results["on"])
        off = statistics.median(r[name]["run_s"] for r in results["off"])
        con = statistics.median(r[name]["compile_s"] for r in results["on"])
        coff = statistics.median(r[name]["compile_s"] for r in results["off"])
        print(f"{name:>20} {on * 1e3:11.1f} ms {off * 1e3:11.1f} ms {off / on:7.2f} {con:9.2f} s {coff:7.2f} s")


if __name__ == "__main__":
    main()
