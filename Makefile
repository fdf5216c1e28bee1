# Two entry points for a fresh machine: `make demo` (the main job) and `make test`.
# Both create .venv and install the project on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
DATA ?= $(if $(MOTIONMANIFOLD_DATA),$(MOTIONMANIFOLD_DATA),../shared/data/cmu/07)
export MOTIONMANIFOLD_DATA := $(abspath $(DATA))

WEB_DEPS := web/node_modules/.package-lock.json

.PHONY: demo test lint typecheck check bench browser clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

# the page's JavaScript dependencies (three.js), pinned by web/package-lock.json
$(WEB_DEPS): web/package.json web/package-lock.json
	npm ci --prefix web --no-audit --no-fund --loglevel=error

# Debian's Chromium, for the page's end-to-end test (Playwright's own browser download is not
# used); where there is no apt-get the test is skipped, and says why
browser:
	@if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null 2>&1; then \
		sudo=""; [ "$$(id -u)" -eq 0 ] || sudo="sudo"; \
		$$sudo apt-get update -qq && $$sudo apt-get install -y -qq chromium; \
	fi

demo: $(BIN)/.installed $(WEB_DEPS)
	$(BIN)/motionmanifold summary
	$(BIN)/motionmanifold reproduce -o report --profile demo --force

test: $(BIN)/.installed $(WEB_DEPS) browser lint typecheck
	$(BIN)/python -m pytest -q

lint: $(BIN)/.installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

typecheck: $(BIN)/.installed
	$(BIN)/mypy

bench: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_load_fk.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis web/node_modules
