# Two commands on a fresh machine (Python 3.11, pip, gcc):
#   make run    create .venv, install, run the main job
#   make test   create .venv, install, run lint, types and the whole test suite
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed


.PHONY: run test lint pytest clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/pmt-lab dry-run

test: lint pytest

lint: $(STAMP)
	PATH="$(CURDIR)/$(BIN):$$PATH" tools/lint

pytest: $(STAMP)
	$(BIN)/python -P -m pytest

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
