# gm: the two quick-start commands are `make demo` and `make test`; both set up first.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: setup demo test clean

setup:
	@bash scripts/setup.sh

demo: setup
	@$(PY) scripts/demo.py

test: setup
	@$(PY) -m pytest -q tests $(PYTEST_ARGS)

clean:
	rm -rf build out
