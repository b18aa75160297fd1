# Two entry points for a fresh machine: `make demo` and `make test`. Both create .venv when missing.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck install browser clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/sgpred --workspace sgpred-work demo

lint: $(STAMP)
	$(BIN)/ruff check sgpred tests benchmarks examples
	$(BIN)/ruff format --check sgpred tests benchmarks examples

typecheck: $(STAMP)
	$(BIN)/mypy

# The viewer's browser test (tests/test_viewer.py, marker "browser") drives the system Chromium. Run as
# root with apt-get, this installs it once when it is missing; otherwise that test skips, naming it.
browser:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing chromium (apt-get) for the browser test"; \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null \
			|| echo "could not install chromium; the browser test will be skipped"; \
	else \
		echo "chromium is not installed (installing it needs root and apt-get); the browser test will be skipped"; \
	fi

test: lint typecheck browser
	$(BIN)/python -m pytest -q

clean:
	rm -rf sgpred-work .pytest_cache .ruff_cache
