"""TCN-PINN train step: jaxskill's jitted step (Equinox + Optax) against the same network and loss in PyTorch.

Both sides train Srivastava's TCN-PINN (Table I): a window (B, 49, 37) -> 1x1 conv to 128 channels -> four
residual blocks (causal conv k=3, dilation 1/2/4/8 -> GroupNorm(1, 128) -> SiLU -> Dropout(0.1), twice,
plus the residual) -> mean over time -> three heads Linear(128, 128)-SiLU-Dropout(0.2)-Linear(128, 1) ->
Softplus -> [M, D, K]. The loss is eq. 6: the data loss of eq. 7 (median-normalized targets, asymmetric
tau = 0.6, beta = 0.1, equal weights) plus lambda (cosine warm-up to 0.4 over 100 steps) times the
physics loss of eq. 8 (excitation weights), on inputs z-scored inside the step; Adam, lr 1e-3.

* jax: ``jaxskill.pinn.training.make_train_step`` (the library's own step: ``jax.jit`` over the model's arrays),
  float32;
* torch eager: ``nn.Module`` + ``torch.optim.Adam`` with ``zero_grad(set_to_none=True)``, ``backward()``,
  ``step()``, float32, ``torch.set_num_threads`` = the cores JAX uses;
* torch compiled (``--torch-compile``, optional): the same network through ``torch.compile`` (the optimizer
  stays eager), given up on if compiling takes longer than ``--compile-budget`` seconds.

Both start from the same weights (the JAX initialization copied into torch) and see the same batch. After a
warm-up (JAX compiles; torch runs a few steps) the contenders are timed in interleaved rounds of
``--steps / --rounds`` steps each, every step on its own clock (outputs ready before the clock stops), so
load from other processes hits all of them. Printed: the median ms per step and ratio = torch / jax, the ratio
of the 10th percentiles (the least disturbed steps), and on the CPU a probe of the machine's state before and
after the race (matmul GFLOP/s in both frameworks, copy GB/s), since these shared machines move the ratio.

On the CPU the process keeps freed memory in glibc's heap, as jaxskill's network-training entry points do
(``jaxskill.platform.keep_freed_memory``): both frameworks then reuse their large blocks instead of
page-faulting them in again each step. ``--system-malloc`` leaves glibc's defaults, to see what that is worth.

``--check``: with the weights copied, both forwards at inference (no dropout) on the batch: max |diff| of the
(B, 3) outputs, of the three losses and of the gradients (relative to each tensor's largest entry).

    PYTHONPATH=. python benchmarks/pinn.py [--steps 30] [--rounds 3] [--batch 64] [--check] [--json F]
    PYTHONPATH=. python benchmarks/pinn.py --device gpu    # JAX's default GPU backend, torch on cuda
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import time
from pathlib import Path

from jaxskill.platform import keep_freed_memory, usable_cores, use_fast_cpu_flags

LR = 1e-3
LAM_MAX = 0.4
WARMUP_STEPS = 100
DILATIONS = (1, 2, 4, 8)
HIDDEN = 128
TAU, BETA, EPS_DATA, EPS_EXC = 0.6, 0.1, 1e-6, 1e-12  # the defaults of jaxskill.pinn.models' losses


def lam_at(step: int) -> float:
    """``physics_weight(step, WARMUP_STEPS, LAM_MAX)`` in plain Python (the torch side's lambda)."""
    u = min(max(step / max(WARMUP_STEPS, 1), 0.0), 1.0)
    return LAM_MAX * 0.5 * (1.0 - math.cos(math.pi * u))


# --------------------------------------------------------------------------------------------------
# The batch (numpy, float32), shared by both sides


def make_batch(batch: int, window: int, channels: int, seed: int = 0) -> dict:
    """Synthetic windows: inputs with per-channel offsets and scales, a decaying pulse response along the
    pulse axis (acceleration, velocity, displacement) and the force of eq. 5 with noise, targets [M, D, K]
    in the ranges of an arm's endpoint impedance. Also the normalization statistics of the batch."""
    import numpy as np

    rng = np.random.default_rng(seed)
    t = np.arange(window) / 200.0
    x = rng.normal(rng.uniform(-2, 2, channels), rng.uniform(0.1, 5, channels), (batch, window, channels))
    y = np.column_stack([rng.uniform(0.5, 3.0, batch), rng.uniform(5.0, 50.0, batch), rng.uniform(100, 1000, batch)])
    freq = rng.uniform(3.0, 8.0, (batch, 1))
    disp = 0.005 * np.exp(-t / 0.08) * np.sin(2 * np.pi * freq * t)
    vel = np.gradient(disp, t, axis=1)
    acc = np.gradient(vel, t, axis=1)
    force = y[:, :1] * acc + y[:, 1:2] * vel + y[:, 2:3] * disp + 0.05 * rng.standard_normal((batch, window))
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    return {"x": f32(x), "y": f32(y), "acc": f32(acc), "vel": f32(vel), "disp": f32(disp), "force": f32(force),
            "mean": f32(x.mean(axis=(0, 1))), "std": f32(x.std(axis=(0, 1))), "median": f32(np.median(y, axis=0)),
            "f_scale": f32(np.median(np.abs(force))), "channels": tuple(range(channels))}


# --------------------------------------------------------------------------------------------------
# JAX side: the library's step


class JaxSide:
    def __init__(self, data: dict, seed: int = 0):
        import equinox as eqx
        import jax
        import jax.numpy as jnp
        import optax

        from jaxskill.pinn.models import CHANNELS_PINN, TCNPINN
        from jaxskill.pinn.training import Batch, Normalization, make_train_step

        self.jax, self.jnp, self.eqx = jax, jnp, eqx
        a = lambda k: jnp.asarray(data[k], jnp.float32)  # noqa: E731
        self.norm = Normalization(a("mean"), a("std"), a("median"), a("f_scale"), channels=data["channels"])
        self.batch = Batch(a("x"), a("y"), a("acc"), a("vel"), a("disp"), a("force"))
        self.model = TCNPINN(jax.random.PRNGKey(seed), n_channels=CHANNELS_PINN)
        self.initial_model = self.model
        optimizer = optax.adam(LR)
        self.opt_state = optimizer.init(eqx.filter(self.model, eqx.is_array))
        self.train_step = make_train_step(optimizer, lam_max=LAM_MAX, warmup_steps=WARMUP_STEPS)
        self.i = 0
        self.losses = None

    def step(self):
        jax, jnp = self.jax, self.jnp
        i = self.i
        self.model, _, self.opt_state, self.losses = self.train_step(
            self.model, None, self.opt_state, self.norm, self.batch, jnp.asarray(i, jnp.int32), jax.random.PRNGKey(i))
        jax.block_until_ready(self.eqx.filter((self.model, self.opt_state, self.losses), self.eqx.is_array))
        self.i += 1

    def last_losses(self):
        assert self.losses is not None, "call step() first"
        return [float(v) for v in self.losses]


def jax_parameters(model) -> dict:
    """The TCN-PINN's arrays (or gradients: any pytree shaped like the model) under the torch module's
    parameter names, in torch's shapes (Equinox's conv bias is (out, 1), torch's (out,))."""
    enc = model.encoder
    out = {"proj.weight": enc.proj.weight, "proj.bias": enc.proj.bias[:, 0]}
    for b, block in enumerate(enc.blocks):
        for j in (1, 2):
            conv, norm = getattr(block, f"conv{j}").conv, getattr(block, f"norm{j}")
            out[f"blocks.{b}.conv{j}.conv.weight"] = conv.weight
            out[f"blocks.{b}.conv{j}.conv.bias"] = conv.bias[:, 0]
            out[f"blocks.{b}.norm{j}.weight"] = norm.weight
            out[f"blocks.{b}.norm{j}.bias"] = norm.bias
    for h, head in enumerate(model.heads):
        for lin in ("lin1", "lin2"):
            out[f"heads.{h}.{lin}.weight"] = getattr(head, lin).weight
            out[f"heads.{h}.{lin}.bias"] = getattr(head, lin).bias
    return out


def check_jax_structure(model):
    """Refuse to compare against a JAX model whose layout differs from the torch mirror."""
    enc = model.encoder
    pads = [(blk.conv1.pad, blk.conv2.pad) for blk in enc.blocks]
    want = [(2 * d, 2 * d) for d in DILATIONS]
    if pads != want or len(model.heads) != 3 or enc.act_name != "silu":
        raise RuntimeError(f"jaxskill's TCNPINN changed (causal pads {pads}, want {want}; {len(model.heads)} heads; "
                           f"activation {enc.act_name}); update benchmarks/pinn.py's torch mirror.")
    rates = {blk.dropout.p for blk in enc.blocks}, {h.dropout.p for h in model.heads}
    if rates != ({0.1}, {0.2}):
        raise RuntimeError(f"jaxskill's TCNPINN dropout rates changed: {rates}.")


# --------------------------------------------------------------------------------------------------
# PyTorch side: the same network and loss


def torch_network(torch, n_channels: int):
    nn, F = torch.nn, torch.nn.functional

    class CausalConv(nn.Module):
        def __init__(self, channels, dilation):
            super().__init__()
            self.pad = 2 * dilation  # (k - 1) d on the left only
            self.conv = nn.Conv1d(channels, channels, 3, dilation=dilation)

        def forward(self, x):
            return self.conv(F.pad(x, (self.pad, 0)))

    class Block(nn.Module):
        def __init__(self, channels, dilation):
            super().__init__()
            self.conv1, self.conv2 = CausalConv(channels, dilation), CausalConv(channels, dilation)
            self.norm1, self.norm2 = nn.GroupNorm(1, channels), nn.GroupNorm(1, channels)
            self.dropout = nn.Dropout(0.1)

        def forward(self, x):
            h = self.dropout(F.silu(self.norm1(self.conv1(x))))
            h = self.dropout(F.silu(self.norm2(self.conv2(h))))
            return x + h

    class Head(nn.Module):
        def __init__(self, d_in, d_hidden):
            super().__init__()
            self.lin1, self.lin2 = nn.Linear(d_in, d_hidden), nn.Linear(d_hidden, 1)
            self.dropout = nn.Dropout(0.2)

        def forward(self, h):
            return self.lin2(self.dropout(F.silu(self.lin1(h))))

    class TCNPINN(nn.Module):
        def __init__(self):
            super().__init__()
            self.proj = nn.Conv1d(n_channels, HIDDEN, 1)
            self.blocks = nn.ModuleList([Block(HIDDEN, d) for d in DILATIONS])
            self.heads = nn.ModuleList([Head(HIDDEN, HIDDEN) for _ in range(3)])

        def forward(self, x):  # (B, T, C) -> (B, 3)
            h = self.proj(x.transpose(1, 2))
            for block in self.blocks:
                h = block(h)
            h = h.mean(dim=2)  # global average pooling over time
            return F.softplus(torch.cat([head(h) for head in self.heads], dim=1))

    return TCNPINN()


def torch_objective(torch, net, t: dict, lam: float):
    """Eq. 6 as jaxskill.pinn.training.objective computes it: ``(total, data, phys)``."""
    x = (t["x"].index_select(-1, t["channels"]) - t["mean"]) / t["std"]
    pred = net(x)
    median = t["median"]
    # eq. 7 (models.data_loss): y = prediction, y_hat = target, both over the median
    y, y_hat = pred / median, t["y"] / median
    err = (y - y_hat).abs()
    alpha = torch.where(y < y_hat, TAU, 1.0 - TAU)
    l_data = (alpha * err / (y_hat.abs() + EPS_DATA) + BETA * err).mean(dim=0).mean()  # equal weights
    # eq. 8 (models.physics_loss, reconstructed_force, excitation_weights)
    acc, vel, disp = t["acc"], t["vel"], t["disp"]
    recon = pred[:, 0:1] * acc + pred[:, 1:2] * vel + pred[:, 2:3] * disp
    resid = (recon - t["force"]) / t["f_scale"]
    w_acc, w_vel, w_disp = (s.abs() / (s.abs().mean() + EPS_EXC) for s in (acc, vel, disp))
    wt = w_acc + w_vel + w_disp
    wt = wt / (wt.mean() + EPS_EXC)
    l_phys = (resid**2 * wt).mean()
    return l_data + lam * l_phys, l_data, l_phys, pred


class TorchSide:
    def __init__(self, torch, data: dict, net, device: str):
        self.torch, self.device, self.net = torch, device, net
        self.t = {k: torch.from_numpy(data[k]).to(device) for k in
                  ("x", "y", "acc", "vel", "disp", "force", "mean", "std", "median", "f_scale")}
        self.t["channels"] = torch.tensor(data["channels"], dtype=torch.long, device=device)
        self.net.train()
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=LR)
        self.i = 0
        self.losses = None

    def step(self):
        total, l_data, l_phys, _ = torch_objective(self.torch, self.net, self.t, lam_at(self.i))
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        if self.device == "cuda":
            self.torch.cuda.synchronize()
        self.losses = (total.detach(), l_data.detach(), l_phys.detach())
        self.i += 1

    def last_losses(self):
        assert self.losses is not None, "call step() first"
        return [float(v) for v in self.losses]


def copy_weights(torch, jax_model, net):
    import numpy as np

    src = jax_parameters(jax_model)
    names = {n for n, _ in net.named_parameters()}
    if names != set(src):
        raise RuntimeError(f"parameter names differ: torch only {sorted(names - set(src))}, "
                           f"jax only {sorted(set(src) - names)}")
    with torch.no_grad():
        for name, p in net.named_parameters():
            value = torch.from_numpy(np.array(src[name], np.float32))
            if value.shape != p.shape:
                raise RuntimeError(f"{name}: jax shape {tuple(value.shape)}, torch {tuple(p.shape)}")
            p.copy_(value)


# --------------------------------------------------------------------------------------------------
# --check: forwards, losses and gradients at inference from the same weights


def cross_check(torch, js: JaxSide, ts: TorchSide, step: int = 50) -> dict:
    import numpy as np

    eqx, jax, jnp = js.eqx, js.jax, js.jnp
    from jaxskill.pinn.models import apply
    from jaxskill.pinn.training import objective

    model, key = js.initial_model, jax.random.PRNGKey(0)
    lam = lam_at(step)
    pred_j = np.asarray(apply(model, None, js.norm(js.batch.x), key, inference=True)[0])
    grad_fn = eqx.filter_value_and_grad(objective, has_aux=True)
    (tot_j, (dat_j, phy_j, _)), g_model = grad_fn(model, None, js.norm, js.batch, key, jnp.float32(lam),
                                                  inference=True)
    loss_j = np.array([tot_j, dat_j, phy_j], np.float64)
    grads_j = {k: np.asarray(v) for k, v in jax_parameters(g_model).items()}

    net = ts.net
    net.eval()
    net.zero_grad(set_to_none=True)
    tot_t, dat_t, phy_t, pred_t = torch_objective(torch, net, ts.t, lam)
    tot_t.backward()
    net.train()
    pred_t = pred_t.detach().cpu().numpy()
    loss_t = np.array([float(v.detach()) for v in (tot_t, dat_t, phy_t)])
    grad_rel = 0.0
    worst = ""
    for name, p in net.named_parameters():
        g_t, g_j = p.grad.detach().cpu().numpy(), grads_j[name]
        rel = float(np.max(np.abs(g_t - g_j)) / max(np.max(np.abs(g_j)), 1e-30))
        if rel >= grad_rel:
            grad_rel, worst = rel, name
    net.zero_grad(set_to_none=True)
    out = {"lam": lam, "pred_max_abs_diff": float(np.max(np.abs(pred_t - pred_j))),
           "pred_max_rel_diff": float(np.max(np.abs(pred_t - pred_j) / np.abs(pred_j))),
           "loss_jax": loss_j.tolist(), "loss_torch": loss_t.tolist(),
           "loss_max_abs_diff": float(np.max(np.abs(loss_t - loss_j))),
           "loss_max_rel_diff": float(np.max(np.abs(loss_t - loss_j) / np.abs(loss_j))),
           "grad_max_rel_diff": grad_rel, "grad_worst_tensor": worst}
    print(f"check (inference, same weights, lambda {lam:.3f}): outputs (B, 3) max |diff| "
          f"{out['pred_max_abs_diff']:.2e} (rel {out['pred_max_rel_diff']:.1e}); losses total/data/phys jax "
          + "/".join(f"{v:.6g}" for v in loss_j) + "  torch " + "/".join(f"{v:.6g}" for v in loss_t)
          + f", max |diff| {out['loss_max_abs_diff']:.2e} (rel {out['loss_max_rel_diff']:.1e}); gradients max "
          f"|diff| / max |g| {grad_rel:.1e} ({worst})")
    return out


# --------------------------------------------------------------------------------------------------
# Timing


class _Timeout(Exception):
    pass


def warm_up(name, side, steps, budget_s=None):
    """Run ``steps`` steps; returns the seconds of the first (the compile for JAX and torch.compile)."""
    if budget_s is not None and hasattr(signal, "SIGALRM"):
        def on_alarm(signum, frame):
            raise _Timeout(f"{name}: warm-up exceeded {budget_s} s")

        previous = signal.signal(signal.SIGALRM, on_alarm)
        signal.alarm(int(budget_s))
    try:
        t0 = time.perf_counter()
        side.step()
        first = time.perf_counter() - t0
        for _ in range(steps - 1):
            side.step()
    finally:
        if budget_s is not None and hasattr(signal, "SIGALRM"):
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
    return first


def machine_probe(torch, reps: int = 200) -> dict:
    """How fast the machine is right now, for reading the ratio: the median GFLOP/s of a float32
    (3136, 384) x (384, 128) product (the shape of one of the step's convolutions as a matmul over its three
    taps) in JAX and in torch, and the GB/s of copying 64 MiB in numpy. The machines here are shared, and the
    ratio moves with their state (1.2x to 1.8x for one build of the step), so every run records it next to the ratio."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    flop = 2.0 * 3136 * 384 * 128
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((3136, 384), np.float32), rng.standard_normal((384, 128), np.float32)

    def median_s(fn):
        fn()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return statistics.median(times)

    out = {}
    ja, jb = jnp.asarray(a), jnp.asarray(b)
    dot = jax.jit(jnp.dot)
    out["jax_matmul_gflops"] = flop / median_s(lambda: dot(ja, jb).block_until_ready()) / 1e9
    if torch is not None:
        ta, tb = torch.from_numpy(a), torch.from_numpy(b)
        out["torch_matmul_gflops"] = flop / median_s(lambda: torch.mm(ta, tb)) / 1e9
    src = np.ones(16 * 2**20, np.float32)
    dst = np.empty_like(src)
    out["copy_gbs"] = 2 * src.nbytes / median_s(lambda: np.copyto(dst, src)) / 1e9  # read + write
    return out


def describe_probe(probe: dict) -> str:
    """One line of :func:`machine_probe`'s readings."""
    parts = [f"matmul jax {probe['jax_matmul_gflops']:.0f}"]
    if "torch_matmul_gflops" in probe:
        parts.append(f"torch {probe['torch_matmul_gflops']:.0f}")
    return " / ".join(parts) + f" GFLOP/s, copy {probe['copy_gbs']:.1f} GB/s"


def race(sides: dict, rounds: int, per_round: int) -> dict:
    """Per-step seconds of each side; the rounds are interleaved (``per_round`` steps of each in turn)."""
    times = {name: [[] for _ in range(rounds)] for name in sides}
    for r in range(rounds):
        for name, side in sides.items():
            for _ in range(per_round):
                t0 = time.perf_counter()
                side.step()
                times[name][r].append(time.perf_counter() - t0)
    return times


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=30, help="timed steps per contender (split into --rounds)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    p.add_argument("--batch", type=int, default=64, help="windows per batch")
    p.add_argument("--warmup", type=int, default=5, help="untimed steps per contender first (JAX: incl. compile)")
    p.add_argument("--device", choices=("cpu", "gpu"), default="cpu",
                   help="cpu: XLA:CPU and torch CPU threads; gpu: JAX's default (GPU) backend and torch on cuda")
    p.add_argument("--threads", type=int, default=usable_cores(),
                   help="torch intra-op threads (default: the cores XLA:CPU uses)")
    p.add_argument("--torch-compile", action="store_true", help="also time the network through torch.compile")
    p.add_argument("--compile-budget", type=float, default=120.0, help="give torch.compile up after this many s")
    p.add_argument("--check", action="store_true", help="cross-check outputs, losses and gradients first")
    p.add_argument("--json", default=None, help="write the figures to this file")
    p.add_argument("--system-malloc", action="store_true",
                   help="CPU: leave glibc's allocator settings as they are (default: keep freed memory in the heap, "
                        "as jaxskill's network-training entry points do; it applies to both frameworks)")
    args = p.parse_args(argv)
    if args.steps < 1 or args.rounds < 1 or args.warmup < 1 or args.batch < 1:
        p.error("--steps, --rounds, --warmup and --batch must be >= 1")

    if args.device == "cpu":
        # before JAX starts; the network trains faster with XLA's fusion emitters
        use_fast_cpu_flags(mjx=False, keep_memory=False)
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
    kept = args.device == "cpu" and not args.system_malloc and keep_freed_memory()
    import jax

    from jaxskill.io import atomic_write
    from jaxskill.pinn.models import CHANNELS_PINN, WINDOW

    try:
        import torch  # pyright: ignore[reportMissingImports]  (the optional bench extra)
    except ImportError:
        torch = None
        print("PyTorch is not installed: timing JAX alone. For the baseline install the bench extra: "
              "pip install -e '.[bench]'  (torch==2.13.0)")
    if torch is not None and args.device == "gpu" and not torch.cuda.is_available():
        print(f"torch {torch.__version__} has no CUDA device here: timing JAX alone.")
        torch = None

    dev = jax.devices()[0]
    per_round = max(1, math.ceil(args.steps / args.rounds))
    out = {"backend": jax.default_backend(), "device": str(dev), "device_kind": dev.device_kind, "jax": jax.__version__,
           "torch": None if torch is None else torch.__version__, "xla_flags": os.environ.get("XLA_FLAGS", ""),
           "allocator": "freed memory kept" if kept else "system defaults",
           "cores": usable_cores(), "batch": args.batch, "rounds": args.rounds, "steps_per_round": per_round,
           "load_average_at_start": os.getloadavg()}
    if torch is not None and args.device == "cpu":
        torch.set_num_threads(args.threads)
        out["torch_threads"] = torch.get_num_threads()
    print(f"JAX {jax.__version__} on {out['backend']} ({dev.device_kind}), "
          + (f"torch {torch.__version__} " + (f"on {out['torch_threads']} threads" if args.device == "cpu" else
                                              "on cuda") if torch is not None else "no torch")
          + f"; {usable_cores()} usable cores; XLA_FLAGS={out['xla_flags']!r}; allocator: {out['allocator']}"
          + "; load average "
          + " ".join(f"{x:.2f}" for x in out["load_average_at_start"]))

    data = make_batch(args.batch, WINDOW, CHANNELS_PINN)
    js = JaxSide(data)
    check_jax_structure(js.model)
    sides: dict[str, JaxSide | TorchSide] = {"jax": js}
    notes = []
    if torch is not None:
        torch.manual_seed(0)
        device = "cuda" if args.device == "gpu" else "cpu"
        net = torch_network(torch, CHANNELS_PINN).to(device)
        copy_weights(torch, js.model, net)
        ts = TorchSide(torch, data, net, device)
        if args.check:
            out["check"] = cross_check(torch, js, ts)
        sides["torch eager"] = ts
        if args.torch_compile:
            import copy

            compiled_net = copy.deepcopy(net)
            sides["torch compiled"] = TorchSide(torch, data, torch.compile(compiled_net), device)
    elif args.check:
        notes.append("--check needs torch; skipped")

    first = {}
    for name in list(sides):
        budget = args.compile_budget if name == "torch compiled" else None
        try:
            first[name] = warm_up(name, sides[name], args.warmup, budget)
        except Exception as exc:  # torch.compile may fail offline (no compiler, no cache) or run too long
            if name != "torch compiled":
                raise
            del sides[name]
            msg = f"torch.compile skipped: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            notes.append(msg[:300])
            print(msg[:300])
    if args.torch_compile and "torch compiled" in sides:
        notes.append(f"torch.compile worked (first step {first['torch compiled']:.1f} s)")
    elif not args.torch_compile and torch is not None:
        notes.append("torch.compile not tried (pass --torch-compile)")

    cpu_probe = args.device == "cpu"
    if cpu_probe:
        out["probe_before"] = machine_probe(torch)
    times = race(sides, args.rounds, per_round)
    if cpu_probe:
        out["probe_after"] = machine_probe(torch)
    rows = {}
    for name, per in times.items():
        flat = [t for r in per for t in r]
        rows[name] = {"median_ms": 1e3 * statistics.median(flat), "min_ms": 1e3 * min(flat),
                      "p10_ms": 1e3 * statistics.quantiles(flat, n=10)[0] if len(flat) > 1 else 1e3 * flat[0],
                      "max_ms": 1e3 * max(flat), "round_median_ms": [1e3 * statistics.median(r) for r in per],
                      "first_step_s": first[name], "steps": len(flat), "last_losses": sides[name].last_losses()}
    for name in rows:
        if name != "jax":
            rows[name]["ratio_vs_jax"] = rows[name]["median_ms"] / rows["jax"]["median_ms"]
            rows[name]["p10_ratio_vs_jax"] = rows[name]["p10_ms"] / rows["jax"]["p10_ms"]
            rows[name]["round_ratios"] = [a / b for a, b in zip(rows[name]["round_median_ms"],
                                                                 rows["jax"]["round_median_ms"])]
    out["rows"] = rows
    out["notes"] = notes

    print(f"\nTCN-PINN train step, batch {args.batch} x {WINDOW} x {CHANNELS_PINN}, float32; median of "
          f"{args.rounds} interleaved rounds x {per_round} steps; ratio = torch / jax (target >= 1.5x)")
    print("| contender | median ms/step | min | max | per-round medians | first step s | ratio |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        ratio = f"{r['ratio_vs_jax']:.2f}x" if "ratio_vs_jax" in r else "1"
        print(f"| {name} | {r['median_ms']:.2f} | {r['min_ms']:.2f} | {r['max_ms']:.2f} | "
              + " / ".join(f"{v:.2f}" for v in r["round_median_ms"]) + f" | {r['first_step_s']:.2f} | {ratio} |")
    for name, r in rows.items():
        if "ratio_vs_jax" in r:
            verdict = "met" if r["ratio_vs_jax"] >= 1.5 else "missed"
            print(f"jax speed-up over {name}: {r['ratio_vs_jax']:.2f}x per step (target >= 1.5x: {verdict}; < 1: "
                  f"jax is slower); per-round ratios " + " / ".join(f"{v:.2f}" for v in r["round_ratios"]))
            # other tenants' load slows torch's many eager passes more than jax's fused step, which lifts the
            # median ratio on a busy machine; the fastest tenth of each side's steps is the least disturbed
            print(f"  ratio of the 10th percentiles (the least disturbed steps): {r['p10_ratio_vs_jax']:.2f}x "
                  f"({r['p10_ms']:.1f} against {rows['jax']['p10_ms']:.1f} ms)")
    if torch is not None and args.device == "cpu":
        print(f"torch threads: {out['torch_threads']} (XLA:CPU: {usable_cores()} usable cores)")
    if cpu_probe:
        print(f"machine state before the race: {describe_probe(out['probe_before'])}; after: "
              f"{describe_probe(out['probe_after'])} (on an idle machine, 2026-12-18: torch 110-130 GFLOP/s)")
    for note in notes:
        print(note)
    out["load_average_at_end"] = os.getloadavg()
    print("load average at end " + " ".join(f"{x:.2f}" for x in out["load_average_at_end"]))
    if args.json:
        atomic_write(args.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2, default=float)))
    return out


if __name__ == "__main__":
    main()
