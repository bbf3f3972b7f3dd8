# Quick start: `make demo` runs the service end to end (synthetic site, baseline, batch, report); `make test` runs lint, types and tests.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PACKAGES := scar3d_core service
PYTEST_ARGS ?=

.PHONY: venv test lint typecheck pytest demo bench clean

venv: $(STAMP)

# Reinstalled when pyproject.toml changes. torch==2.13.0 is the CPU build; see pyproject.toml.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check $(PACKAGES) tests benchmarks migrations
	$(BIN)/ruff format --check $(PACKAGES) tests benchmarks migrations

typecheck: $(STAMP)
	$(BIN)/mypy $(PACKAGES)

pytest: $(STAMP)
	$(BIN)/pytest $(PYTEST_ARGS)

test: lint typecheck pytest

demo: $(STAMP)
	rm -rf demo_out && $(BIN)/scar3d demo --out demo_out

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_render.py --write docs/benchmarks.md

clean:
	rm -rf $(VENV) demo_out .pytest_cache .mypy_cache .ruff_cache
