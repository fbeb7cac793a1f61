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

.PHONY: train test lint bench figures results clean-venv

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

# Every figure of docs/ from the committed runs in results/, without training: plots of their
# sequences and classifiers, and the robustness sweep of results/default.
FIGURES := docs/figures
figures: $(VENV)/.installed
	rm -f $(FIGURES)/*.png $(FIGURES)/robustness.csv
	$(PY) -m eval.plots --run results/default --out $(FIGURES) --prefix default_
	$(PY) -m eval.plots --run results/speed-50 --out $(FIGURES) --prefix speed-50_
	$(PY) -m eval.plots --run results/fuel-50 --out $(FIGURES) --prefix fuel-50_
	$(PY) -m eval.robustness --run results/default --seeds 3 --out $(FIGURES)

# The runs of results/ again, from scratch (about half an hour on 2 cores; each replaces its
# folder only once its first checkpoint stands). results/README.md names each run's command.
results: $(VENV)/.installed
	$(PY) -m agents.train --num-envs 16 --scenario speed --total-frames 5120 --n-steps 20 \
		--eval-envs 16 --seed 0 --no-progress --out results/default --overwrite
	$(PY) -m eval.robustness --run results/default --seeds 3
	for s in speed fuel; do $(PY) -m agents.train --num-envs 16 --scenario $$s --n-steps 20 \
		--total-frames 16000 --eval-envs 8 --eval-draws 0 --seed 0 --no-progress \
		--out results/$$s-50 --overwrite || exit 1; done
	$(PY) -m agents.train --num-envs 16 --no-progress --out results/card --overwrite
	$(PY) -m agents.design --no-progress --out results/design-speed --overwrite
	$(PY) -m eval.baselines --run results/default --run results/design-speed --paired --json \
		> results/baselines.json.tmp && mv results/baselines.json.tmp results/baselines.json
	rm -f results/default/checkpoint.pt results/speed-50/checkpoint.pt results/fuel-50/checkpoint.pt

clean-venv:
	rm -rf $(VENV)
