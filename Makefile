# Two commands do all the set-up on a fresh clone: `make studies` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
QUICK ?=
STUDY_FLAGS := $(if $(QUICK),--quick,)

.PHONY: studies test lint goldens bench docs clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,bench]'
	touch $(STAMP)

studies: $(STAMP)
	$(PY) -m fsms_design study --all $(STUDY_FLAGS)
	$(PY) -m fsms_design study --check

# The whole suite: pytest (threads pinned, two worker processes: pytest-xdist), ruff, then every study at reduced size into
# build/ci-reports with the report checker (HTML, links, figures, PDF, numbers vs data).
test: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -n 2
	$(VENV)/bin/ruff check fsms_design tests
	rm -rf build/ci-reports
	$(PY) -m fsms_design study --all --quick --no-cache --out build/ci-reports
	$(PY) -m fsms_design study --check --out build/ci-reports

goldens: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m tests.make_goldens

BENCH_FLAGS := $(if $(QUICK),--quick,)

bench: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(VENV)/bin/fsms-design bench $(BENCH_FLAGS)

# The documentation site (docs/) into build/docs/html; every Sphinx warning is an error.
DOCS_STAMP := $(VENV)/.docs-installed

$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install -q -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	rm -rf build/docs
	$(PY) -m sphinx -W --keep-going -b html docs build/docs/html

lint: $(STAMP)
	$(VENV)/bin/ruff check fsms_design tests

clean:
	rm -rf $(VENV) build *.egg-info
