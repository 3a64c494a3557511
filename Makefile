# make demo: simulated robot server + teleguide client, augmented JPEGs under out/demo
# make test: ruff (lint and format), mypy and pytest
# make quick: ruff, mypy and the tests not marked slow, on QUICK_WORKERS processes (~1 min)
# the first Python >= 3.11 that runs (pyenv shims may exist for versions that do not)
PYTHON ?= $(shell for p in python3 python3.13 python3.12 python3.11; do \
	$$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null && { echo $$p; break; }; \
	done)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
QUICK_WORKERS ?= 4

.PHONY: demo test quick lint typecheck pytest bench clean fixtures

$(STAMP): pyproject.toml constraints-dev.txt
	@test -n "$(PYTHON)" || { echo "make: no Python 3.11 or newer found (set PYTHON=...)"; exit 1; }
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]' -c constraints-dev.txt
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python tools/demo.py --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest -q

test: lint typecheck pytest

# the quick loop while working: what `make test` checks, less the slow tests and with fewer
# hypothesis examples where a test sets none of its own
quick: lint typecheck
	MORDUC_QUICK=1 $(BIN)/pytest -q -m "not slow" -n $(QUICK_WORKERS)

# make fixtures: re-record fixtures/replies from the simulated server and remake fixtures/golden
fixtures: $(STAMP)
	$(BIN)/python tools/record_fixtures.py

# make bench: every benchmark, even after one that failed or missed a target; those are
# named at the end (and make fails); then bench/RESULTS.md is rendered from bench/results/
bench: $(STAMP)
	@failed=""; for b in bench/bench_*.py; do echo "== $$b"; \
		$(BIN)/python $$b || failed="$$failed $$b"; done; \
	$(BIN)/python tools/bench_report.py; \
	if [ -n "$$failed" ]; then echo "== failed or missed a target:$$failed"; exit 1; fi

clean:
	rm -rf $(VENV) out .mypy_cache .pytest_cache .ruff_cache
