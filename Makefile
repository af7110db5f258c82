# rafnn — the two commands of the README are `make report` and `make test`.
# Everything is installed into .venv from requirements.lock (pinned), with Python 3.11+.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.rafnn-installed

.PHONY: setup report simulate compare tune test lint docs docs-tables bench wheel mutate mutate-sample clean

setup: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "rafnn needs Python >= 3.11"; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile -r requirements.lock  # bytecode on first import
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(BIN)/python -m rafnn_cli.warm_kernels  # numba's cache filled once, here, not by each worker of a first command
	touch $(STAMP)

report: setup          ## the main job: the default pipeline → report/index.html
	$(BIN)/rafnn report

simulate: setup
	$(BIN)/rafnn simulate

compare: setup
	$(BIN)/rafnn compare

tune: setup
	$(BIN)/rafnn tune --controller rafnn --case payload --trials 200

test: setup            ## the test suite on every core (skips, with a reason, what needs a server or browser)
	$(BIN)/python -m pytest -n auto --dist loadfile --no-loadscope-reorder

lint: setup            ## ruff (style), import-linter (the layers in pyproject.toml), mypy (types)
	$(BIN)/ruff check rafnn_cli tests examples
	$(BIN)/ruff format --check rafnn_cli tests examples
	$(BIN)/lint-imports
	$(BIN)/mypy

docs: setup           ## the docs site (MkDocs Material, API pages from the docstrings) → site/; warnings are errors
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

docs-tables: setup    ## regenerate docs/reference.md and the tables of runs in README.md and docs/ (python -m rafnn_cli.docs_tables)
	$(BIN)/python -m rafnn_cli.reference_doc > docs/reference.md.tmp && mv docs/reference.md.tmp docs/reference.md
	$(BIN)/python -m rafnn_cli.docs_tables

mutate: setup          ## every mutant of the numerics and analysis (hours: docs/testing.md)
	$(BIN)/python tests/mutation/mutate.py --jobs 2

mutate-sample: setup   ## the fixed, seeded sample CI runs (a few minutes; docs/testing.md)
	$(BIN)/python tests/mutation/mutate.py --sample 60 --seed 20261216 --jobs 2 --fail-under 75

bench: setup           ## numbers, not a timed test
	$(BIN)/rafnn bench

wheel: setup
	$(BIN)/python -m pip wheel --no-deps --no-build-isolation -w dist .

clean:
	rm -rf runs report tune dist build site .pytest_cache
