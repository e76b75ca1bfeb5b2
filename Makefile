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
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(VENV)/bin/compare bench

benchmarks: $(STAMP)
	$(VENV)/bin/compare report benchmarks

# the paper's study at its own scale (reports/paper/): compute the rows not yet in
# points.csv (hours; WORKERS=N, SCHEDULER=tcp://host:8786), then render the page (also when
# some rows failed: the page lists them as missing)
report: $(STAMP)
	-$(PY) -m reports.study fill $(if $(WORKERS),--workers $(WORKERS)) $(if $(SCHEDULER),--scheduler $(SCHEDULER))
	$(PY) -m reports.study render

clean:
	rm -rf $(VENV) reports/out .pytest_cache
