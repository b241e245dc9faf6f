# Every target installs what it needs first, so each works on a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ENV ?= hopper
ARGS ?=

.PHONY: install test train bench campaign lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	JAX_PLATFORMS=cpu JAX_DEFAULT_MATMUL_PRECISION=highest $(PY) -m pytest -q -n 2 --dist loadfile tests $(ARGS)

train: $(STAMP)
	$(VENV)/bin/wr2l train --env $(ENV) $(ARGS)

bench: $(STAMP)
	JAX_DEFAULT_MATMUL_PRECISION=highest $(VENV)/bin/wr2l bench $(ARGS)

campaign: $(STAMP)
	$(PY) experiments/campaign.py $(STAGES) --resume $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check wr2l_jax tests experiments
	$(VENV)/bin/ruff format --check wr2l_jax tests experiments

clean:
	rm -rf $(VENV) build *.egg-info
