# The two commands of the README. Both create .venv on first use:
# torch 2.13.0 (CPU build) is installed first, by its pin, then the project with its dev extras.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# The CPU build by its local version label: PyPI's torch==2.13.0 for Linux is the CUDA build,
# several GB with its nvidia packages. pip takes +cpu from a local wheel where one lies (as on
# this workplace's machines), else from the PyTorch CPU index. pyproject's torch==2.13.0 is
# satisfied by it, so the project's install adds no other torch.
TORCH_PIN := torch==2.13.0+cpu
TORCH_CPU_INDEX := https://download.pytorch.org/whl/cpu

.PHONY: train test lint bench figures clean-venv

$(VENV)/.installed: pyproject.toml setup.py vecsim/softdtw/_kernel.c vecsim/softdtw/_kernel.h
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_PIN) || \
		$(PY) -m pip install --quiet $(TORCH_PIN) --index-url $(TORCH_CPU_INDEX)
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

# A short default training: speed scenario, 16 environments, 5,120 frames (16 updates of 20 steps
# per environment), under 2 minutes on 2 cores (16 evaluation environments, not the trainer's
# 32: scoring 7 candidates on 32 after every update takes it to 2 minutes); ends with a summary
# of its best sequence.
train: $(VENV)/.installed
	$(PY) -m agents.train --num-envs 16 --scenario speed --total-frames 5120 --n-steps 20 \
		--eval-envs 16 --seed 0 --out runs/default --overwrite

test: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest

lint: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: $(VENV)/.installed
	$(PY) -m eval.bench sim

# Every figure of docs/ from its named run: runs/default (make train), runs/speed-50 and
# runs/fuel-50 (the 50-update runs of docs/RESULTS.md, about 6 minutes each here). A run that is
# missing is trained first; one that exists is only plotted.
FIGURES := docs/figures
runs/default/summary.json: | $(VENV)/.installed
	$(MAKE) train
runs/%-50/summary.json: | $(VENV)/.installed
	$(PY) -m agents.train --num-envs 16 --scenario $* --n-steps 20 --total-frames 16000 --seed 0 \
		--eval-envs 8 --eval-draws 0 --out runs/$*-50 --overwrite --no-progress

figures: runs/default/summary.json runs/speed-50/summary.json runs/fuel-50/summary.json
	rm -f $(FIGURES)/*.png $(FIGURES)/robustness.csv
	$(PY) -m eval.plots --run runs/default --out $(FIGURES) --prefix default_
	$(PY) -m eval.plots --run runs/speed-50 --out $(FIGURES) --prefix speed-50_
	$(PY) -m eval.plots --run runs/fuel-50 --out $(FIGURES) --prefix fuel-50_
	$(PY) -m eval.robustness --run runs/default --seeds 3 --out $(FIGURES)

clean-venv:
	rm -rf $(VENV)
