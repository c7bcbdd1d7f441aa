# Two entry points, each creating the virtual environment from pyproject.toml on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

.PHONY: demo test lint bench
demo: $(STAMP)
	$(VENV)/bin/concic demo

test: lint
	$(PY) -m pytest -q -n 2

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
