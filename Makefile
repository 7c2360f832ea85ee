# Two commands for a fresh machine (each bootstraps .venv when needed):
#   make run    the main job on the embedded default (search, AGX profile, synthetic data, SQLite)
#   make test   the linter (ruff, configured in pyproject.toml), then the test suite
#   make docs   the documentation site into site/ (mkdocs build --strict: a broken link fails)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: run train test lint bench install docs clean

$(VENV)/.fadnet-installed: pyproject.toml scripts/bootstrap.sh
	VENV=$(VENV) EXTRAS=dev bash scripts/bootstrap.sh

install: $(VENV)/.fadnet-installed

# the docs extra on top of the dev install (its own marker, so make install alone stays as it was)
$(VENV)/.fadnet-docs-installed: $(VENV)/.fadnet-installed pyproject.toml
	VENV=$(VENV) EXTRAS=dev,docs bash scripts/bootstrap.sh
	touch $@

docs: $(VENV)/.fadnet-docs-installed
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

run: install
	$(PY) -m fadnet_nas.search --budget-ms 66 --device agx

train: install
	$(PY) -m fadnet_nas.train --spec spaces/fadnet-t-ncc.yaml --out runs/fadnet-t-ncc-synthetic $(if $(wildcard runs/fadnet-t-ncc-synthetic/last.pth),--resume,)

lint: install
	$(PY) -m ruff check .

test: lint
	$(PY) -m pytest -q -n 2

# make bench RELEASED=/path/to/FADNet-PP adds the released code's column (a checkout of HKBU-HPML/FADNet-PP)
bench: install
	$(PY) benchmarks/bench_inference.py $(if $(RELEASED),--released $(RELEASED),)

clean:
	rm -rf $(VENV) build site *.egg-info .pytest_cache
