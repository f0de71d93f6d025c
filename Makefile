# The two commands of the quick start: `make demo` and `make test`. Both build .venv from pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
export MPLBACKEND := Agg

# numba caches compiled kernels per source file but does not notice edits to the files they call into:
# drop the caches whenever any numba module changes (fresh clones and CI have none).
NUMBA_SRC := $(sort $(shell grep -rl --include='*.py' numba src))
NUMBA_HASH := $(shell cat $(NUMBA_SRC) 2>/dev/null | cksum | cut -d' ' -f1)

.PHONY: demo test lint bench clean numba-cache

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	tools/build-daqp-for-host $(BIN)/python
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

numba-cache: $(STAMP)
	@if [ "$$(cat $(VENV)/.numba-hash 2>/dev/null)" != "$(NUMBA_HASH)" ]; then \
		find src -name '*.nbi' -delete; find src -name '*.nbc' -delete; echo $(NUMBA_HASH) > $(VENV)/.numba-hash; fi

demo: $(STAMP) numba-cache
	$(BIN)/sphere-mpc reproduce --quick --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

test: $(STAMP) numba-cache lint
	$(BIN)/python -m pytest -q

bench: $(STAMP) numba-cache
	$(BIN)/sphere-mpc bench --out out/bench

clean:
	rm -rf $(VENV) out .pytest_cache
