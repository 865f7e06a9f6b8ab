import contextlib
import os
from pathlib import Path
from typing import NamedTuple

from jaxskill.platform import use_fast_cpu_flags

# The suite is compile-bound: ~70 % of its CPU time is XLA:CPU compiling small programs, and LLVM's
# optimization passes are about half of that. At -O0 the compiled code runs slower, which the tests' small
# sizes barely feel (the fast suite's CPU time fell by a quarter). A user's own setting wins.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()
use_fast_cpu_flags()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

# One persistent compilation cache for the test processes (both xdist workers, the CLI subprocesses, the fast
# and the slow suite): a program compiled once is loaded, not compiled again. JAX_COMPILATION_CACHE_DIR moves
# it; an empty value turns it off.
_CACHE = os.environ.get("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "jax"))
if _CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE  # inherited by the subprocesses the tests start
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist turns the groups into its scheduling scopes
def pytest_collection_modifyitems(config, items):
    """Send the tests of a module that use one of its module-scoped fixtures to one worker (``make test-slow``
    runs ``-n 2 --dist loadgroup``), so each such fixture is built once rather than once per worker: the
    costly ones simulate datasets or start child processes (30-200 s each). ``make test`` runs ``--dist
    loadfile``: a file's tests share one worker's compiled programs (15 % less CPU than loadgroup)."""
    for item in items:
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(d and d[-1].scope == "module" for d in (defs.get(n) for n in item.fixturenames)):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


@contextlib.contextmanager
def float64(enabled: bool = True):
    """JAX in float64 inside the block, the previous setting after it: the suite's one switch of x64 (for
    module-scoped fixtures; a test takes the ``x64`` fixture)."""
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", enabled)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", prev)


@pytest.fixture
def x64():
    """Run a test in float64 (references are float64 numpy/scipy)."""
    with float64():
        yield


_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def count_traces():
    """Count what JAX traces and compiles inside the block: ``{"traces": n, "compiles": m}`` (every jit trace to a
    jaxpr and every XLA compile, op-by-op dispatch included)."""
    box = {"traces": 0, "compiles": 0}

    def listener(event, duration, **kwargs):
        if event == _TRACE_EVENT:
            box["traces"] += 1
        elif event == _COMPILE_EVENT:
            box["compiles"] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield box
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def assert_no_retrace(fn, *args, **kwargs):
    """A public kernel called the way a user calls it, twice with the same shapes: the second call traces and
    compiles nothing (it is compiled once, the configuration handled as static). Returns the first result."""
    out = jax.block_until_ready(fn(*args, **kwargs))
    with count_traces() as box:
        jax.block_until_ready(fn(*args, **kwargs))
    assert box == {"traces": 0, "compiles": 0}, f"{getattr(fn, '__name__', fn)} retraced on a second call: {box}"
    return out


@contextlib.contextmanager
def raises_naming(name: str, match: str, error: type[Exception] = ValueError):
    """The library's own ``error`` matching ``match`` for a bad ``name``; or, where the argument's annotation
    already rules the value out (a ``Literal`` option), the TypeError of the tests' run-time type checking,
    which names ``name`` first (users, without the checker, get the library's message)."""
    import re

    with pytest.raises((error, TypeError)) as info:
        yield info
    msg = str(info.value)
    if isinstance(info.value, error) and re.search(match, msg):
        return
    assert isinstance(info.value, TypeError) and f"parameter '{name}'" in msg, msg


def assert_close(a, b, rtol, atol=0.0):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


def quiet_subject():
    """The default subject without tremor, voluntary correction or activation jitter."""
    import equinox as eqx
    import jax.numpy as jnp

    from jaxskill.synth import human

    return eqx.tree_at(lambda a: (a.reflex_gain, a.tremor_force, a.activation_jitter), human.default_subject(),
                       (jnp.array(0.0), jnp.array(0.0), jnp.array(0.0)))


def load_experiment(name):
    """Import ``experiments/<name>.py`` as a module (the scripts are not a package)."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "experiments" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------- the README's examples

ROOT = Path(__file__).resolve().parents[1]


def _fenced_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, code)`` of every fenced block of a Markdown text, in order."""
    blocks, lang, lines = [], None, []
    for line in text.splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, lines = line[3:].strip(), []
            else:
                blocks.append((lang, "\n".join(lines) + "\n"))
                lang = None
        elif lang is not None:
            lines.append(line)
    return blocks


README_BLOCKS = _fenced_blocks((ROOT / "README.md").read_text())


def readme_commands() -> list[str]:
    """The ``jaxskill ...`` lines of the README's plain code blocks (``$ `` prompts included), comments cut."""
    commands = []
    for lang, block in README_BLOCKS:
        if not lang:
            for line in block.splitlines():
                line = line.removeprefix("$ ").split("  #")[0].strip()
                if line.startswith("jaxskill "):
                    commands.append(line)
    return commands


def example_env() -> dict:
    """A user's environment for the README's examples: the checkout importable, no display, and of this
    process's XLA flags only the test suite's optimization level (compiling is what the examples wait for)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    env.pop("XLA_FLAGS", None)
    level = [f for f in os.environ.get("XLA_FLAGS", "").split() if "xla_backend_optimization_level" in f]
    if level:
        env["XLA_FLAGS"] = " ".join(level)
    return env


class ReadmeRun(NamedTuple):
    folder: Path
    results: list


@pytest.fixture(scope="session")
def readme_run(tmp_path_factory) -> ReadmeRun:
    """Every command line of the README run once, in order, in one fresh folder (the later ones read what the
    earlier ones wrote); the tests that check a command's outputs read them from here (``xdist_group
    "readme"`` keeps them on one worker)."""
    import shlex
    import subprocess
    import sys

    folder = tmp_path_factory.mktemp("readme")
    jaxskill = Path(sys.executable).with_name("jaxskill")
    results = []
    for line in readme_commands():
        argv = shlex.split(line)
        if jaxskill.exists():
            argv[0] = str(jaxskill)
        results.append((line, subprocess.run(argv, cwd=folder, env=example_env(), capture_output=True, text=True,
                                             timeout=1800)))
    return ReadmeRun(folder, results)
