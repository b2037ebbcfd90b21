# The two commands of the README: `make demo` (a headless simulated run and its video) and
# `make test` (the whole test suite); `make docs` builds the docs site (mkdocs, strictly),
# `make workbook` regenerates the lab workbook, docs/lab.md (a minute or two: it reruns the
# experiments), `make benchdoc` the benchmarks page. All build .venv first from pyproject.toml.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs workbook benchdoc install clean

# setuptools installs our top-level folders as beliefbot.<folder> through an import finder and,
# for every such editable install, warns that a folder named like the package in the working
# directory may shadow it. There is no beliefbot/ folder to shadow anything, and the layout is
# the architecture (DESIGN.md), so that one warning, matched by its text, is silenced; any
# other warning still shows.
QUIET_EDITABLE := PYTHONWARNINGS="ignore:Editable installation"

$(STAMP): pyproject.toml
	@echo "installing beliefbot and its dependencies into $(VENV) (pip, quiet)"
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install --quiet --upgrade pip
	@$(QUIET_EDITABLE) $(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/beliefbot run

# The pages' tests drive Debian's Chromium (Playwright's own browser download is not reachable
# everywhere); installed here when missing, which needs root, as CI has.
CHROMIUM := /usr/bin/chromium

$(CHROMIUM):
	@echo "installing Debian's chromium for the browser tests (apt-get, quiet)"
	@apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null

# Two worker processes (pytest-xdist), each taking whole test files (--dist loadfile), so that
# a file's module fixtures are built once; the tests share no port (TCP port 0, a pty each),
# no file (tmp_path, a range-table cache per process) and write numba's cache atomically.
test: $(STAMP) $(CHROMIUM)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# The docs site, strictly built (a broken link fails); mkdocs comes with the docs extra.
docs: $(STAMP)
	@$(BIN)/python -c "import mkdocs, material" 2>/dev/null || $(QUIET_EDITABLE) $(BIN)/python -m pip install --quiet -e '.[docs]'
	$(BIN)/python -m mkdocs build --strict

workbook: $(STAMP)
	$(BIN)/beliefbot workbook

# the benchmarks page from the stored bench JSON (`beliefbot benchdoc --run fast` reruns the quick benches)
benchdoc: $(STAMP)
	$(BIN)/beliefbot benchdoc

clean:
	rm -rf $(VENV) build site *.egg-info
