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

# Until PPO training lands (issue 5), `make train` simulates the reference deployer: every
# configuration under the four-slot thruster sequence, 10 noisy realisations each.
train: $(VENV)/.installed
	@echo "make train: PPO training is not built yet; simulating the reference deployer instead"
	@for stage in 0 1 2; do \
		$(PY) -m vecsim.simulate --manifest deployer --stage $$stage \
			--sequence configs/sequences/thrusters4.json --realisations 10 --seed $$stage \
			--out runs/default/stage$$stage.npz --plot runs/default/stage$$stage.png || exit 1; \
	done

test: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m pytest

lint: $(VENV)/.installed
	$(PY) -m ruff check .

bench: $(VENV)/.installed
	$(PY) -m eval.bench sim

clean-venv:
	rm -rf $(VENV)
