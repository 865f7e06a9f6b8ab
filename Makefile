# jaxskill: `make run` runs the main job, `make test` the test suite; both set up .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench
# The entry points (CLI, experiments, benchmarks, tests) set XLA's fast CPU flag themselves where the
# installed jaxlib has it (jaxskill/platform.py).

.PHONY: run test test-slow bench experiments lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# the benchmarks' baselines on top of the dev install (PyTorch for benchmarks/pinn.py)
$(BENCH_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	touch $(BENCH_STAMP)

run: $(STAMP)
	$(VENV)/bin/jaxskill pipeline --out runs/pipeline --force  # replaces only its own earlier run

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" -n 2 --dist loadfile --durations=15

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow -n 2 --dist loadgroup --durations=15

bench: $(BENCH_STAMP)
	$(PY) benchmarks/identify.py
	$(PY) benchmarks/representations.py
	$(PY) benchmarks/sim.py
	$(PY) benchmarks/pinn.py
	$(PY) benchmarks/align.py
	$(PY) benchmarks/segment.py

# every experiments/*.py at full size, then a summary table (runs/experiments/summary.md)
experiments: $(STAMP)
	$(VENV)/bin/jaxskill experiments --out runs/experiments --force

# pyright: the files and settings are [tool.pyright] in pyproject.toml. The PyPI wheel bundles pyright's
# JavaScript and runs it on the machine's node (nodeenv would download one: no network then); the
# environment variable stops its check of PyPI for a newer wrapper.
lint: $(STAMP)
	$(VENV)/bin/ruff check jaxskill tests experiments benchmarks
	PYRIGHT_PYTHON_IGNORE_WARNINGS=1 $(VENV)/bin/pyright

clean:
	rm -rf $(VENV) .pytest_cache .cache runs
