# Each target sets itself up: creates .venv, installs the project with pinned CPU torch.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.occgrasp-installed
OUT ?= out
PYTEST_ARGS ?=

.PHONY: venv test test-all lint demo bench bench-all clean results

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt torch==2.13.0
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev,ray,learned]'
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

# The README's test command: everything but the slow-marked tests (the whole suite took
# 19.5 min here, over the 15-minute budget); `make test-all` runs them too.
test: $(STAMP) lint
	$(BIN)/python -m pytest -q -m "not slow" $(PYTEST_ARGS)

test-all: $(STAMP) lint
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

demo: $(STAMP)
	$(BIN)/occgrasp demo --headless --out $(OUT)/demo

bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf $(OUT) .pytest_cache

# docs/results.md and the README's headline table, from the run summaries in docs/results/.
results: $(STAMP)
	$(BIN)/occgrasp report --markdown docs/results.md --headline README.md docs/results/*/
