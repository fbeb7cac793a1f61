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
# sequences and classifiers, the robustness sweep of results/default, and the accuracy against
# hardware uncertainty with the reliability diagrams of results/uncertainty/.
FIGURES := docs/figures
figures: $(VENV)/.installed
	rm -f $(FIGURES)/*.png $(FIGURES)/robustness.csv
	$(PY) -m eval.plots --run results/default --out $(FIGURES) --prefix default_
	$(PY) -m eval.plots --run results/speed-50 --out $(FIGURES) --prefix speed-50_
	$(PY) -m eval.plots --run results/fuel-50 --out $(FIGURES) --prefix fuel-50_
	$(PY) -m eval.robustness --run results/default --seeds 3 --out $(FIGURES)
	for m in deployer deployer6; do $(PY) -m eval.classifiers --rows results/uncertainty/$$m.json \
		--plot $(FIGURES)/uncertainty_$$m.png --reliability $(FIGURES)/reliability_$$m.png > /dev/null || exit 1; done

# The runs of results/ again, from scratch (about half an hour on 2 cores for the trainings, some
# hours for the identification tables; each replaces its folder only once its new files stand).
# results/README.md names each run's command.
E := results/excite
U := --noise 1,2 --uncertainty 0,0.5,1,2,4 --methods limit,limit-mc,marginal,likelihood,lsq-hw,lsq,softdtw-hw,softdtw \
	--assume-noise --paired --json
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
	$(PY) -m eval.excite pitch --slots 1 --budget-s 5 --out $(E)/pitch --overwrite
	$(PY) -m eval.excite prbs --slots 5 --budget-s 20 --out $(E)/prbs --overwrite
	$(PY) -m eval.excite 3211 --slots 5 --budget-s 20 --out $(E)/3211 --overwrite
	$(PY) -m eval.excite chirp --slots 5 --out $(E)/chirp --overwrite
	$(PY) -m eval.excite file --sequence configs/sequences/thrusters4.json --manifest deployer6 \
		--out $(E)/deployer6-thrusters4 --overwrite
	$(PY) -m eval.excite 3211 --axis z --slots 5 --budget-s 15.5 --manifest deployer6 --out $(E)/deployer6-3211z --overwrite
	$(PY) -m eval.excite file --sequence configs/sequences/thrusters5.json --manifest deployer6 \
		--out $(E)/deployer6-thrusters5 --overwrite
	for u in 0 1; do $(PY) -m agents.design --manifest deployer6 --scenario fuel --distance likelihood \
		--uncertainty $$u --min-slots 4 --max-slots $$((4 + u)) --starts 2 --init configs/sequences/thrusters4.json \
		--no-progress --out results/design6-fuel-likelihood$$([ $$u = 1 ] && echo -u1) --overwrite || exit 1; done
	$(PY) -m agents.design --manifest deployer6 --scenario speed --distance likelihood --uncertainty 1 \
		--min-slots 5 --max-slots 5 --starts 2 --init configs/sequences/thrusters4.json --no-progress \
		--out results/design6-speed-likelihood-u1 --overwrite
	$(PY) -m eval.classifiers --runs results/default results/design-speed $(E)/pitch $(E)/prbs $(E)/3211 $(E)/chirp \
		--series 100 --noise 1,2,4 --methods softdtw,lsq,likelihood --paired --json > results/classifiers-deployer.json.tmp
	$(PY) -m eval.classifiers --runs results/design6-fuel-likelihood $(E)/deployer6-thrusters4 $(E)/deployer6-3211z \
		--series 300 --noise 1,2 --methods likelihood,softdtw,lsq --paired --json > results/classifiers-deployer6.json.tmp
	mkdir -p results/uncertainty
	$(PY) -m eval.classifiers --runs results/default results/design-speed $(E)/3211 --series 50 $(U) \
		> results/uncertainty/deployer.json.tmp
	$(PY) -m eval.classifiers --runs $(E)/deployer6-thrusters4 results/design6-fuel-likelihood-u1 \
		results/design6-fuel-likelihood --series 30 $(U) > results/uncertainty/deployer6.json.tmp
	$(PY) -m eval.classifiers --runs $(E)/deployer6-thrusters4 $(E)/deployer6-thrusters5 \
		results/design6-speed-likelihood-u1 --series 100 --noise 1,2 --uncertainty 1 \
		--methods marginal,limit,likelihood,lsq-hw,softdtw-hw,softdtw --assume-noise --paired --json \
		> results/uncertainty/deployer6-goal.json.tmp
	$(PY) -m eval.detection --run $(E)/deployer6-thrusters4 --payload P6 --mass-errors 0,50,100,200,400 --series 20 \
		--noise 2 --uncertainty 1 --methods marginal,lsq-hw,softdtw-hw,likelihood --json \
		> results/uncertainty/deployer6-detection.json.tmp
	for f in results/classifiers-deployer results/classifiers-deployer6 results/uncertainty/deployer \
		results/uncertainty/deployer6 results/uncertainty/deployer6-goal results/uncertainty/deployer6-detection; do \
		mv $$f.json.tmp $$f.json; done

clean-venv:
	rm -rf $(VENV)
