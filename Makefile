# make run        - set up .venv (Debian packages included) and serve on 127.0.0.1:8000
# make test       - set up, then the lint and the whole test suite (what CI runs)
# make test-fast  - the edit-test loop: the lint and every test but the slow tiers
# make lint       - ruff (lint and format) and the import contract
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup run demo lint test test-fast bench clean

setup: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt requirements-client.txt pyproject.toml scripts/system-deps.sh tests/webifc/package-lock.json viewer/package-lock.json
	./scripts/system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements.txt -r requirements-dev.txt
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps -r requirements-client.txt
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps -e .
	cd tests/webifc && npm ci --no-audit --no-fund --loglevel=error
	cd viewer && npm ci --no-audit --no-fund --loglevel=error
	$(BIN)/python -m analysis.warm
	touch $@

run: setup
	$(BIN)/hbim-symmetry serve --host 127.0.0.1 --port 8000 --data-dir data

demo: setup
	$(BIN)/hbim-symmetry demo --out demo-output

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

# both cores for the suite (pytest-xdist, a module per worker with its module fixtures, the
# longest modules first: tests/conftest.py LONGEST_FIRST), then alone the tests that time the
# machine (the serial marker: tests/conftest.py)
WORKERS ?= 2
PARALLEL := -n $(WORKERS) --dist loadfile --no-loadscope-reorder

test: lint
	./scripts/services.sh
	$(BIN)/python -m pytest -q $(PARALLEL) -m "not serial"
	$(BIN)/python -m pytest -q -m serial

test-fast: lint
	./scripts/services.sh
	$(BIN)/python -m pytest -q $(PARALLEL) -m "not slow and not serial"
	$(BIN)/python -m pytest -q -m "not slow and serial"

bench: setup
	$(BIN)/python bench/analysis.py

clean:
	rm -rf $(VENV) demo-output bench/out .pytest_cache data
