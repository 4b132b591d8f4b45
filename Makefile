# Every user-facing target depends on .venv/.installed, so a fresh clone needs nothing but python3.
PYTHON      ?= python3
VENV        ?= .venv
# The CPU wheel of torch 2.13.0 lies on the project machines' disk; GPU users override, e.g.
#   make test TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH_SPEC  ?= torch==2.13.0
BIN         := $(VENV)/bin
# pytest-xdist workers: one per core this process may use (at most 8), each pinned to its share of the cores (tests/conftest.py);
# `make test WORKERS=0` runs the suite in one process.
WORKERS     ?= auto
ARGS        ?=

.PHONY: venv test test-slow train lint bench clean

venv: $(VENV)/.installed

# Re-installs only when the project metadata changes (idempotent otherwise).
$(VENV)/.installed: pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_SPEC)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

test: venv
	$(BIN)/python -m pytest -n $(WORKERS) --maxprocesses=8 $(ARGS)

test-slow: venv
	$(BIN)/python -m pytest -n $(WORKERS) --maxprocesses=8 -m slow $(ARGS)

train: venv
	$(BIN)/python -m swarm_ppo.train experiment=exp1 $(ARGS)

lint: venv
	$(BIN)/ruff check .

bench: venv
	$(BIN)/python -m swarm_ppo.bench env

clean:
	rm -rf $(VENV)
