# The two commands of the README:  `make demo`  and  `make test`.
# Both set up .venv when needed (idempotent) and work on a fresh Debian machine with Python 3.11.
SHELL := /bin/bash
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PYTEST_ARGS ?=

LOCK   := requirements.lock
# pip-compile's options: one place, so `make lock` and the README agree. Hashes for every file of
# every pin; pip, setuptools and wheel and the build system's needs pinned too; no index or
# find-links lines (where packages come from is the machine's pip configuration, not the lock's).
LOCK_OPTIONS := --quiet --strip-extras --allow-unsafe --all-build-deps --extra dev \
	--generate-hashes --no-emit-index-url --no-emit-find-links
LOCK_ARGS ?=

# Foxglove's TypeScript readers, for the test that they read our logs (tests/foxglove): the
# versions and integrity hashes of package-lock.json, installed by `npm ci` (never `npm install`:
# it would resolve anew) into an ignored node_modules, without running any package's scripts.
FOXGLOVE := deploy/dev/foxglove
FOXGLOVE_STAMP := $(FOXGLOVE)/node_modules/.installed

.PHONY: demo test lint typecheck pytest sysdeps venv foxglove sync lock lockcheck clean

venv: $(STAMP)

# Everything comes from the lock, hashes checked, nothing resolved: the packages it names at its
# versions (torch is its CPU build 2.13.0+cpu), then pip-sync removes whatever it does not name,
# then the project itself, editable and without dependencies.
$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --no-deps --require-hashes -r $(LOCK)
	$(BIN)/pip-sync -q $(LOCK)
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	@# setuptools leaves a copy of the metadata in the tree, which the tests put on sys.path: a
	@# stale copy would hide entry points (subcommands) added later. The venv has the real one.
	rm -rf visc_fleet.egg-info
	$(BIN)/pip check
	@touch $(STAMP)

# Re-applies the lock to an existing venv (after a stray `pip install`, say).
sync:
	@rm -f $(STAMP)
	@$(MAKE) --no-print-directory venv

# The only way versions change. Keeps every current pin that still fits pyproject.toml;
# `make lock LOCK_ARGS=--upgrade` moves everything to the newest releases,
# `make lock LOCK_ARGS="--upgrade-package NAME"` one package.
lock: $(STAMP)
	$(BIN)/pip-compile $(LOCK_OPTIONS) $(LOCK_ARGS) --output-file $(LOCK) pyproject.toml
	$(BIN)/python deploy/dev/lock.py stamp

# Fails when pyproject.toml changed without `make lock`, or the venv differs from the lock.
lockcheck:
	$(BIN)/python deploy/dev/lock.py check

# Debian packages the tests and the simulator need: PostgreSQL (catalog tests), Mesa's EGL
# software renderer (simulator camera) and node with npm (Foxglove reader test). Installed only
# when missing; needs root or sudo.
sysdeps:
	@bash deploy/dev/install-sysdeps.sh

foxglove: $(FOXGLOVE_STAMP)

$(FOXGLOVE_STAMP): $(FOXGLOVE)/package.json $(FOXGLOVE)/package-lock.json | sysdeps
	cd $(FOXGLOVE) && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error
	@touch $@

demo: venv sysdeps
	$(BIN)/visc demo

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: venv
	$(BIN)/mypy

pytest: venv sysdeps foxglove
	$(BIN)/python -m pytest -n 2 $(PYTEST_ARGS)

# Runs all four even when one fails, so one run shows every problem; fails if any failed.
test: venv sysdeps foxglove
	@status=0; \
	$(MAKE) --no-print-directory lockcheck || status=1; \
	$(MAKE) --no-print-directory lint || status=1; \
	$(MAKE) --no-print-directory typecheck || status=1; \
	$(MAKE) --no-print-directory pytest || status=1; \
	exit $$status

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache $(FOXGLOVE)/node_modules
