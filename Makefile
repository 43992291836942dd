# Two entry points, both self-contained on a fresh machine:
#   make run   - create the virtual environment, install, fly the main job
#   make test  - create the virtual environment, install, run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TEST_WORKERS ?= auto

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/gs run --sitl

# The suite on TEST_WORKERS pytest-xdist workers (auto: one per core; more than the
# cores slows it and starves its real-time flights); --dist loadgroup keeps each module
# marked xdist_group (a shared module- or session-scoped flight) on one worker.
# TEST_WORKERS=0 runs it serially in this process.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/constraints.py

clean:
	rm -rf $(VENV) build *.egg-info
