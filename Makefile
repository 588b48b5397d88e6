# Quickstart targets: each builds its own virtual environment from nothing but python3.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python

.PHONY: demo test bench venv clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	# a regular (non-editable) install: the tests see the package as a user does
	$(PY) -m pip install ".[test,plot]"
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(VENV)/bin/adaptive-rb compare xy_table --duration 20

test: venv
	$(PY) -m pip install --no-deps --force-reinstall . >/dev/null
	cd tests && ../$(PY) -m pytest -q -p no:cacheprovider .

bench: venv
	$(PY) -m pip install --no-deps --force-reinstall . >/dev/null
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) build *.egg-info
