# Everything runs from a local virtual environment, created on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= results

.PHONY: reproduce test lint bench clean docs mutation

# Installing also compiles the paper experiment's numba kernels into the kernel cache
# (`quadilc compile`, says so and how long), so the first reproduce runs warm.
$(BIN)/quadilc: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	$(BIN)/quadilc compile
	@touch $@

reproduce: $(BIN)/quadilc
	$(BIN)/quadilc reproduce --out $(OUT)

test: $(BIN)/quadilc
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/pytest

bench: $(BIN)/quadilc
	$(BIN)/quadilc bench all

clean:
	rm -rf $(VENV) $(OUT)

# The API reference and the notes in docs/ into docs/_build/html, warnings as errors.
docs: $(BIN)/sphinx-build
	$(BIN)/sphinx-build -W --keep-going -b html -q docs docs/_build/html

$(BIN)/sphinx-build: $(BIN)/quadilc
	$(BIN)/pip install --quiet -e ".[docs]"
	@touch $@

# Mutation testing with cosmic-ray over the modules of tests/mutation/modules.toml, each
# against its own tests (slow: not part of CI; docs/testing.md). Passes MUTATION_ARGS on,
# e.g. make mutation MUTATION_ARGS="--modules plant/mixer.py --sample 20".
MUTATION_ARGS ?=
mutation: $(BIN)/cosmic-ray
	$(BIN)/python tests/mutation/run.py $(MUTATION_ARGS)

$(BIN)/cosmic-ray: $(BIN)/quadilc
	$(BIN)/pip install --quiet -e ".[test,mutation]"
	@touch $@
