# Two commands on a fresh machine (Python 3.11, pip, gcc):
#   make run    create .venv, install, run the main job
#   make test   create .venv, install, run lint, types and the whole test suite
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed


.PHONY: run test lint pytest clean

# Open3D for `benchmarks/run.py open3d` only (not a pmt-lab dependency; its wheel needs
# the system's libusb-1.0).
.venv-open3d/.installed:
	@test -x .venv-open3d/bin/python || $(PYTHON) -m venv .venv-open3d
	.venv-open3d/bin/python -m pip install --quiet open3d
	@touch $@

# The install step also compiles numba's kernels into its cache (pmt_lab/precompile.py),
# so that the first dry run or evaluation does not.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m pmt_lab.precompile
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/pmt-lab dry-run

test: lint pytest

lint: $(STAMP)
	PATH="$(CURDIR)/$(BIN):$$PATH" tools/lint

pytest: $(STAMP)
	$(BIN)/python -P -m pytest

clean:
	rm -rf $(VENV) .venv-open3d build *.egg-info .pytest_cache .mypy_cache .ruff_cache
