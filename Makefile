# qbss_pin: `make demo` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test demo bench docs lint clean

install: $(STAMP)

# Re-run only when the package metadata changes; creating the venv is idempotent.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip "setuptools>=77" wheel
	$(PY) -m pip install --quiet -e ".[test]"
	$(VENV)/bin/qbss-pin warmup
	touch $(STAMP)

test: install
	$(PY) -m pytest -q

demo: install
	$(VENV)/bin/qbss-pin run paper --controller all --out out/paper --force

bench: install
	$(PY) benchmarks/run_all.py

# The documentation site into site/: strict (a warning fails), then checked to load nothing
# from the network; open site/index.html from disk.
docs: install
	NO_MKDOCS_2_WARNING=1 DISABLE_MKDOCS_2_WARNING=true $(PY) -m mkdocs build --strict
	$(PY) docs_gen/check_offline.py site
	@echo "documentation: site/index.html (opens from disk, works offline)"

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf out build dist site *.egg-info
