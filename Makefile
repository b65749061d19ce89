# Two entry points, each building its own virtualenv from nothing (see README).
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev,study,rllib,torchrl,marl]"
# BenchMARL without its torchvision and av (see constraints.txt); the marl extra brought the rest.
	$(BIN)/python -m pip install --quiet --no-deps -c constraints.txt benchmarl
	touch $(STAMP)

demo: $(STAMP)  ## train TD3 and PPO (quick preset), evaluate against the controllers, write the report
	$(BIN)/uav-marl demo

test: $(STAMP)  ## ruff, then the test suite (pytest's "no tests" exit code 5 fails too)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)  ## the benchmark suite; rewrites the generated block of BENCHMARKS.md
	$(BIN)/uav-marl bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
