"""Simulated steps per second of the shipped UR5 scene: MJX (jit + vmap) against native MuJoCo, in one run.

Both sides step the same model (``jaxskill.sim.engine.load("ur5").native``: 6 hinge joints, torque
motors, semi-implicit Euler at 2 ms, contacts off) from B initial states near the home pose, with the
same open-loop torques (the gravity torque at home plus small sinusoids), for ``--steps`` steps.

* native: ``mujoco.rollout.rollout`` with one ``MjData`` per core (its thread pool, float64);
* MJX: ``jax.jit(jax.vmap(lax.scan over mjx.step))`` on JAX's default device (float32), and the same
  function sharded over the backend's devices (``jax.shard_map`` over the batch axis). On XLA:CPU the
  script asks for one host device per core (``--xla_force_host_platform_device_count``), because one
  XLA:CPU device spreads a small-matrix MJX step badly over its threads; on a GPU it is one device;
* controlled: ``jaxskill.sim.engine.simulate`` (the step the tasks run: position and velocity stage,
  observation with the ee Jacobian and bias force, a joint PD + bias-compensation policy, actuation,
  acceleration, Euler), compared with the same native open-loop figure (the PD law is a few flops in C).

Steps/s = B * steps / median wall time of the repeats; compile time (first call less the median) is
reported apart. All contenders of one batch are compiled first, then timed in interleaved rounds, and
the ratio MJX / native is the median of the per-round ratios, so load from other processes on the
machine cancels as far as it can (the load average at start and end is printed). ``max |dq|`` is the
largest qpos difference from native after the last step (float32 against float64).

``--variants`` measures model options and step variants at one batch (``--variant-batch``): the MJX
steps/s, the native steps/s of the model with the same option, and whether qpos after 100 steps still
matches native (with the same option) within 1e-5 rad.

    PYTHONPATH=. python benchmarks/sim.py [--batches 1,64,1024] [--steps 500] [--repeats 5] [--json F]
    PYTHONPATH=. python benchmarks/sim.py --variants-only [--variant-batch 1024] [--variant-steps 200]
    PYTHONPATH=. python benchmarks/sim.py --variants        # both tables
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

from jaxskill.platform import usable_cores, use_fast_cpu_flags

MATCH_STEPS = 100  # qpos of a variant is compared with native after this many steps
MATCH_TOL = 1e-5
# Joint PD gains of the controlled step (N·m/rad, N·m·s/rad): stiff for the big joints, soft wrists.
PD_KP = (400.0, 400.0, 300.0, 40.0, 40.0, 20.0)
PD_KD = (40.0, 40.0, 30.0, 4.0, 4.0, 2.0)


def race(calls, repeats):
    """Time each of ``calls`` (name -> zero-argument function); the repeats are interleaved (one call
    of each in turn), so that every contender sees the same machine load.

    Returns name -> (compile s (first call less the median), per-round seconds, last output as numpy).
    """
    import jax
    import numpy as np

    first, outs, times = {}, {}, {name: [] for name in calls}
    for name, fn in calls.items():
        t0 = time.perf_counter()
        outs[name] = jax.block_until_ready(fn())
        first[name] = time.perf_counter() - t0
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            outs[name] = jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
    return {name: (max(first[name] - statistics.median(times[name]), 0.0), times[name], np.asarray(outs[name]))
            for name in calls}


def figures(work, t_mjx, t_native):
    """(MJX steps/s, native steps/s, ratio) from per-round times: medians of the rounds, and the ratio as
    the median of the per-round ratios (each round's two timings are seconds apart, so a load change on
    the machine cancels)."""
    ratio = statistics.median(tn / tm for tm, tn in zip(t_mjx, t_native))
    return work / statistics.median(t_mjx), work / statistics.median(t_native), ratio


# --------------------------------------------------------------------------------------------------
# Inputs shared by both sides


def make_inputs(arm, batch, n_steps, seed=0):
    """Initial qpos (B, nq) near home and open-loop torques (B, T, nu), float64 numpy.

    The torque is the gravity torque at home plus sinusoids of 2-5 % of each motor's limit.
    """
    import mujoco
    import numpy as np

    m = arm.native
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    d.qpos[:] = arm.home
    mujoco.mj_forward(m, d)  # pyright: ignore[reportAttributeAccessIssue]
    gravity = d.qfrc_bias[: m.nu].copy()
    limit = m.actuator_ctrlrange[:, 1]
    t = np.arange(n_steps) * m.opt.timestep
    freq = rng.uniform(0.5, 3.0, (batch, 1, m.nu))
    amp = rng.uniform(0.02, 0.05, (batch, 1, m.nu)) * limit
    ctrl = gravity + amp * np.sin(2 * np.pi * freq * t[None, :, None] + rng.uniform(0, 6.3, (batch, 1, m.nu)))
    qpos0 = np.asarray(arm.home)[None, :] + 0.05 * rng.standard_normal((batch, m.nq))
    return qpos0, ctrl


def make_offsets(arm, batch, n_steps, seed=0):
    """PD reference offsets from home (B, T, n_arm): 0.1 rad sinusoids of 0.5-2 Hz."""
    import numpy as np

    rng = np.random.default_rng(seed + 1000)
    t = np.arange(n_steps) * arm.native.opt.timestep
    return 0.1 * np.sin(2 * np.pi * rng.uniform(0.5, 2.0, (batch, 1, arm.n_arm)) * t[None, :, None])


# --------------------------------------------------------------------------------------------------
# Native MuJoCo


class Native:
    """``mujoco.rollout`` on one model with one MjData per thread (a persistent thread pool)."""

    def __init__(self, model, threads):
        import mujoco
        from mujoco import rollout

        self.model, self.threads = model, threads
        self.datas = [mujoco.MjData(model) for _ in range(max(1, threads))]  # pyright: ignore[reportAttributeAccessIssue]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS  # pyright: ignore[reportAttributeAccessIssue]
        self.nstate = mujoco.mj_stateSize(model, self.spec)  # pyright: ignore[reportAttributeAccessIssue]
        self._rollout = rollout.Rollout(nthread=threads if threads > 1 else 0)

    def initial_state(self, qpos0):
        import mujoco
        import numpy as np

        m, d = self.model, self.datas[0]
        state = np.zeros((len(qpos0), self.nstate))
        for i, q in enumerate(qpos0):
            mujoco.mj_resetData(m, d)  # pyright: ignore[reportAttributeAccessIssue]
            d.qpos[:] = q
            mujoco.mj_getState(m, d, state[i], self.spec)  # pyright: ignore[reportAttributeAccessIssue]
        return state

    def qpos(self, states):
        """qpos columns of a (B, T, nstate) FULLPHYSICS state array (time comes first)."""
        return states[..., 1:1 + self.model.nq]

    def run(self, state0, ctrl):
        states, _ = self._rollout.rollout(self.model, self.datas, state0, ctrl)
        return states

    def close(self):
        self._rollout.close()


def native_call(native, qpos0, ctrl):
    """A zero-argument function: one rollout of all B arms, returning qpos after each step (B, T, nq)."""
    state0 = native.initial_state(qpos0)
    return lambda: native.qpos(native.run(state0, ctrl))


# --------------------------------------------------------------------------------------------------
# MJX steps


def mjx_step(m, d):
    from mujoco import mjx

    return mjx.step(m, d)


def lean_step(m, d):
    """``mjx.step`` without what this arm does not use: the same physics for a constraint-free,
    sensor-free, tendon-free scene of hinge and slide joints with no ``xfrc_applied``.

    Skipped: collision, constraint rows, camera/light poses, tendons, sensors, the actuator-velocity
    product (torque motors have no velocity gain), the Cartesian ``xfrc_applied`` accumulation (one
    Jacobian per body) and the factorization of M alone: with implicit joint damping (EULERDAMP on) the
    Euler update solves (M + h D) qacc = qfrc_smooth, and M's own factor only served ``qacc_smooth``.
    ``qacc`` is the integrated acceleration (native MuJoCo stores the one without implicit damping).
    """
    from mujoco import mjx

    return lean_integrate(m, mjx.fwd_actuation(m, lean_smooth(m, d)))


def lean_smooth(m, d):
    """The position and velocity stages of :func:`lean_step` (what a controller observes)."""
    import numpy as np
    from mujoco import mjx

    if np.any(m.jnt_type < mjx.JointType.SLIDE):
        raise ValueError("lean_step integrates hinge and slide joints only.")
    for name in ("ntendon", "nsensor", "neq", "nflex"):
        if getattr(m, name, 0):
            raise ValueError(f"lean_step: the model has {name} > 0.")
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.crb(m, d)
    d = mjx.transmission(m, d)
    d = mjx.com_vel(m, d)
    d = mjx.passive(m, d)
    return mjx.rne(m, d)


def lean_integrate(m, d):
    """Acceleration with one factorization of M (+ h D) and the semi-implicit Euler update."""
    from mujoco import mjx
    from mujoco.mjx._src import smooth

    qfrc = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + d.qfrc_applied
    damp = not m.opt.disableflags & mjx.DisableBit.EULERDAMP
    if damp and mjx.is_sparse(m):
        diag = m.M_rowadr + m.M_rownnz - 1
        d = d.tree_replace({"_impl.M": d._impl.M.at[diag].add(m.opt.timestep * m.dof_damping)})
    elif damp:
        d = d.tree_replace({"_impl.M": d._impl.M + _jnp().diag(m.opt.timestep * m.dof_damping)})
    d = smooth.factor_m(m, d)
    qacc = smooth.solve_m(m, d, qfrc)
    d = d.replace(qfrc_smooth=qfrc, qacc_smooth=qacc, qacc=qacc)
    # Semi-implicit Euler, the damping already implicit in qacc: velocity, then position, then time.
    v = d.qvel + m.opt.timestep * qacc
    return d.replace(qvel=v, qpos=d.qpos + m.opt.timestep * v, time=d.time + m.opt.timestep,
                     qacc_warmstart=qacc)


def _jnp():
    import jax.numpy as jnp

    return jnp


def physics_fn(model, step, unroll=1):
    """(qpos0 (nq,), ctrl (T, nu)) -> qpos after each step (T, nq), for one arm."""
    import jax
    from mujoco import mjx

    def run(qpos0, ctrl):
        d = mjx.make_data(model).replace(qpos=qpos0.astype(float))

        def body(d, u):
            d = step(model, d.replace(ctrl=u))
            return d, d.qpos

        return jax.lax.scan(body, d, ctrl, unroll=unroll)[1]

    return run


def pd_policy(home, kp, kd):
    """Joint PD towards ``home + input`` plus bias compensation (gravity, Coriolis), no external force."""
    jnp = _jnp()

    def policy(obs, d, carry, offset):
        tau = kp * (home + offset - obs.q) - kd * obs.qdot + obs.bias
        return tau, jnp.zeros_like(d.qfrc_applied), carry, None

    return policy


def controlled_fn(arm, model, kp, kd, lean=False):
    """(qpos0 (nq,), reference offsets (T, n_arm)) -> q observed at each step (T, n_arm).

    ``engine.simulate`` with the PD policy; ``lean``: the same control step (observation, policy,
    actuation) on :func:`lean_smooth` / :func:`lean_integrate` instead of MJX's full stages.
    """
    import jax
    from mujoco import mjx

    from jaxskill.sim import engine

    jnp = _jnp()
    n = arm.n_arm
    policy = pd_policy(jnp.asarray(arm.home[:n]), jnp.asarray(kp), jnp.asarray(kd))

    def lean_body(d, offset):
        d = lean_smooth(model, d)
        obs = engine.observe(arm, model, d)
        tau, qfrc, _, _ = policy(obs, d, None, offset)
        d = d.replace(ctrl=tau.astype(d.ctrl.dtype), qfrc_applied=qfrc.astype(d.qfrc_applied.dtype))
        return lean_integrate(model, mjx.fwd_actuation(model, d)), obs.q

    def run(qpos0, offsets):
        d = engine.make_data(arm, qpos0)
        if lean:
            return jax.lax.scan(lean_body, d, offsets)[1]
        _, obs, _ = engine.simulate(arm, model, d, policy, None, offsets, offsets.shape[0])
        return obs.q

    return run


def batched(run, devices):
    """jit(vmap(run)), sharded over the batch axis when several devices are given."""
    import jax

    if len(devices) <= 1:
        return jax.jit(jax.vmap(run))
    mesh = jax.sharding.Mesh(devices, ("batch",))
    spec = jax.sharding.PartitionSpec("batch")
    # The scan carry starts from constants (make_data), so varying-axis checks are off.
    return jax.jit(jax.shard_map(jax.vmap(run), mesh=mesh, in_specs=(spec, spec), out_specs=spec,
                                 check_vma=False))


def place(x, devices):
    import jax
    import jax.numpy as jnp

    x = jnp.asarray(x, jnp.float32)
    if len(devices) <= 1:
        return jax.device_put(x, devices[0])
    mesh = jax.sharding.Mesh(devices, ("batch",))
    return jax.device_put(x, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))


def mjx_call(run, args_np, devices):
    """A zero-argument function: the batched ``run`` on inputs already placed on ``devices``."""
    fn = batched(run, devices)
    placed = [place(a, devices) for a in args_np]
    return lambda: fn(*placed)


# --------------------------------------------------------------------------------------------------
# Variants


def _variants():
    """(name, what it changes, option key (see :func:`_options`), step, scan unroll, sharded).

    step: ``mjx`` (``mjx.step``), ``lean`` (:func:`lean_step`), ``controlled`` (``engine.simulate`` with
    the PD policy) or ``lean controlled`` (the same control step on the lean stages).
    """
    return [
        ("shipped", "mjx.step, shipped model (Euler + implicit damping, dense M)", "shipped", "mjx", 1, False),
        ("unused flags off", "disable CONSTRAINT EQUALITY FRICTIONLOSS LIMIT CONTACT WARMSTART REFSAFE "
         "SENSOR FILTERPARENT MIDPHASE ISLAND", "unused off", "mjx", 1, False),
        ("SPRING off", "disable SPRING (no joint has stiffness)", "spring off", "mjx", 1, False),
        ("jacobian dense", "opt.jacobian = DENSE (what AUTO picks for nv < 60: the shipped model again)", "dense",
         "mjx", 1, False),
        ("jacobian sparse", "opt.jacobian = SPARSE", "sparse", "mjx", 1, False),
        ("no EULERDAMP", "disable EULERDAMP (joint damping explicit)", "no eulerdamp", "mjx", 1, False),
        ("implicitfast", "integrator = IMPLICITFAST", "implicitfast", "mjx", 1, False),
        ("scan unroll 4", "lax.scan(unroll=4)", "shipped", "mjx", 4, False),
        ("lean step", "lean_step: only the stages this arm uses, one factorization", "shipped", "lean", 1, False),
        ("lean + sparse", "lean_step, opt.jacobian = SPARSE", "sparse", "lean", 1, False),
        ("sharded", "mjx.step, batch split over the devices (shard_map)", "shipped", "mjx", 1, True),
        ("sharded + sparse", "mjx.step, SPARSE, sharded", "sparse", "mjx", 1, True),
        ("sharded + lean", "lean_step, sharded", "shipped", "lean", 1, True),
        ("sharded + lean + sparse", "lean_step, SPARSE, sharded", "sparse", "lean", 1, True),
        ("controlled", "engine.simulate (PD + bias), shipped model", "shipped", "controlled", 1, False),
        ("controlled + sparse", "engine.simulate, SPARSE", "sparse", "controlled", 1, False),
        ("controlled + sparse, sharded", "engine.simulate, SPARSE, sharded", "sparse", "controlled", 1, True),
        ("lean controlled + sparse, sharded", "the control step on the lean stages, SPARSE, sharded", "sparse",
         "lean controlled", 1, True),
    ]


def _options():
    """Option key -> an in-place edit of an MjModel (applied to the native model, then put on MJX)."""
    import mujoco

    dis = mujoco.mjtDisableBit  # pyright: ignore[reportAttributeAccessIssue]
    unused = (dis.mjDSBL_CONSTRAINT | dis.mjDSBL_EQUALITY | dis.mjDSBL_FRICTIONLOSS | dis.mjDSBL_LIMIT
              | dis.mjDSBL_CONTACT | dis.mjDSBL_WARMSTART | dis.mjDSBL_REFSAFE | dis.mjDSBL_SENSOR
              | dis.mjDSBL_FILTERPARENT | dis.mjDSBL_MIDPHASE | dis.mjDSBL_ISLAND)

    def setter(field, value, add_bits=False):
        def edit(m):
            setattr(m.opt, field, (getattr(m.opt, field) | int(value)) if add_bits else int(value))
        return edit

    return {
        "shipped": lambda m: None,
        "unused off": setter("disableflags", unused, add_bits=True),
        # MJX 3.17's passive() returns zero passive force when SPRING *or* DAMPER is disabled; MuJoCo
        # skips it only when both are, so this one drops the joint damping on the MJX side only.
        "spring off": setter("disableflags", dis.mjDSBL_SPRING, add_bits=True),
        "dense": setter("jacobian", mujoco.mjtJacobian.mjJAC_DENSE),  # pyright: ignore[reportAttributeAccessIssue]
        "sparse": setter("jacobian", mujoco.mjtJacobian.mjJAC_SPARSE),  # pyright: ignore[reportAttributeAccessIssue]
        "no eulerdamp": setter("disableflags", dis.mjDSBL_EULERDAMP, add_bits=True),
        "implicitfast": setter("integrator", mujoco.mjtIntegrator.mjINT_IMPLICITFAST),  # pyright: ignore[reportAttributeAccessIssue]
    }


def run_variants(arm, args, devices, out):
    """Compile every variant, then time them all (and native MuJoCo with each option) interleaved."""
    import mujoco
    import numpy as np
    from mujoco import mjx

    from jaxskill.sim import engine

    B, T = args.variant_batch, max(args.variant_steps, MATCH_STEPS + 1)
    qpos0, ctrl = make_inputs(arm, B, T, seed=1)
    offsets = make_offsets(arm, B, T, seed=1)
    variants = [v for v in _variants() if not v[5] or len(devices) > 1]
    edits, arms, natives, calls = _options(), {}, {}, {}
    for key in dict.fromkeys(v[2] for v in variants):
        native_model = mujoco.MjModel.from_xml_path(str(_arm_xml("ur5")))  # pyright: ignore[reportAttributeAccessIssue]
        edits[key](native_model)
        arms[key] = engine.Arm(model=mjx.put_model(native_model), native=native_model, n_arm=arm.n_arm,
                               ee_site=arm.ee_site, ft_site=arm.ft_site, tool_body=arm.tool_body, home=arm.home)
        natives[key] = Native(native_model, args.threads)
        calls["native " + key] = native_call(natives[key], qpos0, ctrl)
    for name, _, key, step, unroll, sharded in variants:
        devs = devices if sharded else devices[:1]
        a = arms[key]
        if step in ("mjx", "lean"):
            run = physics_fn(a.model, mjx_step if step == "mjx" else lean_step, unroll)
            calls[name] = mjx_call(run, (qpos0, ctrl), devs)
        else:
            run = controlled_fn(a, a.model, PD_KP, PD_KD, lean=step == "lean controlled")
            calls[name] = mjx_call(run, (qpos0, offsets), devs)
    print(f"\nVariants: batch {B}, {T} steps, {len(calls)} contenders compiled, then timed interleaved "
          f"({args.repeats} rounds) ...", flush=True)
    res = race(calls, args.repeats)
    for nat in natives.values():
        nat.close()
    base: dict[str, Any] = {"mjx": res["shipped"][1]}
    base["controlled"] = res["controlled"][1] if "controlled" in res else None
    rows = []
    print(f"MJX against native MuJoCo (open loop) with the same option; match: max |qpos - native| after "
          f"{MATCH_STEPS} steps <= {MATCH_TOL:g} rad (controlled: against engine.native_step, arm 0, every "
          f"step up to {MATCH_STEPS}); 'vs shipped': against mjx.step (controlled rows: engine.simulate) "
          "on the shipped model")
    print("| variant | change | MJX steps/s | vs shipped | native steps/s (same option) | ratio | compile s "
          "| max abs dq | match |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, what, key, step, *_ in variants:
        compile_s, t_mjx, q_mjx = res[name]
        t_nat, q_nat = res["native " + key][1:]
        if step in ("mjx", "lean"):
            err = float(np.max(np.abs(q_mjx[:, MATCH_STEPS - 1] - q_nat[:, MATCH_STEPS - 1])))
            ref = base["mjx"]
        else:
            err = check_controlled(arms[key], PD_KP, PD_KD, MATCH_STEPS + 1, q_mjx[0], qpos0[0], offsets[0])
            ref = base["controlled"] or base["mjx"]
        sps, nsps, ratio = figures(B * T, t_mjx, t_nat)
        speedup = figures(1.0, t_mjx, ref)[2]  # per-round, like the ratio
        row = {"variant": name, "change": what, "option": key, "step": step, "mjx_steps_per_s": sps,
               "speedup_vs_shipped": speedup, "native_steps_per_s": nsps, "ratio": ratio,
               "compile_s": compile_s, "max_abs_dq_100": err, "match": err <= MATCH_TOL, "mjx_round_s": t_mjx}
        rows.append(row)
        print(f"| {name} | {what} | {sps:.3g} | {speedup:.2f}x | {nsps:.3g} | {ratio:.2f} | "
              f"{compile_s:.1f} | {err:.1e} | {'yes' if row['match'] else 'NO'} |", flush=True)
    out["variants"] = rows


def _arm_xml(name):
    from jaxskill.sim import arms

    return arms.xml_path(name)


# --------------------------------------------------------------------------------------------------


def check_controlled(arm, kp, kd, n_steps, q_mjx, qpos0, offsets):
    """max |q| difference over ``n_steps`` observations between MJX (``q_mjx`` (T, n_arm), one arm)
    and ``engine.native_step`` on ``arm.native`` with the same PD policy."""
    import mujoco
    import numpy as np

    from jaxskill.sim import engine

    m, n = arm.native, arm.n_arm
    d = mujoco.MjData(m)  # pyright: ignore[reportAttributeAccessIssue]
    d.qpos[:] = qpos0
    home, kp, kd = np.asarray(arm.home[:n]), np.asarray(kp), np.asarray(kd)
    err = 0.0
    for k in range(n_steps):
        def policy(data, k=k):
            tau = kp * (home + offsets[k] - data.qpos[:n]) - kd * data.qvel[:n] + data.qfrc_bias[:n]
            return tau, np.zeros(m.nv)
        err = max(err, float(np.max(np.abs(d.qpos[:n] - q_mjx[k]))))  # obs.q is the pre-step q
        engine.native_step(m, d, policy)
    return err


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", default="1,64,1024", help="comma-separated batch sizes")
    p.add_argument("--steps", type=int, default=500, help="steps per rollout (2 ms each)")
    p.add_argument("--repeats", type=int, default=5, help="timed rounds (interleaved) after the first call")
    p.add_argument("--threads", type=int, default=usable_cores(), help="native rollout threads (default: all cores)")
    p.add_argument("--host-devices", type=int, default=usable_cores(),
                   help="XLA:CPU host devices for the sharded figures (default: one per core; 1: none)")
    p.add_argument("--no-controlled", action="store_true", help="skip the engine.simulate figures")
    p.add_argument("--variants", action="store_true", help="also measure the model-option variants")
    p.add_argument("--variants-only", action="store_true", help="only the variants table")
    p.add_argument("--variant-batch", type=int, default=1024)
    p.add_argument("--variant-steps", type=int, default=200)
    p.add_argument("--json", default=None, help="write the figures to this file")
    args = p.parse_args(argv)

    use_fast_cpu_flags(host_devices=args.host_devices)  # before JAX starts
    import jax
    import mujoco
    import numpy as np

    from jaxskill.sim import engine

    devices = jax.devices()
    dev = devices[0]
    out = {"backend": jax.default_backend(), "device": str(dev), "device_kind": dev.device_kind,
           "n_devices": len(devices), "xla_flags": os.environ.get("XLA_FLAGS", ""), "cores": usable_cores(),
           "native_threads": args.threads, "jax": jax.__version__, "mujoco": mujoco.__version__,
           "steps": args.steps, "load_average_at_start": os.getloadavg()}
    print(f"JAX {jax.__version__} backend {out['backend']}: {len(devices)} x {dev.device_kind} ({dev}); "
          f"mujoco {mujoco.__version__}; native rollout on {args.threads} threads of {usable_cores()} cores")
    print(f"XLA_FLAGS={out['xla_flags']!r}; load average at start "
          + " ".join(f"{x:.2f}" for x in out["load_average_at_start"])
          + " (other processes on the cores skew native and MJX alike; ratios are taken within one run)")

    arm = engine.load("ur5")
    if args.variants_only:
        run_variants(arm, args, devices, out)
        _write(args.json, out)
        return out

    batches = [int(b) for b in args.batches.split(",")]
    T = args.steps
    native = Native(arm.native, args.threads)
    physics = physics_fn(arm.model, mjx_step)
    controlled = controlled_fn(arm, arm.model, PD_KP, PD_KD)
    rows = []
    for B in batches:
        qpos0, ctrl = make_inputs(arm, B, T)
        offsets = make_offsets(arm, B, T)
        configs = [("vmap", devices[:1])]
        if len(devices) > 1 and B % len(devices) == 0:
            configs.append((f"sharded x{len(devices)}", devices))
        calls: dict[str | tuple[str, str], Any] = {"native": native_call(native, qpos0, ctrl)}
        for label, devs in configs:
            calls["physics", label] = mjx_call(physics, (qpos0, ctrl), devs)
            if not args.no_controlled:
                calls["controlled", label] = mjx_call(controlled, (qpos0, offsets), devs)
        res = race(calls, args.repeats)
        _, t_nat, q_nat = res.pop("native")
        for (kind, label), (c, t, q) in res.items():
            sps, nat, ratio = figures(B * T, t, t_nat)
            row = {"kind": kind, "mjx": label, "batch": B, "mjx_steps_per_s": sps, "native_steps_per_s": nat,
                   "ratio": ratio, "compile_s": c, "mjx_round_s": t, "native_round_s": t_nat}
            if kind == "physics":
                row["max_abs_dq"] = float(np.max(np.abs(q[:, -1] - q_nat[:, -1])))
                note = f"max|dq| vs native {row['max_abs_dq']:.1e}"
            elif label == "vmap" and B == batches[0]:
                row["max_abs_dq"] = check_controlled(arm, PD_KP, PD_KD, min(T, 200), q[0], qpos0[0], offsets[0])
                note = f"max|dq| vs engine.native_step {row['max_abs_dq']:.1e}"
            else:
                note = ""
            rows.append(row)
            print(f"{kind:10s} B={B:5d} {label:11s} MJX {sps:10.4g} steps/s  native {nat:10.4g}  ratio "
                  f"{ratio:5.2f}  compile {c:5.1f} s  {note}", flush=True)
    native.close()
    out["rows"] = rows

    print(f"\nUR5, {T} steps of 2 ms; steps/s = B x {T} / median wall time; ratio = MJX / native, median of "
          "the per-round ratios (native: open-loop rollout, all cores)")
    print("| step | batch | MJX | MJX steps/s | native steps/s | ratio | compile s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['kind']} | {r['batch']} | {r['mjx']} | {r['mjx_steps_per_s']:.3g} | "
              f"{r['native_steps_per_s']:.3g} | {r['ratio']:.2f} | {r['compile_s']:.1f} |")
    if args.variants:
        run_variants(arm, args, devices, out)
    _write(args.json, out)
    return out


def _write(path, out):
    out["load_average_at_end"] = os.getloadavg()
    print("load average at end " + " ".join(f"{x:.2f}" for x in out["load_average_at_end"]))
    if path:
        with open(path, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
