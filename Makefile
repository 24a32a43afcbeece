# `make demo` and `make test` set everything up on a fresh machine: a .venv with the host extra.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.fogsight-installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# torch first, pinned: pip takes the local CPU build instead of a multi-GB CUDA one.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[host,dev]'
	touch $@

demo: $(STAMP)
	$(BIN)/fogsight synth out/demo/drive --k 0.03 --frames 25 --vehicle 40
	$(BIN)/fogsight dehaze out/demo/drive/frame_*.png --out out/demo/dehazed --maps

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/fogsight bench dehaze

clean:
	rm -rf $(VENV) out build *.egg-info
