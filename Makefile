# Two entry points, each creating the virtual environment from pyproject.toml on first use.
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# A .venv made by another Python (another version, or one since moved or removed) is rebuilt,
# not kept: its interpreter's version and base prefix must be those of $(PYTHON).
PY_ID := import sys; print(sys.version, sys.base_prefix)
ifneq ($(wildcard $(PY)),)
ifneq ($(shell $(PY) -c '$(PY_ID)' 2>/dev/null),$(shell $(PYTHON) -c '$(PY_ID)'))
$(info $(VENV) was made by another Python than $(PYTHON): rebuilding it)
$(shell rm -rf $(VENV))
endif
endif

# .ci/install-pymjcf: PyMJCF (dm-control, the compose extra) where labmaze cannot install
$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) .ci/install-pymjcf
	touch $@

.PHONY: demo test lint kernels bench wheel-smoke test-pythons
demo: $(STAMP)
	$(VENV)/bin/concic demo

test: lint kernels
	$(PY) -m pytest -q -n 2

# the editable install built the kernels ahead of time (setup.py); after an edit below a
# kernel they would run on numba's JIT instead: rebuild them in place first (~40 s)
kernels: $(STAMP)
	$(PY) -m concic.core.aot_build --if-stale

# ruff, then the layer contracts (.importlinter) on the installed layout, staged in a temporary
# folder: grimp reads packages from the filesystem and cannot see setuptools' package-dir
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	@stage=$$(mktemp -d) && cp -r concic "$$stage/" && cp -r controllers "$$stage/concic/" && \
	  (cd "$$stage" && PYTHONPATH="$$stage" $(CURDIR)/$(VENV)/bin/lint-imports \
	    --config $(CURDIR)/.importlinter --no-cache); rc=$$?; rm -rf "$$stage"; exit $$rc

bench: $(STAMP)
	$(PY) -m bench

# the built wheel in a fresh virtual environment outside the checkout (CI runs it too)
wheel-smoke: $(STAMP)
	PYTHON=$(CURDIR)/$(PY) .ci/wheel-smoke

# the suite on each supported Python, each in its own virtual environment (.venvs/<version>)
PYTHONS ?= 3.11 3.12 3.13
test-pythons:
	.ci/test-pythons $(PYTHONS)
