# The two commands of the quick start: `make demo` and `make test`. Both build .venv from pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
export MPLBACKEND := Agg

# Stale numba caches need no target here: the package drops its own at import when the sources of
# compiled code changed (src/sphere_mpc/compiled_cache.py), whatever starts it (make, pytest, sphere-mpc).

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip || echo "pip: not upgraded (offline?); the venv's pip is used"
	$(BIN)/python -m pip install --quiet -e '.[test]'
	tools/build-daqp-for-host $(BIN)/python
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sphere-mpc reproduce --quick --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/sphere-mpc bench --out out/bench

clean:
	rm -rf $(VENV) out .pytest_cache
