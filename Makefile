# untwine: `make demo` sets up .venv and runs the main job; `make test` sets up .venv and runs the tests.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test lint mutation setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (untwine needs Python 3.11)" >&2; exit 2; }
	@if ! ldconfig -p 2>/dev/null | grep -q libEGL.so.1; then \
		echo "installing Mesa EGL for headless rendering (apt)"; \
		(apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6) >/dev/null; \
	fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/untwine demo

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/lint-imports
	$(BIN)/python -m pytest

# mutation testing of the core modules (mutmut; about an hour on two cores; not part of `make test`)
mutation: $(STAMP)
	$(BIN)/python benchmarks/mutation.py

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache
