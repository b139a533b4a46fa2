# Two commands on a fresh machine: `make fit` and `make test-all` (`make test`: the quick suite).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# CPU-sized BiKC+ (low-dim observations); the paper's image settings are a GPU job:
# make fit CONFIG=configs/bikc_plus.yaml
CONFIG ?= configs/state/bikc_plus.yaml
ARGS ?=
# The local CPU build of torch (no multi-GB CUDA download); skipped quietly where it does not exist.
TORCH_CPU ?= torch==2.13.0

.PHONY: fit test test-all lint install install-dev clean-venv

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@if $(BIN)/python -m pip download -q --no-deps --no-index -d $(VENV)/.torch-probe "$(TORCH_CPU)" >/dev/null 2>&1; then \
	  echo "installing the local CPU build $(TORCH_CPU)"; $(BIN)/python -m pip install -q "$(TORCH_CPU)"; \
	else echo "note: no local $(TORCH_CPU) wheel here; pip resolves torch from the project range"; fi
	@rm -rf $(VENV)/.torch-probe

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

# The quick loop: everything but the tests marked slow (end-to-end runs, killed processes, DDP).
test: $(VENV)/.installed-dev
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -q -m "not slow" $(ARGS)

# The whole suite (what CI runs, through .ci/run).
test-all: $(VENV)/.installed-dev
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -q $(ARGS)

lint: $(VENV)/.installed-dev
	$(BIN)/python -m ruff check .

clean-venv:
	rm -rf $(VENV)
