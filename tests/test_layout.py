"""The package's layout keeps its promises: the methods never reach into the synthetic world, modules stay
small, and the product cites the source papers by name."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxskill"
# the method modules a user with real recordings calls; none of them may need the synthetic world
METHODS = ("signals", "identify", "dmp", "gmm", "hsmm", "segment", "align", "skills", "control", "sim", "pinn",
           "tune", "io")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every jaxskill module ``path`` imports, at module level or inside functions."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("jaxskill"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("jaxskill"):
                found.add(mod)
                found.update(f"{mod}.{a.name}" for a in node.names)  # `from pkg import module`
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in modules} for m, p in modules.items()}


def _reachable(graph, start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        for dep in graph.get(m, ()):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


def test_the_import_graph_sees_relative_and_function_level_imports():
    graph = _graph()
    assert "jaxskill.synth.human" in graph["jaxskill.synth.trials"]  # `from .human import ...`
    assert "jaxskill.sim.band" in graph["jaxskill.synth.band"]  # `from ..sim import band`
    assert "jaxskill.tune" in _reachable(graph, "jaxskill.sim.band")  # imported inside a function


@pytest.mark.parametrize("method", METHODS)
def test_no_method_module_imports_the_synthetic_world(method):
    graph = _graph()
    roots = [m for m in graph if m == f"jaxskill.{method}" or m.startswith(f"jaxskill.{method}.")]
    assert roots, method
    for root in roots:
        bad = sorted(m for m in _reachable(graph, root) | {root} if m.startswith("jaxskill.synth"))
        assert not bad, f"{root} reaches {bad}"


def test_modules_stay_small():
    sizes = {str(p.relative_to(ROOT)): len(p.read_text().splitlines()) for p in PACKAGE.rglob("*.py")}
    big = {p: n for p, n in sizes.items() if n > 650}
    assert not big, f"split these modules (one idea each, ~600 lines at most): {big}"


def test_the_product_cites_papers_not_private_file_names():
    pattern = re.compile(r"seed[ _-]?00[0-4]", re.IGNORECASE)
    files = [ROOT / "README.md", *PACKAGE.rglob("*.py"), *(ROOT / "experiments").rglob("*.py"),
             *(ROOT / "benchmarks").rglob("*.py"), *(ROOT / "benchmarks").rglob("*.md")]
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in files for i, line in enumerate(p.read_text().splitlines(), 1)
            if pattern.search(line)]
    assert not hits, hits


def test_import_starts_no_jax_backend_and_loads_no_mjx():
    """``import jaxskill`` leaves XLA unstarted (so a script can still set its flags, as the CLI and the tests do)
    and does not load MuJoCo MJX (imported on first use)."""
    import subprocess
    import sys

    code = ("import sys, jaxskill; from jax._src import xla_bridge as xb; "
            "print(bool(xb._backends), 'mujoco.mjx' in sys.modules, 'orbax.checkpoint' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "False", "False"], out.stdout


def test_the_retrace_check_sees_an_unjitted_kernel():
    """The suite's no-retrace check (conftest.assert_no_retrace) fails on a kernel that jits a new function per call."""
    import jax
    import jax.numpy as jnp
    from conftest import assert_no_retrace

    jitted = jax.jit(lambda x: jnp.sin(x) * 2)
    assert_no_retrace(jitted, jnp.ones(3))
    with pytest.raises(AssertionError, match="retraced"):
        assert_no_retrace(lambda x: jax.jit(lambda y: jnp.cos(y) + 1)(x), jnp.ones(3))
