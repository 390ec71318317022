# The README's two commands: `make run` and `make test`. Each sets everything up
# on a fresh clone (venv, install, FMU build) before doing its job.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
FMUS   := fmus/build/.built
PYC    := $(VENV)/.compiled
NATIVE := $(VENV)/.native-built

.PHONY: run test test-all setup pyc fmus clean bench

# The install goes through uv (from PyPI into the venv) when it can: it resolves the same versions as pip
# (checked with `pip freeze` on both) about four times faster on a fresh clone. Without it, pip.
# `setup` then leaves compiled bytecode behind, beside the FMU build (make -j 2): a Python that
# may not write its caches (PYTHONDONTWRITEBYTECODE) otherwise recompiles every module it imports, about 4 s
# of CPU in each `cosim` process. A stale .pyc is never used (Python checks the source's size and time).
$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet uv || echo "uv not installed: the install goes through pip"

$(STAMP): pyproject.toml | $(BIN)/python
	if [ -x $(BIN)/uv ]; then $(BIN)/uv pip install --quiet --python $(BIN)/python -e '.[dask,test,tune]'; \
	else $(BIN)/python -m pip install --quiet -e '.[dask,test,tune]'; fi
	touch $(STAMP)

# The C extensions (setup.py): the negotiation codec's C layer (links/negotiation/_wire.c), the Newton
# loop's (controllers/backends/newton_kkt/_loop.c) and the FMI master's (cosim/fmi/_stepping.c), built in
# place: the editable install builds them once; this rebuilds them when a source changes, and `setup` when
# one does not import (deleted, or built from another source: each package's native.py checks its
# interface version).
NATIVE_SOURCES := setup.py links/negotiation/_wire.c controllers/backends/newton_kkt/_loop.c cosim/fmi/_stepping.c
NATIVE_BUILD := $(BIN)/python -W ignore setup.py --quiet build_ext --inplace
$(NATIVE): $(STAMP) $(NATIVE_SOURCES)
	$(NATIVE_BUILD)
	touch $(NATIVE)

$(FMUS): $(NATIVE) $(shell find fmus -path fmus/build -prune -o -type f \( -name '*.c' -o -name '*.h' -o -name '*.xml' \) -print) cosim/fmi/build.py
	$(BIN)/cosim fmu build
	touch $(FMUS)

# The installed packages' bytecode once per install (their test folders left out), the project's at each setup.
$(PYC): $(STAMP)
	$(BIN)/python -m compileall -q -j 0 -x 'site-packages/(.*/)?tests?/' "$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
	touch $(PYC)

pyc: $(PYC)
	$(BIN)/python -m compileall -q -j 0 cosim controllers links

setup: $(NATIVE)
	@$(BIN)/python -c "import links.negotiation.native, controllers.backends.newton_kkt.native, cosim.fmi.native" 2>/dev/null || $(NATIVE_BUILD)
	$(MAKE) --no-print-directory -j 2 pyc fmus

fmus: $(FMUS)

run: setup
	$(BIN)/cosim run docking --out results/docking --overwrite

# `make test`: the suite on two pytest-xdist workers (a test file per worker at a time; the real-time HIL
# files one after the other on one worker: tests/conftest.py), the fuzz tests at their quick counts, the
# 25 slowest durations at the end. `make test-all`: the same with every fuzz test at
# its full count (pytest --full: 10,000 hostile frames per decoder).
PYTEST_ARGS := -n 2 --durations=25

test: setup
	$(BIN)/lint-imports
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test-all: setup
	$(BIN)/lint-imports
	$(BIN)/python -m pytest $(PYTEST_ARGS) --full

bench: setup
	$(BIN)/cosim bench

clean:
	rm -rf fmus/build results build *.egg-info links/negotiation/_wire.*.so controllers/backends/newton_kkt/_loop.*.so cosim/fmi/_stepping.*.so $(NATIVE)
