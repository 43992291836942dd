# Two entry points, both self-contained on a fresh machine:
#   make run   - create the virtual environment, install, fly the main job
#   make test  - create the virtual environment, install, run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TEST_WORKERS ?= $(shell echo $$(( 2 * $$(nproc 2>/dev/null || echo 1) )))

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/gs run --sitl

# The suite on TEST_WORKERS pytest-xdist workers, two per core by default: about half of
# a worker's time is waiting (a flight's two processes answering each other, real-time
# flights, subprocess start-ups), and on 2 cores 4 workers took 4:02 against 5:25 for 2
# (6 took 3:49 but starved the real-time flights' timing checks). --dist loadgroup
# keeps each module marked xdist_group (a shared module- or session-scoped flight) on
# one worker. TEST_WORKERS=auto is one per core; TEST_WORKERS=0 runs it serially.
# The suite starts hundreds of Python processes (workers, gs run, SITLs, inner pytest
# sessions): with PYTHONDONTWRITEBYTECODE set in the environment none of them writes
# its bytecode, so every one compiles the project's modules (and pytest rewrites every
# test module's asserts) again; a worker's collection alone took 4.9 s of CPU instead
# of 2.4. The test target writes the bytecode (into the tree's __pycache__, ignored by git).
test: $(STAMP)
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/constraints.py

clean:
	rm -rf $(VENV) build *.egg-info
