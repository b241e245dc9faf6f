# Every target installs what it needs first, so each works on a fresh clone.
# Installs come from uv.lock (exact versions for Python 3.11 and 3.12); uv itself is bootstrapped into .tools/.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
UV_VERSION := 0.13.15
TOOLS := .tools
UV := $(TOOLS)/bin/uv
# Never download a Python: the machine's own interpreter builds the venv.
UV_ENV := UV_PYTHON_DOWNLOADS=never UV_PROJECT_ENVIRONMENT=$(VENV)
ENV ?= hopper
ARGS ?=

.PHONY: install lock check-stack check-latest device-wheels test test-fast train bench campaign lint clean

$(UV):
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/python -m pip install -q uv==$(UV_VERSION)

# --locked: refuse (rather than re-resolve) when pyproject.toml changed without `make lock`.
$(STAMP): pyproject.toml uv.lock | $(UV)
	$(UV_ENV) $(UV) sync --locked --extra dev --python $(PYTHON)
	touch $(STAMP)

install: $(STAMP)

# Update the lock deliberately: the newest versions pyproject.toml admits, for both Pythons.
lock: $(UV)
	UV_PYTHON_DOWNLOADS=never $(UV) lock --upgrade --python $(PYTHON)

# Every task builds (mjx.put_model) and the cart-pole and hopper step, MJX against CPU MuJoCo: about a minute.
check-stack: $(STAMP)
	JAX_PLATFORMS=cpu $(PY) -m wr2l_jax.stack_check --step cartpole hopper

# What a future `make lock` would break: the newest allowed versions in a throw-away venv, the same quick check.
check-latest: $(UV)
	rm -rf $(TOOLS)/latest
	UV_PYTHON_DOWNLOADS=never $(UV) venv -q --python $(PYTHON) $(TOOLS)/latest
	$(UV) pip install -q --python $(TOOLS)/latest/bin/python --resolution highest .
	JAX_PLATFORMS=cpu $(TOOLS)/latest/bin/python -m wr2l_jax.stack_check --step cartpole hopper

# Wheels for the GPU machine (Python 3.12, its own jax), at the lock's versions: see .ci/device_wheels.sh.
device-wheels: $(UV)
	UV=$(UV) bash .ci/device_wheels.sh

PYTEST := JAX_PLATFORMS=cpu JAX_DEFAULT_MATMUL_PRECISION=highest $(PY) -m pytest -q -n 2
RUN_BOUND := slow or compute_bound
# Two passes (tests/conftest.py): the tests that run far longer than they compile, at XLA's default optimisation
# level; then the rest at level 0, which compiles about twice as fast. A pass that selects nothing (exit 5) is fine.
test: $(STAMP)
	WR2L_TEST_XLA_LEVEL=default $(PYTEST) --dist load -m "$(RUN_BOUND)" --durations=10 tests $(ARGS); \
	  rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ] || exit $$rc
	$(PYTEST) --dist loadfile -m "not ($(RUN_BOUND))" --durations=25 tests $(ARGS); \
	  rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ] || exit $$rc

# A contributor's loop: the suite less the learning tests (marked slow), which CI's `make test` runs; one pass at
# level 0.
test-fast: $(STAMP)
	$(PYTEST) --dist loadfile -m "not slow" tests $(ARGS)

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
	rm -rf $(VENV) $(TOOLS) build *.egg-info
