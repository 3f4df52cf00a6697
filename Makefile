# Two commands from a fresh clone: `make reproduce` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip
CONSTRAINTS := constraints.txt

.PHONY: reproduce test install install-test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(PIP) install --quiet -c $(CONSTRAINTS) -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) install --quiet -c $(CONSTRAINTS) -e ".[test]"
	touch $@

install: $(VENV)/.installed

install-test: $(VENV)/.installed-test

## the paper's study, end to end: dvc repro (simulate -> log -> analyse -> notebooks), then the summary
reproduce: install
	@test $(VENV)/.installed-pipeline -nt pyproject.toml -a $(VENV)/.installed-pipeline -nt $(CONSTRAINTS) || \
	  { $(PIP) install --quiet -c $(CONSTRAINTS) -e ".[pipeline]" && touch $(VENV)/.installed-pipeline; }
	@git rev-parse --is-inside-work-tree >/dev/null 2>&1 || $(BIN)/dvc config --local core.no_scm true  # not a clone
	PATH="$(abspath $(BIN)):$$PATH" DVC_NO_ANALYTICS=1 $(BIN)/dvc repro
	@study=$$($(BIN)/python -c 'import yaml; print(yaml.safe_load(open("params.yaml"))["study"])') && \
	  $(BIN)/python -m pipeline analyse --print-only runs/$$study && \
	  echo "summary: runs/$$study/analysis/summary.csv, .parquet, metrics.json;" \
	    "figures: runs/$$study/analysis/figures/, analysis/figures/; comparison: analysis/results/"

## the test suite (what CI runs)
test: install-test
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy
	$(BIN)/python -m pytest

lint: install-test
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy

bench: install-test
	$(BIN)/python benchmarks/bench_engine.py
	$(BIN)/python benchmarks/bench_logging.py
	$(BIN)/python benchmarks/bench_executors.py

clean:
	rm -rf runs/*/ .pytest_cache .ruff_cache
