# Two commands for a newcomer: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# This lab machine has a CPU build of torch 2.13.0 on disk; anything else pulls several GB of CUDA.
# Elsewhere, override it: `make test TORCH_SPEC='torch>=2.1'`.
TORCH_SPEC ?= torch==2.13.0
DEMO_OUT ?= demo-out

.PHONY: demo test install bench default-body-model clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/sportscap demo --out $(DEMO_OUT)

test: $(STAMP)
	$(BIN)/python -m pytest -q

# bench/peer_opensim.py skips itself (one line, exit 0) without opensim (`pip install -e '.[peer]'`) or its model folder.
bench: $(STAMP)
	@for f in bench/*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

# Regenerates body/data/ from Anny (dev-only, ~530 MB of downloads, own venv .venv-anny; not run in CI):
# the npz in the Anny venv, then the marker layouts for it in the project venv.
ANNY_VENV := .venv-anny
default-body-model: $(STAMP)
	test -x $(ANNY_VENV)/bin/python || $(PYTHON) -m venv $(ANNY_VENV)
	$(ANNY_VENV)/bin/python -m pip install -q "$(TORCH_SPEC)"
	$(ANNY_VENV)/bin/python -m pip install -q anny==0.6.2 scipy
	$(ANNY_VENV)/bin/python scripts/make_default_body_model.py
	$(BIN)/python scripts/make_default_layouts.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache
