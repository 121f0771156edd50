# The two commands a newcomer needs:  make demo   and   make test
# Each creates .venv from environment.txt on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench notebooks bundle clean-venv

# numpy's BLAS threads only fight each other on a small machine; the kernels are single-threaded.
export OPENBLAS_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

$(STAMP): environment.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -r environment.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/labkit demo localize --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check labkit tests autograder
	$(BIN)/mypy

notebooks: $(STAMP)
	$(BIN)/python -m labkit.bundle notebooks

bundle: $(STAMP)
	$(BIN)/labkit bundle --out dist

bench: $(STAMP)
	$(BIN)/labkit bench

clean-venv:
	rm -rf $(VENV)
