# Two entry points, each creating the virtual environment it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= demo_out

.PHONY: demo test lint bench docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# torch first: the 2.13.0 CPU build is local, any other spec downloads gigabytes.
$(VENV)/.installed-%: setup.cfg pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[$*]"
	touch $@

# the headline experiment, about 2 minutes; `valid-sklearn demo --full` is the whole study
demo: $(VENV)/.installed-plot
	$(BIN)/valid-sklearn demo --out $(OUT) --overwrite

# the slowest tests are named at the end of every run, so they stay visible
test: $(VENV)/.installed-dev
	$(BIN)/python -m pytest --durations=15

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check --no-cache . && $(BIN)/ruff format --check .

bench: $(VENV)/.installed-dev
	$(BIN)/python benchmarks/run_all.py

# the generated API pages are rebuilt each time: a page of a name since moved would fail -W
docs: $(VENV)/.installed-docs
	rm -rf docs/generated
	$(BIN)/sphinx-build -W -b html docs docs/_build/html

clean:
	rm -rf $(VENV) build *.egg-info docs/_build docs/auto_examples docs/generated
