"""The wrist-stiffness paper: wrist stiffness during a tooling task, on a simulated impedance-controlled robot
wrist and a synthetic human.

Robot validation (section 2.3): the wrist is impedance controlled about the RU axis with k = 10 N m/rad,
b = 1.9 N m s/rad and an overlaid torque T0 = 0.5 N m while the FE axis follows pi/6 sin(3t); the tool
presses on a plate whose surface undulates, which moves the RU angle. 20 s are sampled at 100 Hz by
"motion capture" (rotation matrices, with noise) and a loadcell (wrench, with noise). The pipeline is the
paper's: eq. 1 angles from R, eq. 2-3 wrist torques from the loadcell wrench, eq. 6 and 7 regressions.
Paper: k = 10.28, b = 2.02 (eq. 6), k' = 10.34 (eq. 7).

Human part (section 3.2): the same task at 3/5/7/9 N of contact force; forearm activation rises with
the force and wrist stiffness with the activation; the EMG envelope is measured from synthesized sEMG.
Paper (eq. 7): 5.10, 6.07, 7.87, 10.28 N m/rad.

    python experiments/wrist_tooling.py [--seed N] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

PAPER_ROBOT = {"k": 10.28, "b": 2.02, "k_elastic": 10.34, "k_true": 10.0, "b_true": 1.9}
PAPER_HUMAN = {3: 5.10, 5: 6.07, 7: 7.87, 9: 10.28}


def rotation(q_ru, q_fe, q_ps):
    """Hand rotation R = R_x(-q_PS) R_z(q_FE) R_y(q_RU), the sequence eq. 1 inverts."""
    def rx(a):
        c, s = jnp.cos(a), jnp.sin(a)
        return jnp.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a):
        c, s = jnp.cos(a), jnp.sin(a)
        return jnp.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a):
        c, s = jnp.cos(a), jnp.sin(a)
        return jnp.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    return rx(-q_ps) @ rz(q_fe) @ ry(q_ru)


def simulate_wrist(key, *, k, b, t0, duration=20.0, fs=100.0, sim_fs=1000.0, plate_k=40.0,
                   inertia=0.003, torque_noise=0.02, angle_noise=1.5e-4):
    """RU-axis wrist under impedance control against an undulating plate while FE sweeps pi/6 sin(3t).

    Returns ``(R, wrench, R0, delta)`` sampled at ``fs``: measured rotations ``(T, 3, 3)`` and loadcell
    wrenches ``(T, 6)``, plus the loadcell-to-hand rotation and offset.
    """
    n = int(round(duration * sim_fs))
    dt = 1.0 / sim_fs
    k_surf, k_tn, k_an = jax.random.split(key, 3)
    t = jnp.arange(n) * dt
    q_fe = np.pi / 6 * jnp.sin(3 * t)
    # Plate height seen by the tool: a few smooth undulations per sweep plus random roughness.
    rough = jax.random.normal(k_surf, (n,))
    from jaxskill.signals import butter, sosfiltfilt

    rough = sosfiltfilt(butter(2, 2.0, sim_fs), rough)
    rough = rough / jnp.std(rough)
    surface = 0.03 * jnp.sin(5.0 * q_fe * 6 / np.pi) + 0.01 * rough

    def step(state, s):
        q, dq = state
        # robot impedance torque about RU (eq. 4 with q0 = 0) and the plate pushing back
        tau_robot = -(t0 + k * q + b * dq)
        tau_plate = plate_k * (s - q)
        ddq = (tau_robot + tau_plate) / inertia
        dq = dq + dt * ddq
        q = q + dt * dq
        # the loadcell sits between the robot's wrist and the tool: it reads the torque the robot
        # applies, T = T0 + k q + b qdot (eq. 4), in its own frame
        return (q, dq), (q, dq, t0 + k * q + b * dq)

    _, (q_ru, dq_ru, torque_ru) = jax.lax.scan(step, (jnp.asarray(0.0), jnp.asarray(0.0)), surface)
    stride = int(round(sim_fs / fs))
    q_ru, q_fe_s, torque_ru = q_ru[::stride], q_fe[::stride], torque_ru[::stride]
    m = q_ru.shape[0]
    R = jax.vmap(rotation)(q_ru + angle_noise * jax.random.normal(k_an, (m,)), q_fe_s, jnp.zeros(m))
    # Loadcell frame: rotated and offset from the hand; write the wrench the sensor would measure.
    R0 = rotation(0.1, -0.2, 0.3)
    delta = jnp.array([0.0, 0.0, -0.05])
    tau_w = jnp.stack([torque_ru, jnp.zeros(m), jnp.zeros(m)], axis=-1)
    force_w = jnp.tile(jnp.array([0.0, -2.0, 0.0]), (m, 1))
    rr0 = jnp.einsum("tij,jk->tik", R, R0)
    f_l = jnp.einsum("tji,tj->ti", rr0, force_w)
    t_l = jnp.einsum("tji,tj->ti", rr0, tau_w) - jnp.cross(delta, f_l)
    t_l = t_l + torque_noise * jax.random.normal(k_tn, t_l.shape)
    return R, jnp.concatenate([f_l, t_l], axis=-1), R0, delta


def forearm_emg_level(key, activation, fs=1000.0, duration=10.0):
    """Mean MVC-normalized envelope of four synthetic forearm channels held at ``activation``."""
    from jaxskill import signals
    from jaxskill.synth import human

    arm = human.default_subject(n_channels=4)
    n = int(duration * fs)

    def envelope(emg):
        x = signals.sosfiltfilt(signals.butter(4, (10.0, 450.0), fs, "bandpass"), emg)
        return signals.sosfiltfilt(signals.butter(4, 20.0, fs), signals.rectify(x))

    k_task, k_mvc = jax.random.split(key)
    task = envelope(human.synthesize_emg(k_task, arm, jnp.full(n, activation), fs))
    mvc = envelope(human.synthesize_emg(k_mvc, arm, jnp.ones(n), fs))
    return float(jnp.mean(task / jnp.mean(mvc, axis=0)))


def estimate(R, wrench, R0, delta, fs):
    from jaxskill import identify, signals

    q = identify.wrist_angles(R)[:, 0]
    torque = identify.wrench_to_wrist(wrench, R, R0, delta)[:, 3]
    qdot = signals.savgol(q, 15, 3, 1, 1.0 / fs)  # 150 ms: noise vs. smoothing bias
    period = int(round(2 * np.pi / 3 * fs))
    visco = identify.fit_joint_impedance(torque, q, qdot, period=period)
    elastic = identify.fit_joint_impedance(torque, q, period=period)
    return float(visco.k), float(visco.b), float(elastic.k)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="accepted for symmetry; the run is already small")
    parser.add_argument("--out", type=Path, default=Path("runs/wrist_tooling"))
    args = parser.parse_args(argv)
    from jaxskill.io import atomic_write

    key = jax.random.PRNGKey(args.seed)
    fs = 100.0
    R, W, R0, delta = simulate_wrist(key, k=10.0, b=1.9, t0=0.5)
    k, b, k_el = estimate(R, W, R0, delta, fs)
    lines = ["Robot validation (RU axis, preset k = 10 N m/rad, b = 1.9 N m s/rad)",
             f"{'':>8} {'k (eq.6)':>10} {'b (eq.6)':>10} {'k (eq.7)':>10}",
             f"{'paper':>8} {PAPER_ROBOT['k']:10.2f} {PAPER_ROBOT['b']:10.2f} {PAPER_ROBOT['k_elastic']:10.2f}",
             f"{'ours':>8} {k:10.2f} {b:10.2f} {k_el:10.2f}",
             f"errors: k {abs(k / 10 - 1):.2%}, b {abs(b / 1.9 - 1):.2%}, k' {abs(k_el / 10 - 1):.2%}", ""]
    # Human: to hold a larger contact force the forearm muscles (ECR, ECU, FCR, FCU) activate more,
    # and wrist stiffness follows the activation (a line through the paper's end points). The EMG column
    # is measured: synthesized sEMG through the wrist-stiffness paper's pipeline (band-pass 10-450 Hz, rectification,
    # 4th-order 20 Hz low-pass, normalization by the MVC envelope).
    human = {}
    lines.append("Human wrist, eq. 7 stiffness (N m/rad) per contact force; EMG = mean normalized envelope")
    lines.append(f"{'force':>6} {'paper':>8} {'ours':>8} {'true':>8} {'EMG':>8}")
    for i, force in enumerate((3, 5, 7, 9)):
        activation = 0.05 + 0.04 * force
        k_true = 5.10 + (10.28 - 5.10) * (activation - 0.17) / (0.41 - 0.17)
        R, W, R0, delta = simulate_wrist(jax.random.fold_in(key, i + 1), k=k_true, b=0.19 * k_true,
                                         t0=0.05 * force)
        _, _, k_h = estimate(R, W, R0, delta, fs)
        emg = forearm_emg_level(jax.random.fold_in(key, 100 + i), activation)
        human[force] = {"paper": PAPER_HUMAN[force], "ours": k_h, "true": k_true, "emg": emg,
                        "true_activation": activation}
        lines.append(f"{force:>5}N {PAPER_HUMAN[force]:8.2f} {k_h:8.2f} {k_true:8.2f} {emg:8.3f}")
    text = "\n".join(lines)
    args.out.mkdir(parents=True, exist_ok=True)
    results = {"robot": {"k": k, "b": b, "k_elastic": k_el, "paper": PAPER_ROBOT}, "human": human}
    atomic_write(args.out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(results, indent=2)))
    print(text)
    print(f"\nwrote {args.out / 'results.json'}")
    return results


if __name__ == "__main__":
    main()
