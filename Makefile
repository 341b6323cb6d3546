# Set-up is two commands on a fresh machine: `make demo` and `make test`. The studies and benches live in
# experiments/ and run as `python -m experiments.<study>`; `make demo ARGS=--quick`, `make bench-rl ARGS="--seeds 0"`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench bench-rl install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first: this exact spelling takes the CPU build on disk (see README)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m experiments.demo $(ARGS)

test: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n 2 --dist loadgroup tests

bench: $(STAMP)
	@$(BIN)/python -m experiments.bench

bench-rl: $(STAMP)
	@$(BIN)/python -m experiments.bench_rl $(ARGS)

clean:
	rm -rf $(VENV) results .pytest_cache
