# jdof-pipe developer entry points. Each target creates/uses a venv and installs what it needs.
# torch is installed first, pinned (TORCH_SPEC): an unpinned torch would pull a multi-GB CUDA build.
# GPU users: make test TORCH_SPEC='torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128'
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
REAL_DATA ?= $(firstword $(wildcard ../shared/real-data) $(wildcard /work/shared/real-data))
DEMO_MANIFEST ?= manifests/synthetic-demo.yaml

.PHONY: install test demo clean-cache

$(BIN)/jdof-pipe: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check $(TORCH_SPEC)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test,onnx]'
	touch $@

install: $(BIN)/jdof-pipe

test: install
	JDOF_REAL_DATA=$${JDOF_REAL_DATA:-$(REAL_DATA)} $(BIN)/python -m pytest -q

demo: install
	$(BIN)/jdof-pipe run all -m $(DEMO_MANIFEST)
	$(BIN)/jdof-pipe results -m $(DEMO_MANIFEST)

clean-cache:
	rm -rf .jdof-cache
