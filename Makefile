# Quick start: `make demo` runs the service end to end (synthetic site, baseline, batch, report); `make test` runs lint, types and tests.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PACKAGES := scar3d_core service
PYTEST_ARGS ?=
# The tests' processes (pytest-xdist; 0: one process). Two keep both cores busy while a test waits on
# a server; each test file runs in one process, so a file's servers and imports are set up once.
# Files go out in collection order (not fewest-tests-last), so the long service files start early.
PYTEST_WORKERS ?= 2
# The servers the tests start, and their job processes, run at one thread (tests/service/conftest.py
# SERVER_THREADS): beside two pytest workers on two cores, two threads each made the job-running
# tests 2-5x slower (docs/benchmarks.md "Threads").

.PHONY: venv browser test lint typecheck pytest demo bench clean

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

# The dashboard's browser test (tests/service/test_dashboard.py) needs Chromium; as root on Debian
# it is installed from Debian's packages (chromium), elsewhere install it and set CHROMIUM.
CHROMIUM ?= /usr/bin/chromium
browser:
	@test -x $(CHROMIUM) || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
		{ apt-get install -y -q chromium >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }; }; } || \
		{ echo "the browser test needs Chromium at $(CHROMIUM): install Debian's chromium or set CHROMIUM=/path"; exit 1; }

pytest: $(STAMP) browser
	SCAR3D_TEST_CHROMIUM=$(CHROMIUM) $(BIN)/pytest -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

test: lint typecheck pytest

demo: $(STAMP)
	rm -rf demo_out && $(BIN)/scar3d demo --out demo_out

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_render.py --write docs/benchmarks.md

clean:
	rm -rf $(VENV) demo_out .pytest_cache .mypy_cache .ruff_cache
