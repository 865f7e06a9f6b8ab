"""Every example of the README runs as written: each ```python block as a script, and the shell commands of the
command-line blocks, in a fresh folder. The MJX, training and end-to-end ones are in the slow suite."""

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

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


BLOCKS = _fenced_blocks((ROOT / "README.md").read_text())
PYTHON_BLOCKS = [code for lang, code in BLOCKS if lang == "python"]
# blocks without MJX or training run in seconds; the others compile MJX or train a network
FAST_BLOCKS = {1}


def _env():
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    env.pop("XLA_FLAGS", None)  # the examples set what they need, as a user's script would
    return env


def _shell_commands(first_word: str = "jaxskill") -> list[str]:
    """The ``jaxskill ...`` lines of the README's plain code blocks (the ``$ ...`` prompts included), comments cut."""
    commands = []
    for lang, block in BLOCKS:
        if lang:
            continue
        for line in block.splitlines():
            line = line.removeprefix("$ ").split("  #")[0].strip()
            if line.startswith(first_word + " "):
                commands.append(line)
    return commands


def test_the_readme_has_the_examples_this_file_runs():
    assert len(PYTHON_BLOCKS) == 4, len(PYTHON_BLOCKS)
    assert {c.split()[1] for c in _shell_commands()} >= {"simulate", "identify", "fit-dmp", "pipeline", "tune",
                                                        "experiments", "bench"}


@pytest.mark.parametrize("index", [pytest.param(i, marks=() if i in FAST_BLOCKS else pytest.mark.slow)
                                   for i in range(len(PYTHON_BLOCKS))])
def test_python_example_runs(index, tmp_path):
    script = tmp_path / f"example_{index}.py"
    script.write_text(PYTHON_BLOCKS[index])
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]


@pytest.mark.slow
def test_shell_examples_run(tmp_path):
    """The command lines, in order (the later ones read what the earlier ones wrote), each exiting 0."""
    jaxskill = Path(sys.executable).with_name("jaxskill")
    for line in _shell_commands():
        argv = shlex.split(line)
        argv[0] = str(jaxskill) if jaxskill.exists() else argv[0]
        out = subprocess.run(argv, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=1200)
        assert out.returncode == 0, f"{line}\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
