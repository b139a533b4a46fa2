# Two commands on a fresh machine: `make fit` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
CONFIG ?= configs/bikc_plus.yaml
ARGS ?=
# The local CPU build of torch (no multi-GB CUDA download); skipped quietly where it does not exist.
TORCH_CPU ?= torch==2.13.0

.PHONY: fit test lint install install-dev clean-venv

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	-$(BIN)/python -m pip install -q --no-index "$(TORCH_CPU)" 2>/dev/null && echo "installed the local CPU build $(TORCH_CPU)" || echo "note: no local $(TORCH_CPU) wheel; pip resolves torch from the project range"

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.installed-dev: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(VENV)/.installed $@

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

fit: $(VENV)/.installed
	$(BIN)/python tools/fit.py --config $(CONFIG) $(ARGS)

test: $(VENV)/.installed-dev
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -q $(ARGS)

lint: $(VENV)/.installed-dev
	$(BIN)/python -m ruff check .

clean-venv:
	rm -rf $(VENV)
