# BumpKit: the two set-up commands are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.bumpkit-installed
FARM_STAMP := $(VENV)/.bumpkit-farm-installed

.PHONY: venv farm demo test test-compat bench zip clean

venv: $(STAMP)

$(STAMP): requirements.txt tools/bundle_pth.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) tools/bundle_pth.py
	touch $(STAMP)

# Optional farm dependencies (dask distributed), for --scheduler / --workers and tests/farm.
farm: $(FARM_STAMP)

$(FARM_STAMP): requirements-farm.txt $(STAMP)
	$(PY) -m pip install --quiet -r requirements-farm.txt
	touch $(FARM_STAMP)

demo: venv
	$(PY) tools/demo.py

test: venv farm
	$(PY) -m pytest -q tests

test-compat: venv
	$(PY) tools/compat.py

bench: venv farm
	$(PY) bench/run.py

zip: venv
	$(PY) tools/build_zip.py

clean:
	rm -rf out build dist
