# Two commands do all the set-up on a fresh machine with only Python:
#   make demo   -- create .venv, install humim, run the main job (humim demo)
#   make test   -- create .venv, install humim with the test and detect extras, run the test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# editable installs in "compat" mode put the source folder on sys.path (a .pth file), so that a folder
# named humim in the working directory (the checkout itself, seen from its parent) is never imported
# in its place as an empty namespace package
EDITABLE := --config-settings editable_mode=compat

.PHONY: demo test lint bench clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(VENV)/bin/python
	$(PIP) install -q -e ".[report]" $(EDITABLE)
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(VENV)/bin/python
	$(PIP) install -q -e ".[test,detect]" $(EDITABLE)
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/humim demo

test: $(VENV)/.installed-test
	$(PY) -m pytest -q

lint: $(VENV)/.installed-test
	$(VENV)/bin/ruff check humim tests benchmarks scripts

bench: $(VENV)/.installed-test
	$(VENV)/bin/humim bench all

clean:
	rm -rf $(VENV) build *.egg-info
