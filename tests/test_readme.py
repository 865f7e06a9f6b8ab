"""Every example of the README runs as written: each ```python block as a script, and the shell commands of the
command-line blocks, in a fresh folder. The MJX, training and end-to-end ones are in the slow suite."""

import subprocess
import sys

import pytest
from conftest import README_BLOCKS, example_env, readme_commands

PYTHON_BLOCKS = [code for lang, code in README_BLOCKS if lang == "python"]
# blocks without MJX or training run in seconds; the others compile MJX or train a network
FAST_BLOCKS = {1}


def test_the_readme_has_the_examples_this_file_runs():
    assert len(PYTHON_BLOCKS) == 4, len(PYTHON_BLOCKS)
    assert {c.split()[1] for c in readme_commands()} >= {"simulate", "identify", "fit-dmp", "pipeline", "tune",
                                                         "experiments", "bench"}


@pytest.mark.parametrize("index", [pytest.param(i, marks=() if i in FAST_BLOCKS else pytest.mark.slow)
                                   for i in range(len(PYTHON_BLOCKS))])
def test_python_example_runs(index, tmp_path):
    script = tmp_path / f"example_{index}.py"
    script.write_text(PYTHON_BLOCKS[index])
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=example_env(), capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]


@pytest.mark.slow
@pytest.mark.xdist_group("readme")
def test_shell_examples_run(readme_run):
    """The command lines, in order (the later ones read what the earlier ones wrote), each exiting 0."""
    for line, proc in readme_run.results:
        assert proc.returncode == 0, f"{line}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
