# Two commands for a new user:  `make demo`  and  `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test check lint bench clean

setup: $(STAMP)

# Re-install only when the dependency list changes (idempotent).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The graph for 40 s of sim time, recorded; then the figures and report.html of the bag.
DEMO := results/demo
demo: setup
	rm -rf $(DEMO)
	$(PY) scripts/bringup.py --mode output_feedback --record $(DEMO)/bag
	$(PY) scripts/analyze.py $(DEMO)/bag --out $(DEMO)
	@echo "demo: figure $(DEMO)/tracking.png  report $(DEMO)/report.html"

test: setup
	$(PY) -m ruff check src scripts bench tests
	$(PY) -m pytest

# The quick tier while you work: lint, unit and closed-loop tests (no ROS graph).
check: setup
	$(PY) -m ruff check src scripts bench tests
	$(PY) -m pytest -q -m 'not graph and not slow'

lint: setup
	$(PY) -m ruff check src scripts bench tests

bench: setup
	$(PY) bench/benchmark_offline.py
	$(PY) bench/benchmark_graph.py
	$(PY) scripts/latency_sweep.py --out results/latency
	$(PY) bench/benchmark_sweep.py

clean:
	rm -rf $(VENV) build src/*.egg-info
