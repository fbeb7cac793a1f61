# The two commands of the README. Both create .venv on first use:
# torch 2.13.0 (CPU build) is installed first, by its pin, then the project with its dev extras.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
TORCH_PIN := torch==2.13.0
# The CPU wheel that lies on this workplace's machines; elsewhere pip takes the pin from the
# PyTorch CPU index (never an unpinned torch, which would pull a CUDA build of several GB).
TORCH_CPU_INDEX := https://download.pytorch.org/whl/cpu

.PHONY: train test lint bench clean-venv

$(VENV)/.installed: pyproject.toml setup.py vecsim/_softdtw_kernel.c vecsim/_softdtw_kernel.h
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_PIN) || \
		$(PY) -m pip install --quiet $(TORCH_PIN) --index-url $(TORCH_CPU_INDEX)
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

# A short default training: speed scenario, 16 environments, 3,200 frames (10 updates of 20 steps
# per environment), a few minutes on 2 cores; ends with a summary of its best sequence.
train: $(VENV)/.installed
	$(PY) -m agents.train --num-envs 16 --scenario speed --total-frames 3200 --n-steps 20 \
		--seed 0 --out runs/default --overwrite

test: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m pytest

lint: $(VENV)/.installed
	$(PY) -m ruff check .

bench: $(VENV)/.installed
	$(PY) -m eval.bench sim

clean-venv:
	rm -rf $(VENV)
