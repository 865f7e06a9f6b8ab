"""Every batched entry point on the accelerator beside the 2-core CPU figure of the same script, in one run.

One call of the ``device`` tool: the script times, on JAX's default backend (a GPU where there is one),

* ``mjx``: the controlled UR5 rollout (6-DOF, ``engine.simulate`` with a joint PD + bias policy, 2 ms
  steps), batch 1 ... 16384; simulated steps/s = batch * steps / time;
* ``dmp``: batch DMP fit (one least-squares solve per device for its demonstrations) and fit + RK4
  rollout, 1000 samples x 3 channels, 50 kernels; demo-channels/s;
* ``gmm``: GMM EM on a batch of datasets (1000 x 3, K = 4, 50 iterations); datasets/s;
* ``hsmm``: HSMM forward pass of a batch of sequences (200 x 2, K = 5, durations to 80); sequences/s;
* ``population``: synthetic subjects, each one perturbation trial (sin^2, 1 kHz) simulated and identified
  (windows, least squares, QC); subjects/s;
* ``tune``: one tuning gradient step (value and gradient of the band-task loss through the MJX rollout,
  averaged over a batch of task variations, then Adam); variations/s;
* ``pinn``: one data-parallel TCN-PINN train step (batch sharded, parameters replicated); windows/s;

every batch through :mod:`jaxskill.scale` over all devices the backend has (one code path). Each
measurement: one warm-up call (compile, reported apart), then the median of the repeats, with
``jax.block_until_ready``. Each benchmark runs in a subprocess of its own (a crash, hang or overrun
costs only that one). The CPU side is the same subprocesses with ``JAX_PLATFORMS=cpu``, pinned to 2
cores (CPU affinity, which sizes XLA's thread pools; BLAS threads 2; one XLA:CPU device per core, as the
project's CPU paths run), with smaller largest batches; on a host with >= 4 cores and an accelerator
they run at the same time as the accelerator's, on their own 2 cores (``--sequential`` to wait).
Without an accelerator only the CPU side runs.

Budget: ``--time-limit`` seconds in all (default 540: one 10-minute device call, with room to start);
each benchmark gets a share of what is left, and a batch sweep stops (and says so) once the next batch
would not fit its share. The table, ``DIR/results.json`` (written after every benchmark, so a killed run
keeps what it measured) and ``DIR/scaling.png`` (throughput against batch of ``mjx`` and
``population``, CPU and GPU) go to ``--out``. ``--profile DIR`` writes a ``jax.profiler`` trace of the
MJX rollout at its best batch.

    python benchmarks/gpu.py [--quick] [--only mjx,dmp] [--out runs/gpu] [--profile runs/gpu/trace]
    python benchmarks/gpu.py --replot runs/gpu --out runs/gpu_plot    # the plot only, from results.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import statistics
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

BENCHES = ("mjx", "dmp", "gmm", "hsmm", "population", "pinn", "tune")
# batch sweeps: accelerator, 2-core CPU, --quick (both sides)
SIZES = {
    "mjx": ([1, 16, 64, 256, 1024, 4096, 16384], [1, 16, 64, 256, 1024], [1, 16, 64]),
    "dmp": ([1000, 10000, 100000], [1000, 10000], [64, 512]),
    "gmm": ([64, 1024, 8192], [64, 256], [8, 32]),
    "hsmm": ([64, 1024, 16384], [64, 1024], [8, 64]),
    "population": ([1, 32, 512, 4096], [1, 8, 32], [1, 4]),
    "pinn": ([64, 256, 1024, 4096], [64, 256], [16]),
    "tune": ([16, 128, 1024], [8, 32], [4]),
}
# seconds a benchmark needs at least (compilation): it is skipped when less is left
MIN_SECONDS = {"mjx": 20, "dmp": 10, "gmm": 15, "hsmm": 10, "population": 60, "pinn": 30, "tune": 90}
# relative shares of the time left (MJX carries the headline target and compiles per batch size); a
# benchmark's unused share goes to the ones after it
WEIGHT = {"mjx": 4.0, "dmp": 1.5, "gmm": 1.0, "hsmm": 0.7, "population": 2.0, "pinn": 1.0, "tune": 1.5}
CPU_CORES = 2
PD_KP = (400.0, 400.0, 300.0, 40.0, 40.0, 20.0)
PD_KD = (40.0, 40.0, 30.0, 4.0, 4.0, 2.0)


# --------------------------------------------------------------------------------------------------
# timing


def measure(fn, repeats, until=math.inf):
    """(compile s = first call less the median, median s, all repeat times) of ``fn()``.

    Repeats stop early (after at least one) when another would end past ``until`` (perf_counter seconds),
    and after three when they have taken 20 s."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
        if (i >= 2 and sum(times) > 20.0) or time.perf_counter() + max(times) > until:
            break
    med = statistics.median(times)
    return max(first - med, 0.0), med, times


ON_ROW = None  # set by run_side: called with each measured row, to save it at once


def sweep(name, batches, make, unit, work_of, repeats, share_end, notes):
    """Measure ``make(batch)`` (a zero-argument function) over the batches while they fit the share.

    Returns rows; a batch whose compilation and two calls would not fit before ``share_end`` (perf_counter
    seconds) is skipped with a note, and so are all larger ones. A call's time is extrapolated from the last
    batch with the growth exponent of the last two. With one batch measured there is no growth to go on, and
    the next batch is tried if the last one's compile and two calls fit (a GPU's time barely grows until it
    saturates: the population's 10 s trial takes ~1 s at batch 1 and at 4096 on an H200, so assuming linear
    growth skipped every larger batch on 2026-12-19 and 12-20). A batch that then overruns is killed by the
    parent; the rows before it are kept, since every row is saved as it comes (``ON_ROW``)."""
    rows = []
    last = None
    exponent = 0.0
    for b in batches:
        now = time.perf_counter()
        if last is not None:
            lb, lcompile, lmed = last
            estimate = lcompile + lmed * (b / lb) ** exponent * 2
            if now + estimate > share_end:
                notes.append(f"{name}: batches {', '.join(str(x) for x in batches if x >= b)} skipped (the next "
                             f"would take ~{estimate:.0f} s, {max(share_end - now, 0):.0f} s left of its share)")
                break
        elif now > share_end:
            notes.append(f"{name}: skipped (no time left of its share)")
            break
        try:
            fn = make(b)
            compile_s, med, times = measure(fn, repeats, share_end)
        except Exception as err:  # e.g. out of device memory: keep the smaller batches' figures
            notes.append(f"{name}: batch {b} failed ({type(err).__name__}: {str(err)[:300]}); larger ones skipped")
            print(f"  {notes[-1]}", flush=True)
            break
        work = work_of(b)
        rows.append({"bench": name, "batch": b, "unit": unit, "work": work, "median_s": med,
                     "compile_s": compile_s, "throughput": work / med, "times_s": times})
        print(f"  {name:10s} batch {b:6d}: {med * 1e3:10.3f} ms  {work / med:10.4g} {unit}  "
              f"(compile {compile_s:.1f} s)", flush=True)
        if ON_ROW is not None:
            ON_ROW(rows[-1])
        if last is not None and b > last[0]:
            exponent = min(max(math.log(med / last[2]) / math.log(b / last[0]), 0.0), 1.0)
        last = (b, compile_s, med)
    return rows


# --------------------------------------------------------------------------------------------------
# the benchmarks: each returns rows; ``cfg`` holds batches, repeats, the share's end and the quick flag


def bench_mjx(cfg):
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import scale
    from jaxskill.sim import engine

    arm = engine.load("ur5")
    steps = 100 if cfg["quick"] else 500
    kp, kd = jnp.asarray(PD_KP), jnp.asarray(PD_KD)
    home = jnp.asarray(arm.home[: arm.n_arm])

    def policy(obs, d, carry, offset):
        tau = kp * (home + offset - obs.q) - kd * obs.qdot + obs.bias
        return tau, jnp.zeros_like(d.qfrc_applied), carry, None

    def run(qpos0, offsets):
        d = engine.make_data(arm, qpos0)
        return engine.simulate(arm, arm.model, d, policy, None, offsets, steps)[1].q

    call = scale.sharded(run)
    t = np.arange(steps) * arm.native.opt.timestep
    state = {}

    def make(b):
        rng = np.random.default_rng(b)
        qpos0 = np.asarray(arm.home)[None] + 0.05 * rng.standard_normal((b, arm.native.nq))
        offsets = 0.1 * np.sin(2 * np.pi * rng.uniform(0.5, 2.0, (b, 1, arm.n_arm)) * t[None, :, None])
        placed = [scale.shard(jnp.asarray(x, jnp.float32))[0] for x in (qpos0, offsets)]
        state[b] = placed
        return lambda: call(*placed)

    rows = sweep("mjx", cfg["batches"], make, "steps/s", lambda b: b * steps, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])
    for r in rows:
        r["steps"] = steps
    if cfg.get("profile") and rows:
        import jax

        best = max(rows, key=lambda r: r["throughput"])
        placed = state[best["batch"]]
        try:
            jax.profiler.start_trace(cfg["profile"])
            for _ in range(3):
                jax.block_until_ready(call(*placed))
            jax.profiler.stop_trace()
            cfg["notes"].append(f"mjx: profiler trace of batch {best['batch']} in {cfg['profile']}")
        except Exception as err:  # a profile is optional; the figures stand without it
            cfg["notes"].append(f"mjx: profile failed: {type(err).__name__}: {err}")
    return rows


def bench_dmp(cfg):
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import dmp, scale

    n_steps, dt, d = 1000, 0.001, 3

    def fit(y):  # the device's slice (b, T, D): one solve for all its demonstrations
        m = dmp.fit(y, dt, n_basis=50, formulation="movement_primitives")
        return m.weights, m.start, m.goal

    def fit_rollout(y):
        m = dmp.fit(y, dt, n_basis=50, formulation="movement_primitives")
        return jnp.moveaxis(dmp.rollout(m, n_steps, dt)[0], 0, 1)

    calls = {"fit": scale.sharded(fit, batched=True), "fit+rollout": scale.sharded(fit_rollout, batched=True)}
    t = np.linspace(0, 1, n_steps)
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    rows = []
    for kind, call in calls.items():
        def make(b, call=call):
            rng = np.random.default_rng(b)
            y = (mj[None, :, None] * rng.uniform(0.5, 1.5, (b, 1, d)).astype(np.float32)
                 + 0.2 * (np.sin(np.pi * t) ** 2)[None, :, None] * rng.normal(size=(b, 1, d)).astype(np.float32))
            placed = scale.shard(jnp.asarray(y, jnp.float32))[0]
            return lambda: call(placed)

        # the fit gets the first half of the share, fit + rollout the rest
        end = cfg["share_end"] if kind != "fit" else time.perf_counter() + (cfg["share_end"] - time.perf_counter()) / 2
        part = sweep(f"dmp {kind}", cfg["batches"], make, "demo-channels/s", lambda b: b * d, cfg["repeats"], end,
                     cfg["notes"])
        for r in part:
            r["bench"], r["kind"] = "dmp", kind
        rows += part
    return rows


def bench_gmm(cfg):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import gmm, scale

    n, dim, k, iters = 1000, 3, 4, 50
    call = scale.sharded(lambda key, x: gmm.fit_gmm(key, x, k, n_iter=iters, tol=0.0)[0])

    def make(b):
        rng = np.random.default_rng(b)
        centres = rng.normal(scale=3, size=(b, k, dim))
        labels = rng.integers(0, k, (b, n))
        x = np.take_along_axis(centres, labels[..., None], 1) + rng.normal(size=(b, n, dim))
        placed = [scale.shard(a)[0] for a in (jax.random.split(jax.random.PRNGKey(b), b), jnp.asarray(x, jnp.float32))]
        return lambda: call(*placed)

    return sweep("gmm", cfg["batches"], make, "datasets/s", lambda b: b, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])


def bench_hsmm(cfg):
    import jax
    import jax.numpy as jnp

    from jaxskill import hsmm, scale

    k, n, dim = 5, 200, 2
    centres = jnp.linspace(0.0, 1.0, k)
    model = hsmm.HSMM(init=jnp.full(k, 1.0 / k), trans=(jnp.eye(k, k=1) + 1e-3 * (1 - jnp.eye(k))) /
                      jnp.sum(jnp.eye(k, k=1) + 1e-3 * (1 - jnp.eye(k)), axis=1, keepdims=True),
                      dur_mean=jnp.full(k, n / k), dur_std=jnp.full(k, 8.0),
                      means=jnp.stack([centres, jnp.sin(3 * centres)], axis=1),
                      covariances=jnp.broadcast_to(0.02 * jnp.eye(dim), (k, dim, dim)), t_max=2 * n // k)
    call = scale.sharded(lambda m, x: hsmm.forward(m, x)[1], (None, 0))

    def make(b):
        s = jnp.linspace(0.0, 1.0, n)
        x = jnp.stack([s, jnp.sin(3 * s)], axis=1)[None] + 0.05 * jax.random.normal(jax.random.PRNGKey(b), (b, n, dim))
        placed = scale.shard(x)[0]
        rep = scale.replicate(model, call.mesh)
        return lambda: call(rep, placed)

    return sweep("hsmm", cfg["batches"], make, "sequences/s", lambda b: b, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])


def bench_population(cfg):
    import jax
    import jax.numpy as jnp

    from jaxskill import identify, scale
    from jaxskill.synth import human, perturb, trials

    duration = 2.0 if cfg["quick"] else 10.0
    q = jnp.asarray(human.POSTURE_ZHANG2025)

    def subject(key, arm):
        k_s, k_t = jax.random.split(key)
        rec = trials.simulate_perturbation_trial(k_t, arm, q, 0.3, perturb.sin2_schedule(k_s, duration))
        fit = identify.identify(rec, discard=0.5)
        return fit.M, fit.B, fit.K, fit.count

    call = scale.sharded(subject)

    def make(b):
        arms = human.sample_population(jax.random.PRNGKey(b), b)
        keys = jax.random.split(jax.random.PRNGKey(b + 1), b)
        placed = [scale.shard(a)[0] for a in (keys, arms)]
        return lambda: call(*placed)

    rows = sweep("population", cfg["batches"], make, "subjects/s", lambda b: b, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])
    for r in rows:
        r["trial_s"] = duration
        r["simulated_s_per_s"] = r["throughput"] * duration
    return rows


def bench_pinn(cfg):
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import optax

    from jaxskill import scale
    from jaxskill.pinn import dataset, models, training

    channels = dataset.channel_indices(dataset.PINN_GROUPS)
    c = len(channels)
    norm = training.Normalization(jnp.zeros(c), jnp.ones(c), jnp.ones(3), jnp.ones(()), tuple(channels))
    model = models.TCNPINN(jax.random.PRNGKey(0), n_channels=c)
    opt = optax.adam(1e-3)
    opt_state = opt.init(eqx.filter(model, eqx.is_array))
    step = scale.data_parallel(training.make_train_step(opt, lam_max=0.4, warmup_steps=100), (4,))
    n_dev = scale.batch_mesh().size

    def make(b):
        b = max(n_dev, b - b % n_dev)
        ks = jax.random.split(jax.random.PRNGKey(b), 6)
        w = models.WINDOW
        batch = training.Batch(jax.random.normal(ks[0], (b, w, 37)), 0.5 + jnp.abs(jax.random.normal(ks[1], (b, 3))),
                               *(jax.random.normal(k, (b, w)) for k in ks[2:]))
        batch = scale.shard(batch, pad_batch=False)[0]  # placed once; data_parallel then moves nothing
        rep = scale.replicate((model, opt_state, norm, jnp.int32(5), jax.random.PRNGKey(1)))
        return lambda: step(rep[0], None, rep[1], rep[2], batch, rep[3], rep[4])[3][0]

    return sweep("pinn", cfg["batches"], make, "windows/s", lambda b: b, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])


def bench_tune(cfg):
    import jax
    import jax.numpy as jnp
    import optax

    from jaxskill import dmp, scale, tune
    from jaxskill.sim import band

    durations = (0.05, 0.15, 0.1, 0.05) if cfg["quick"] else (0.1, 0.5, 0.3, 0.1)
    geometry = band.BandGeometry(durations=durations)
    path = jnp.asarray(band.reference_path(geometry, 0.002), jnp.float32)
    n = path.shape[0]
    t = jnp.linspace(0.0, 1.0, n)
    k = jnp.asarray([250.0, 280.0, 150.0]) + jnp.asarray([200.0, 100.0, 350.0]) * jnp.exp(
        -0.5 * ((t - 0.55) / 0.15) ** 2)[:, None]
    task = tune.make_task(path, dmp.fit(k, 0.002, n_basis=12), geometry=geometry)
    opt = optax.adam(0.05)
    params0 = tune.init_params(task)
    vg = scale.sharded(jax.value_and_grad(lambda p, v: tune.objective(p, task, v)[0]), (None, 0))

    @jax.jit
    def step(params, state, var):
        loss, grads = vg(params, var)
        grads = jax.tree.map(lambda g: jnp.mean(g, axis=0), grads)
        updates, state = opt.update(grads, state, params)
        return optax.apply_updates(params, updates), state, jnp.mean(loss)

    def make(b):
        var = tune.sample_variations(jax.random.PRNGKey(b), b, geometry)
        placed = scale.shard(var)[0]
        # tune.Params is a pytree (an equinox Module) that optax's Params annotation cannot spell
        params, state = scale.replicate((params0, opt.init(params0)), vg.mesh)  # pyright: ignore[reportArgumentType]
        return lambda: step(params, state, placed)

    rows = sweep("tune", cfg["batches"], make, "variations/s", lambda b: b, cfg["repeats"], cfg["share_end"],
                 cfg["notes"])
    for r in rows:
        r["steps"] = n
        r["sim_steps_per_s"] = r["throughput"] * n
    return rows


# --------------------------------------------------------------------------------------------------
# one side (accelerator or CPU)


def run_side(args, side):
    """Run one benchmark (the parent starts a child per benchmark) on this process's JAX backend, within
    ``--time-limit`` seconds; writes DIR/<side>-part.json, which the parent merges into DIR/<side>.json."""
    import jax

    from jaxskill import io

    (name,) = args.only
    dev = jax.devices()[0]
    result = {"side": side, "backend": jax.default_backend(), "device_kind": dev.device_kind,
              "n_devices": len(jax.devices()), "jax": jax.__version__, "cores": sorted(os.sched_getaffinity(0)),
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "rows": [], "notes": [], "errors": {}}
    print(f"[{side}] JAX {jax.__version__}, backend {result['backend']}: {len(jax.devices())} x {dev.device_kind}; "
          f"cores {len(result['cores'])}; {name}, time limit {args.time_limit:.0f} s", flush=True)
    acc, cpu, quick = SIZES[name]
    batches = args.batches.get(name, quick if args.quick else (cpu if side == "cpu" else acc))
    cfg = {"batches": batches, "repeats": 3 if args.quick else 5, "quick": args.quick, "notes": result["notes"],
           "share_end": time.perf_counter() + args.time_limit,
           "profile": args.profile if (args.profile and name == "mjx" and side == args.main_side) else None}
    part = Path(args.out) / f"{side}-part.json"

    def save(rows):
        text = json.dumps({**result, "rows": rows}, indent=1)
        io.atomic_write(part, lambda tmp: Path(tmp).write_text(text))

    measured = []

    def save_row(row):  # a child killed at its time limit keeps what it measured
        measured.append(row)
        save(measured)

    global ON_ROW
    ON_ROW = save_row
    t0 = time.perf_counter()
    try:
        result["rows"] += globals()[f"bench_{name}"](cfg)
    except Exception as err:  # reported in the table's notes, beside the other benchmarks' figures
        result["errors"][name] = f"{type(err).__name__}: {err}"
        print(f"  {name}: FAILED {type(err).__name__}: {err}\n{traceback.format_exc()[-1500:]}", flush=True)
    result["seconds"] = {name: time.perf_counter() - t0}
    save(result["rows"])
    return result


# --------------------------------------------------------------------------------------------------
# the parent: accelerator side, the CPU subprocess, table, JSON, plot


def _child_cmd(args, side, name, limit):
    # -X faulthandler: a child that dies in native code (XLA, MuJoCo) prints where, instead of nothing
    cmd = [sys.executable, "-X", "faulthandler", str(Path(__file__).resolve()), "--side", side, "--out",
           str(args.out), "--only", name, "--time-limit", f"{limit:.0f}"]
    if args.quick:
        cmd.append("--quick")
    if side == "acc":  # --batches is the accelerator side's sweep; the CPU side keeps its own sizes
        for bench, sizes in args.batches.items():
            cmd += ["--batches", f"{bench}={','.join(map(str, sizes))}"]
    if args.profile and args.main_side == side:
        cmd += ["--profile", str(args.profile)]
    return cmd


def _child_env(side):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if side == "cpu":
        env["JAX_PLATFORMS"] = "cpu"
        env.pop("XLA_FLAGS", None)  # the child sets the project's CPU flags itself
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = str(CPU_CORES)
    return env


def run_child(cmd, env, pin, part, timeout):
    """Run one child benchmark process (pinned to the cores ``pin``, if given) and read the JSON it leaves
    at ``part`` (it saves each row as it is measured, so a killed child keeps what it finished).

    Returns (that JSON or None, None or why the child did not end cleanly: "timeout" or its exit)."""
    part.unlink(missing_ok=True)
    proc = subprocess.Popen(cmd, env=env, preexec_fn=(lambda: os.sched_setaffinity(0, pin)) if pin else None)
    why = None
    try:
        code = proc.wait(timeout=timeout)
        if code:
            why = "its process " + (f"exited with code {code}" if code > 0 else
                                    f"was killed by signal {-code} ({_signal_name(-code)})")
    except subprocess.TimeoutExpired:
        proc.kill()  # our own child
        proc.wait()
        why = "timeout"
    got = json.loads(part.read_text()) if part.exists() else None
    part.unlink(missing_ok=True)
    return got, why


def _signal_name(number):
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown"


def accelerator():
    """(JAX's default backend, its device count), asked in a throwaway process (the caller must not start
    JAX: its children choose their platform and devices); ("cpu", 0) if that fails."""
    code = "import jax; print(jax.default_backend(), jax.device_count())"
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
        backend, count = out.stdout.strip().splitlines()[-1].split()
        return backend, int(count)
    except (subprocess.TimeoutExpired, IndexError, ValueError):
        return "cpu", 0


def _git_commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip() or None
    except (OSError, subprocess.TimeoutExpired):
        return None


def _best(rows, bench, kind=None):
    rows = [r for r in rows if r["bench"] == bench and r.get("kind") == kind]
    return max(rows, key=lambda r: r["throughput"]) if rows else None


def _fmt(x):
    return "-" if x is None else f"{x:.3g}"


def table(acc, cpu):
    """Markdown table: one row per benchmark, kind and batch; accelerator beside CPU."""
    order = lambda b: BENCHES.index(b) if b in BENCHES else len(BENCHES)  # noqa: E731
    key = lambda r: (order(r["bench"]), r["bench"], r.get("kind") or "", r["batch"])  # noqa: E731
    rows = {}
    for side, res in (("acc", acc), ("cpu", cpu)):
        for r in (res or {}).get("rows", []):
            rows.setdefault(key(r), {})[side] = r
    lines = ["| benchmark | batch | unit | GPU | GPU ms | CPU (2 cores) | CPU ms | GPU / CPU |",
             "|---|---|---|---|---|---|---|---|"]
    for k in sorted(rows):
        a, c = rows[k].get("acc"), rows[k].get("cpu")
        r = a or c
        name = r["bench"] + (f" {r['kind']}" if r.get("kind") else "")
        ratio = a["throughput"] / c["throughput"] if a and c else None
        lines.append(f"| {name} | {r['batch']} | {r['unit']} | {_fmt(a and a['throughput'])} | "
                     f"{_fmt(a and a['median_s'] * 1e3)} | {_fmt(c and c['throughput'])} | "
                     f"{_fmt(c and c['median_s'] * 1e3)} | {_fmt(ratio)} |")
    return "\n".join(lines)


def must_reach(acc, cpu):
    """The issue's targets: MJX >= 1e6 steps/s and >= 50x the 2-core CPU figure at the best batch; batch
    DMP fit >= 1e6 demo-channels/s."""
    acc_rows = (acc or {}).get("rows", [])
    cpu_rows = (cpu or {}).get("rows", [])
    m_acc, m_cpu = _best(acc_rows, "mjx"), _best(cpu_rows, "mjx")
    d_acc, d_cpu = _best(acc_rows, "dmp", "fit"), _best(cpu_rows, "dmp", "fit")
    out = {
        "mjx_best_steps_per_s": m_acc and m_acc["throughput"], "mjx_best_batch": m_acc and m_acc["batch"],
        "mjx_cpu_best_steps_per_s": m_cpu and m_cpu["throughput"], "mjx_cpu_best_batch": m_cpu and m_cpu["batch"],
        "mjx_ratio_best_vs_cpu_best": m_acc["throughput"] / m_cpu["throughput"] if m_acc and m_cpu else None,
        "dmp_fit_best_demo_channels_per_s": d_acc and d_acc["throughput"],
        "dmp_fit_best_batch": d_acc and d_acc["batch"],
        "dmp_fit_cpu_best_demo_channels_per_s": d_cpu and d_cpu["throughput"],
    }
    ratio = out["mjx_ratio_best_vs_cpu_best"]
    out["mjx_steps_target_met"] = None if m_acc is None else m_acc["throughput"] >= 1e6
    out["mjx_ratio_target_met"] = None if ratio is None else ratio >= 50
    out["dmp_target_met"] = None if d_acc is None else d_acc["throughput"] >= 1e6
    return out


def plot(acc, cpu, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxskill import io

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, bench, unit in zip(axes, ("mjx", "population"), ("simulated steps/s", "subjects/s")):
        for res, label, style in ((acc, "GPU", "o-"), (cpu, "CPU, 2 cores", "s--")):
            rows = sorted((r for r in (res or {}).get("rows", []) if r["bench"] == bench), key=lambda r: r["batch"])
            if rows:
                ax.loglog([r["batch"] for r in rows], [r["throughput"] for r in rows], style,
                          label=f"{label} ({res['device_kind']})")
        ax.set_xlabel("batch")
        ax.set_ylabel(unit)
        ax.set_title({"mjx": "MJX UR5 rollout", "population": "population: simulate + identify"}[bench])
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend()
    fig.tight_layout()
    io.atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)


def parent(args):
    """Every benchmark runs in a child process of its own (the accelerator's too), one after another on each
    side, so that a benchmark that overruns its time (a compilation cannot be interrupted), crashes, or hangs
    (XLA:CPU runtimes have lost a wake-up after a large sharded MJX run, 2026-12-19) costs only itself and
    the report still comes out."""
    import threading

    from jaxskill import io

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    backend, _ = accelerator()
    has_acc = backend != "cpu"
    args.main_side = "acc" if has_acc else "cpu"
    cores = sorted(os.sched_getaffinity(0))
    concurrent = has_acc and len(cores) >= 2 * CPU_CORES and not args.sequential
    cpu_cores, acc_cores = cores[:CPU_CORES], (cores[CPU_CORES:] if concurrent else cores)
    print(f"backend {backend}; " + (f"the CPU side runs at the same time on cores {cpu_cores}" if concurrent
                                    else "the sides run in turn"), flush=True)
    for stale in ("acc.json", "cpu.json", "acc-part.json", "cpu-part.json"):
        (out / stale).unlink(missing_ok=True)
    reserve = 25.0  # for the report and plot after the children
    deadline = t_start + args.time_limit - reserve
    names = [n for n in BENCHES if n in args.only]
    results = {}

    def side_chain(side, end):
        """Run the side's benchmarks in turn until ``end`` (perf_counter s), merging each child's JSON."""
        pin = set(cpu_cores if side == "cpu" else acc_cores)
        header, merged = None, {"rows": [], "notes": [], "errors": {}, "seconds": {}}
        for i, name in enumerate(names):
            left = end - time.perf_counter()
            note = None
            if left < MIN_SECONDS[name]:
                note = f"{name}: skipped ({left:.0f} s left, it needs ~{MIN_SECONDS[name]} s)"
            else:
                weight = sum(WEIGHT[n] for n in names[i:])
                share = max(left * WEIGHT[name] / weight, MIN_SECONDS[name]) if i < len(names) - 1 else left
                share = min(share, left)
                part = out / f"{side}-part.json"
                # the child keeps to its share itself; the grace is for its start and a last compile
                got, why = run_child(_child_cmd(args, side, name, share), _child_env(side), pin, part,
                                     max(min(share + 30.0, end - time.perf_counter()), 1.0))
                if why:
                    note = f"{name}: " + (f"stopped at its time limit ({share:.0f} s; e.g. a compilation overran)"
                                          if why == "timeout" else why)
                if got is not None:
                    header = header or {k: v for k, v in got.items() if k not in merged}
                    merged["rows"] += got["rows"]
                    merged["notes"] += got["notes"]
                    merged["errors"].update(got["errors"])
                    merged["seconds"].update(got.get("seconds", {}))
            if note:
                print(f"[{side}] {note}", flush=True)
                merged["notes"].append(note)
            if header is not None:
                io.atomic_write(out / f"{side}.json",
                                lambda tmp, text=json.dumps({**header, **merged}, indent=1): Path(tmp).write_text(text))
        if header is None:
            print(f"the {side} side wrote no results", flush=True)
        results[side] = None if header is None else {**header, **merged}

    if concurrent:
        threads = [threading.Thread(target=side_chain, args=(side, deadline)) for side in ("acc", "cpu")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    else:
        if has_acc:
            side_chain("acc", t_start + 0.6 * (deadline - t_start))
        side_chain("cpu", deadline)
    report(args, results.get("acc"), results.get("cpu"), t_start)


def report(args, acc, cpu, t_start):
    from jaxskill import io

    out = Path(args.out)
    goals = must_reach(acc, cpu)
    tab = table(acc, cpu)
    acc_name = f"{acc['n_devices']} x {acc['device_kind']}" if acc else "none (no accelerator)"
    cpu_name = f"{cpu['device_kind']}, cores {cpu['cores']}" if cpu else "not run"
    print(f"\nGPU: {acc_name}; CPU: {cpu_name}; throughput = work / median time after warm-up")
    print(tab)
    for res in (acc, cpu):
        if res is None:
            continue
        for note in res["notes"]:
            print(f"note ({res['side']}): {note}")
        for name, err in (res or {}).get("errors", {}).items():
            print(f"ERROR ({res['side']}) {name}: {err}")

    def show(x, fmt="{:.3g}"):
        return "not measured" if x is None else fmt.format(x)

    print("\nmust reach:")
    print(f"  MJX UR5 rollout: {show(goals['mjx_best_steps_per_s'])} steps/s at batch "
          f"{show(goals['mjx_best_batch'], '{}')}"
          f" (target >= 1e6: {show(goals['mjx_steps_target_met'], '{}')}); 2-core CPU best "
          f"{show(goals['mjx_cpu_best_steps_per_s'])} at batch {show(goals['mjx_cpu_best_batch'], '{}')}; ratio "
          f"{show(goals['mjx_ratio_best_vs_cpu_best'], '{:.3g}x')} "
          f"(target >= 50x: {show(goals['mjx_ratio_target_met'], '{}')})")
    print(f"  batch DMP fit: {show(goals['dmp_fit_best_demo_channels_per_s'])} demo-channels/s at batch "
          f"{show(goals['dmp_fit_best_batch'], '{}')} (target >= 1e6: {show(goals['dmp_target_met'], '{}')}); "
          "2-core CPU "
          f"{show(goals['dmp_fit_cpu_best_demo_channels_per_s'])}")
    summary = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "commit": _git_commit(), "quick": args.quick, "accelerator": acc, "cpu": cpu, "must_reach": goals,
               "table_markdown": tab, "wall_s": time.perf_counter() - t_start}
    io.atomic_write(out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    try:
        plot(acc, cpu, out / "scaling.png")
    except Exception as err:  # the figures are in the JSON either way
        print(f"plot failed: {type(err).__name__}: {err}")
    print(f"\nwrote {out / 'results.json'} and {out / 'scaling.png'} ({time.perf_counter() - t_start:.0f} s in all)")
    return summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small batches and steps (CI size)")
    p.add_argument("--only", default=",".join(BENCHES), help=f"comma-separated subset of {','.join(BENCHES)}")
    p.add_argument("--out", default="runs/gpu_bench", help="output folder")
    p.add_argument("--profile", default=None, help="write a jax.profiler trace of the MJX rollout here")
    p.add_argument("--time-limit", type=float, default=540.0, help="seconds for the whole run (both sides)")
    p.add_argument("--sequential", action="store_true", help="run the CPU side after the accelerator side")
    p.add_argument("--batches", action="append", default=[], metavar="NAME=B1,B2,...",
                   help="the accelerator side's batch sweep of one benchmark (repeatable), e.g. mjx=1,1024,16384")
    p.add_argument("--replot", default=None, metavar="DIR",
                   help="only draw the scaling plot of DIR/results.json (a run on a host without matplotlib) "
                        "into --out")
    p.add_argument("--side", choices=("parent", "acc", "cpu"), default="parent", help=argparse.SUPPRESS)
    # a child of the CPU side: this many XLA:CPU devices (default one per core of its affinity)
    p.add_argument("--host-devices", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.replot is not None:
        results = Path(args.replot) / "results.json"
        if not results.is_file():
            p.error(f"--replot: expected a folder holding results.json, got {args.replot!r}")
        summary = json.loads(results.read_text())
        png = Path(args.out) / "scaling.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        plot(summary["accelerator"], summary["cpu"], png)
        print(f"wrote {png}")
        return 0
    args.only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(args.only) - set(BENCHES))
    if unknown:
        p.error(f"--only: unknown benchmark(s) {unknown}; choose from {list(BENCHES)}")
    batches = {}
    for item in args.batches:
        name, _, sizes = (part.strip() for part in item.partition("="))
        try:
            batches[name] = [int(b) for b in sizes.split(",")]
        except ValueError:
            p.error(f"--batches: expected NAME=B1,B2,... with integer batches, got {item!r}")
        if name not in BENCHES or min(batches[name]) < 1:
            p.error(f"--batches: expected NAME=B1,B2,... with NAME in {list(BENCHES)} and batches >= 1, got {item!r}")
    args.batches = batches
    if args.time_limit <= 0 or not math.isfinite(args.time_limit):
        p.error(f"--time-limit must be a positive number of seconds, got {args.time_limit}")
    if args.side != "parent":
        args.main_side = args.side if args.profile else None
        if args.side == "cpu":
            from jaxskill.platform import use_fast_cpu_flags

            # one XLA:CPU device per core; the network-only child keeps XLA's fusion emitters (faster there)
            use_fast_cpu_flags(host_devices=args.host_devices or len(os.sched_getaffinity(0)),
                               mjx=args.only != ["pinn"])
        run_side(args, args.side)
        return 0
    parent(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
