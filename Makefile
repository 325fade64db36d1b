# Two commands for a new user:  `make demo`  and  `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test check lint docs bench clean

setup: $(STAMP)

# Re-install only when the dependency list changes (idempotent).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e '.[test,docs]'
	touch $(STAMP)

# The graph for 40 s of sim time, recorded; then the figures and report.html of the bag.
DEMO := results/demo
demo: setup
	rm -rf $(DEMO)
	$(PY) scripts/bringup.py --mode output_feedback --record $(DEMO)/bag
	$(PY) scripts/analyze.py $(DEMO)/bag --out $(DEMO) --quiet
	@echo "demo: figure $(DEMO)/tracking.png  report $(DEMO)/report.html"

test: setup
	$(PY) -m ruff check src scripts bench tests examples docs/_ext
	$(PY) -m pytest
	$(MAKE) docs

# The documentation site: warnings are errors (-W), then every internal link is checked.
# The reference pages for parameters, scripts and topics are generated from the code.
DOCS_OUT := docs/_build
docs: setup
	rm -rf $(DOCS_OUT)
	$(PY) -m sphinx -W --keep-going -q -b html docs $(DOCS_OUT)/html
	$(PY) docs/_ext/check_links.py $(DOCS_OUT)/html
	@echo "docs: $(DOCS_OUT)/html/index.html"

# The quick tier while you work (about a minute): lint, the unit and closed-loop tests.
# It leaves out the tests marked `graph` (real ROS processes) and `slow` (colcon builds,
# Dask clusters, stop escalations, whole reports and figures, the 40 s paper-claim runs);
# `make test` runs every test, those included.
check: setup
	$(PY) -m ruff check src scripts bench tests examples docs/_ext
	$(PY) -m pytest -q -m 'not graph and not slow'

lint: setup
	$(PY) -m ruff check src scripts bench tests examples docs/_ext

bench: setup
	$(PY) bench/benchmark_offline.py --write-docs
	$(PY) bench/benchmark_graph.py --write-docs
	$(PY) scripts/latency_sweep.py --out results/latency
	$(PY) bench/benchmark_sweep.py --write-docs

clean:
	rm -rf $(VENV) build src/*.egg-info docs/_build docs/_generated
