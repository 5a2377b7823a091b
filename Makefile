# The two commands of the README: `make demo` (main job) and `make test` (whole suite).
# Each sets up its own virtual environment in .venv on first use.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

TYPECHECK := build/typecheck

.PHONY: demo test lint bench clean

$(BIN)/activate: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# a CPU build of torch first: an unpinned torch (from stable-baselines3) would pull a multi-GB CUDA build
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[dev,rl,viewer,distributed,nevergrad]"
	touch $(BIN)/activate

demo: $(BIN)/activate
	$(BIN)/silenv track --out runs/demo --overwrite

# lint, type-check and check the layers, then the suite; a renderer that cannot run here (no EGL) fails it
# instead of skipping
test: lint
	SILENV_REQUIRE_ALL_RENDERERS=1 $(BIN)/python -m pytest -q

# mypy and import-linter read the installed layout (optimizers/ is silenv/optimizers there), built into
# $(TYPECHECK) without dependencies in a few seconds
lint: $(BIN)/activate
	$(BIN)/ruff check silenv optimizers tests experiments
	rm -rf $(TYPECHECK) build/lib  # setuptools builds in build/lib: no file left there from an older tree
	$(BIN)/python -m pip install --quiet --no-deps --target $(TYPECHECK) .
	$(BIN)/mypy $(TYPECHECK)/silenv
	cd $(TYPECHECK) && $(CURDIR)/$(BIN)/lint-imports --no-cache $(CURDIR)/pyproject.toml

bench: $(BIN)/activate
	$(BIN)/python experiments/bench_renderers.py --json runs/bench.json --markdown runs/bench.md

clean:
	rm -rf $(VENV) runs build .pytest_cache
