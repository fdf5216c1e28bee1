# Two entry points for a fresh machine: `make demo` (the main job) and `make test`.
# Both create .venv and install the project on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
DATA ?= $(if $(MOTIONMANIFOLD_DATA),$(MOTIONMANIFOLD_DATA),../shared/data/cmu/07)
export MOTIONMANIFOLD_DATA := $(abspath $(DATA))

.PHONY: demo test lint typecheck check bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

demo: $(BIN)/.installed
	$(BIN)/motionmanifold summary
	$(BIN)/motionmanifold reproduce -o report --profile demo --force

test: $(BIN)/.installed lint typecheck
	$(BIN)/python -m pytest -q

lint: $(BIN)/.installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

typecheck: $(BIN)/.installed
	$(BIN)/mypy

bench: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_load_fk.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
