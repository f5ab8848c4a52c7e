# kartrl — everything a fresh machine needs goes through these targets.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The CPU build of PyTorch (on this project's machines it lies on disk). Users with a GPU
# can run `make install TORCH=torch` to take the default (CUDA) build instead.
TORCH  ?= torch==2.13.0

.PHONY: install test lint format demo bench clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -e ".[dev,carracing,video,ray,tensorboard]"
	touch $@

test: install
	$(BIN)/pytest -q

lint: install
	$(BIN)/ruff check kartrl tests benchmarks
	$(BIN)/ruff format --check kartrl tests benchmarks

format: install
	$(BIN)/ruff check --fix kartrl tests benchmarks
	$(BIN)/ruff format kartrl tests benchmarks

DEMO_RUN ?= runs/demo

demo: install
	$(BIN)/kartrl race --agent expert --track all --episodes 3
	rm -rf $(DEMO_RUN)
	$(BIN)/kartrl train --track farm --steps 8000 --run-dir $(DEMO_RUN)
	@echo "The demo trained 8,000 steps to show the loop, not to learn: the race below ends in a"
	@echo "DNF. kartrl train --track farm (800,000 steps) first finishes races after 306,000 to"
	@echo "440,000 (docs/training.md); the shipped one finishes:"
	@echo "  kartrl race --checkpoint models/drqn-farm.h5 --track farm"
	$(BIN)/kartrl race --agent drqn --checkpoint $(DEMO_RUN) --track farm --episodes 1

bench: install
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/learner_throughput.py
	$(BIN)/python benchmarks/replay_snapshot.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build *.egg-info
