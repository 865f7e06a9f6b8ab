# jaxskill: `make run` runs the main job, `make test` the test suite; both set up .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# XLA:CPU's fusion emitters make deep kinematic chains (MJX) compile and run orders of magnitude
# slower; every CPU path of the project appends this flag (see benchmarks/NOTES.md).
export XLA_FLAGS := $(XLA_FLAGS) --xla_cpu_use_fusion_emitters=false

.PHONY: run test test-slow bench experiments lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(PY) experiments/identification.py --out runs/identification

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" -n 2

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) benchmarks/identify.py

experiments: $(STAMP)
	$(PY) experiments/identification.py --out runs/identification
	$(PY) experiments/wrist_tooling.py --out runs/wrist_tooling

lint: $(STAMP)
	$(VENV)/bin/ruff check jaxskill tests experiments benchmarks

clean:
	rm -rf $(VENV) .pytest_cache runs
