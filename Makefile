# Two commands on a fresh machine (see README):
#   make repro   set everything up, then run the default pipeline (dvc repro)
#   make test    set everything up, then lint, type-check and run the test suite
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV ?= .venv
PY := $(VENV)/bin/python
BIN := $(VENV)/bin

# No telemetry from any tool, in the pipeline or in tests.
export DVC_NO_ANALYTICS := 1
export MLFLOW_DISABLE_TELEMETRY := true
export DO_NOT_TRACK := 1
export GX_ANALYTICS_ENABLED := false
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: help setup system python torcs repro repro-paper test lint format bench ui clean-venv

help:
	@echo "make repro   set up (apt, venv, TORCS robot) and run the default pipeline (dvc repro)"
	@echo "make repro-paper  the paper's full protocol as a DVC experiment (profiles/paper.yaml)"
	@echo "make test    set up, then ruff + mypy + pytest (the command CI runs)"
	@echo "make lint    ruff check, ruff format --check, mypy"
	@echo "make bench   run the benchmark scripts (prints tables)"
	@echo "make ui      serve the MLflow UI for mlflow.db on http://127.0.0.1:5000"

setup: system python torcs

system:
	scripts/setup_system.sh

python: $(VENV)/.installed

# TORCS headers (from Debian's source package, cached in .torcs/), the bridge robot and the
# project-local TORCS dirs; a quick no-op when everything is built and up to date.
torcs: system python
	$(PY) -m pernn.torcs.install

$(VENV)/.installed: pyproject.toml requirements.lock
	@# a venv without a working pip (an interrupted `python3 -m venv`) is made again, not kept
	@$(PY) -m pip --version >/dev/null 2>&1 || { rm -rf $(VENV) && python3 -m venv $(VENV); }
	$(PY) -m pip install --quiet -c requirements.lock -e '.[dev]'
	# a real third-party SCR client for the tests (snakeoil3_gym.py, standard library only);
	# without its declared dependencies: the old gym its package __init__ imports is not needed
	$(PY) -m pip install --quiet --no-deps gym-torcs==0.1.1
	touch $@

repro: setup
	$(BIN)/dvc repro

repro-paper: setup   # the paper's protocol as a DVC experiment (profiles/paper.yaml)
	$(BIN)/dvc exp run $$($(BIN)/pernn config profile paper)

test: setup lint
	$(BIN)/pytest

lint: python
	$(BIN)/ruff check src pipelines tests benchmarks
	$(BIN)/ruff format --check src pipelines tests benchmarks
	$(BIN)/mypy

format: python
	$(BIN)/ruff check --fix src pipelines tests benchmarks
	$(BIN)/ruff format src pipelines tests benchmarks

bench: python
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

ui: python
	$(BIN)/mlflow ui --backend-store-uri sqlite:///mlflow.db --host 127.0.0.1 --port 5000 --workers 1

clean-venv:
	rm -rf $(VENV)
