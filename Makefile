# Two commands: `make demo` (install + demo on the embedded sample) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	# torch first, pinned: where pip finds the local CPU wheel of 2.13.0 it takes that one; a bare `torch` (or a
	# range another package asks for) would pull a multi-GB CUDA build from the index.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test,ray,render]'
	# the BlazePose model file of the render:blazepose source ships in this wheel; --no-deps because mediapipe itself
	# is never imported (it wants numpy < 2): dwbench reads the file in place and checks its SHA-256.
	$(BIN)/pip install -q --no-deps mediapipe==0.10.14
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/dwbench demo --out demo_out

test: $(STAMP)
	$(BIN)/ruff check dwbench tests benchmarks    # lint (pyproject.toml [tool.ruff]) before the tests
	$(BIN)/mypy                                   # types of dwbench/ (pyproject.toml [tool.mypy])
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) demo_out runs
