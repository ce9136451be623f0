# Everything runs from a local virtual environment, created on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= results

.PHONY: reproduce test lint bench clean

$(BIN)/quadilc: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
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
