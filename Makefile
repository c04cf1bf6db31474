# fmgrasp: `make demo` and `make test` each do the whole set-up on a fresh machine.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fmgrasp-installed
BENCH_STAMP := $(VENV)/.fmgrasp-bench-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test lint format test-slow wheel-check bench clean

$(STAMP): pyproject.toml scripts/system_deps.sh
	bash scripts/system_deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev,ray]"
	touch $(STAMP)

# The peers of the benchmarks (pyFM, geomfum with torch, pycpd): only `make bench` needs them.
$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install -q -e ".[bench]"
	touch $(BENCH_STAMP)

setup: $(STAMP)

demo: setup
	$(PY) -m fmgrasp_env demo --out results/demo

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

test: lint
	$(PY) -m pytest -q
	bash scripts/wheel_check.sh $(PY)

test-slow: setup
	$(PY) -m pytest -q -m slow

wheel-check: setup
	bash scripts/wheel_check.sh $(PY)

bench: $(BENCH_STAMP)
	$(PY) benchmarks/correspondence.py
	$(PY) benchmarks/simulation.py
	OMP_NUM_THREADS=1 $(PY) benchmarks/perception.py

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache
