# Two commands matter: `make quick` (the main job on the small embedded scene) and `make test`.
# Each creates .venv on first use and installs the project into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: quick test test-slow bench benchmarks report clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

quick: $(STAMP)
	$(VENV)/bin/compare quick

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(VENV)/bin/compare bench

benchmarks: $(STAMP)
	$(VENV)/bin/compare report benchmarks

report: $(STAMP)
	$(VENV)/bin/compare report paper --scale full

clean:
	rm -rf $(VENV) reports/out .pytest_cache
