# Two commands do all the set-up on a fresh machine: `make train` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
# torch, the version the project is tested with. Where it comes from when $(VENV) has none (README "torch"):
#   TORCH_INDEX empty: pip's configured indexes. PyPI's Linux wheel is the CUDA build (a GPU machine); a pip whose
#     find-links holds the CPU wheel (this project's development machines) takes that one.
#   TORCH_INDEX=https://download.pytorch.org/whl/cpu: the CPU build (a CPU-only machine).
# A torch of this version already in $(VENV), CPU or CUDA build, is kept: the project is then installed under a
# constraint naming that exact build, so no dependency can swap it for another.
TORCH_VERSION ?= 2.13.0
TORCH_INDEX ?=
TORCH_CONSTRAINT := $(VENV)/torch-constraint.txt
STAMP := $(VENV)/.installed

.PHONY: install train test bench clean

$(STAMP): pyproject.toml setup.py Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	@if $(PY) -c "import sys, torch; sys.exit(torch.__version__.split('+')[0] != '$(TORCH_VERSION)')" 2>/dev/null; \
	then echo "torch: keeping $$($(PY) -c 'import torch; print(torch.__version__)') already in $(VENV)"; \
	else echo "$(PIP) install torch==$(TORCH_VERSION) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))"; \
	     $(PIP) install --quiet "torch==$(TORCH_VERSION)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)); fi
	$(PY) -W ignore -c "import torch; print('torch==' + torch.__version__)" > $(TORCH_CONSTRAINT)
	$(PIP) install --quiet -c $(TORCH_CONSTRAINT) -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

train: $(STAMP)
	$(VENV)/bin/legged-cmorl train --task quadruped $(TRAIN_ARGS)

# The explorer's browser tests need chromium: tests/browser_setup.py finds it, installs it with apt-get where it
# can (root), or says in one line why those tests are skipped.
test: $(STAMP)
	@$(PY) tests/browser_setup.py
	MUJOCO_GL=egl $(PY) -m pytest $(PYTEST_ARGS)

bench: $(STAMP)
	$(VENV)/bin/legged-cmorl bench env --task quadruped --json

clean:
	rm -rf $(VENV) build *.egg-info
