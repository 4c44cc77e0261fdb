# phuav: `make run` reproduces the paper's wall-push experiment under out/,
# `make test` runs the whole suite.  Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: run test test-slow lint bench mutate clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@ $(VENV)/.installed

run: $(VENV)/.installed
	$(BIN)/phuav doctor --compile
	$(BIN)/phuav run wall-push --out $(OUT)/wall-push
	$(BIN)/phuav report $(OUT)/wall-push

# the report test renders pages in headless Chromium: tools/ensure-chromium
# installs Debian's package when it is missing and we may (root with apt-get)
test: $(VENV)/.installed-dev
	$(BIN)/ruff check src tests benchmarks examples tools
	-@sh tools/ensure-chromium
	$(BIN)/python -m pytest -q

# the long soak and Monte-Carlo runs (CI runs their short forms in `make test`)
test-slow: $(VENV)/.installed-dev
	$(BIN)/python -m pytest -q -m slow

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/ruff format --check src tests benchmarks examples tools

bench: $(VENV)/.installed-dev
	$(BIN)/python benchmarks/bench_all.py

# the mutation score: each of tools/mutate.py's equation-level mutations on a copy
# of the code, against the tests that should see it (~30 min; --quick: five)
mutate: $(VENV)/.installed-dev
	$(BIN)/python tools/mutate.py

# numba's compiled kernels live in ~/.cache/phuav/numba/<source hash> (see
# src/phuav/_jit.py); clean removes them, and any cache left next to the sources.
clean:
	rm -rf $(OUT) .pytest_cache "$${XDG_CACHE_HOME:-$$HOME/.cache}/phuav/numba"
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
