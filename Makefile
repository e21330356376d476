# Two entry points: `make run` (install, then the whole pipeline on the default preset)
# and `make test` (install, then the test suite). Everything lives in .venv in the repo.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
PRESET ?= default
export NUMBA_CACHE_DIR ?= $(CURDIR)/.cache/numba
# Some machines set PYTHONDONTWRITEBYTECODE: every process (each test worker, each
# command a test starts) would then compile faultbed and rewrite the tests again
# (~5 s per pytest worker). Bytecode goes to __pycache__, which git ignores.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: install run test test-exact test-all lint bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	# TSB-AD is the reference VUS-PR for tests only; its own dependency list is huge.
	$(BIN)/pip install --quiet --no-deps TSB-AD==1.5
	# Compile the Numba kernels once into .cache/numba (~35 s), so that neither the
	# first run nor each test worker process compiles them again.
	$(BIN)/python -m faultbed.detector.compile
	touch $@

install: $(BIN)/.installed

run: install
	$(BIN)/faultbed run --preset $(PRESET)

# Both cores (pytest-xdist); `--dist load` hands tests out one by one as workers free.
test: install
	$(BIN)/pytest -q -n 2 --dist load

# The tests that assert equal bits or determinism, again on other kernels: OpenBLAS's
# oldest x86-64 one and torch's plain CPU kernels. A claim that holds on one CPU's
# kernels only fails here, not on a user's machine (CI runs it after `make test`).
test-exact: install
	OPENBLAS_CORETYPE=Prescott ATEN_CPU_CAPABILITY=default $(BIN)/pytest -q -m 'exact and not slow'

test-all: install
	$(BIN)/pytest -q -m ''

lint: install
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: install
	$(BIN)/faultbed bench

clean:
	rm -rf $(VENV) .cache build *.egg-info
