"""Seed-fixed outputs of every command, recorded so that a refactor can show it changed nothing.

``produce(workdir)`` runs a small seeded training and the commands that read a run (identify,
robustness, baselines), steps the environments of both shipped manifests with fixed actions, and
returns what they wrote or printed: numbers as exact floats, files as text. Timings are left out;
the benchmarks' JSON outputs are kept as their field names only.

The last bits of those numbers depend on the CPU: torch picks its vector kernels by instruction
set, and the soft-DTW kernel is built for the machine it runs on (``-march=native``); a training
carries a difference in the last bit into every later number. ``tests/data/golden.json`` therefore
holds one record per machine kind (``machine_kind``).

    python -m tests.golden --write         # record this machine's kind, and drop the others
    python -m tests.golden --write --add   # record this machine's kind, and keep the others

``tests/test_golden.py`` compares a fresh ``produce`` with the record of this machine's kind, and
only where none is recorded, with the others to round-off. When a change is meant to move numbers
(a defect fixed), re-record with ``--write`` and say in the commit which numbers moved: it drops
the other kinds' records, which are stale then, and their machines compare to round-off until
they are recorded there with ``--add``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import platform
import sys
from pathlib import Path

import numpy as np
import torch

from tests.helpers import training_flags

GOLDEN = Path(__file__).parent / "data" / "golden.json"
TRAIN_FLAGS = training_flags(num_envs=4, total_frames=32, batch_size=8, eval_envs=2, seed=0)


def machine_kind() -> str:
    """A proxy for what the last bits of the numbers depend on: the CPU's architecture and the
    vector instruction set that torch dispatches to (``x86_64-AVX2``, ``x86_64-AVX512``, ...). It
    leaves out what else may move them (the soft-DTW kernel's build for the CPU, the torch
    version); a machine that differs only there falls to the round-off comparison."""
    return f"{platform.machine()}-{torch.backends.cpu.get_cpu_capability()}"


def read_records() -> dict:
    """The recorded outputs by machine kind ({} when there is no file)."""
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}


def _run(main, argv) -> str:
    """Run a command's ``main(argv)`` in this process; its stdout (it must exit 0)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"{argv} exited {code}")
    return out.getvalue()


def _keys(value):
    """The field names of a JSON value, nested; lists by their first element."""
    if isinstance(value, dict):
        return {k: _keys(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_keys(value[0])] if value else []
    return None


def _gym_rollout(manifest: str, scenario: str, steps: int, seed: int) -> list[dict]:
    import gymnasium as gym

    from vecsim.envs.gym import DeployerGymEnv

    env = DeployerGymEnv(manifest=manifest, scenario=scenario, seed=seed)
    env.reset(seed=seed)
    space = env.action_space
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        action = rng.uniform(space.low, space.high).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        out.append({"reward": reward, "terminated": terminated, "truncated": truncated,
                    **{k: info[k] for k in ("f1", "thruster_cost", "wheel_cost")}})  # fmt: skip
        if terminated or truncated:
            env.reset()
    assert isinstance(space, gym.spaces.Box)
    return out


def _batched_rollout(manifest: str, steps: int, seed: int) -> list[dict]:
    from vecsim.envs.torchrl import DeployerEnv

    env = DeployerEnv(num_envs=3, manifest=manifest, scenario="fuel", seed=seed)
    g = torch.Generator().manual_seed(seed)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    td = env.reset()
    out = []
    for _ in range(steps):
        td["action"] = low + (high - low) * torch.rand(low.shape, generator=g)
        step, td = env.step_and_maybe_reset(td)
        out.append({k: step["next", k].reshape(-1).tolist() for k in ("reward", "f1", "done")})
    return out


def _classifier_summary(path: Path) -> dict:
    c = torch.load(path, weights_only=True)
    centers = torch.as_tensor(c["barycenters"])
    return {"configurations": list(c["configurations"]), "threshold": float(c["threshold"]),
            "barycenter_sum": float(centers.sum()), "barycenter_abs_sum": float(centers.abs().sum()),
            "shape": list(centers.shape)}  # fmt: skip


def produce(workdir: Path) -> dict:
    from agents.train import main as train
    from eval.baselines import main as baselines
    from eval.bench.cli import main as bench
    from eval.bench.compare_softdtw import main as compare
    from eval.identify import main as identify
    from eval.robustness import main as robustness
    from vecsim.physics.simulate import main as simulate

    workdir = Path(workdir)
    run = workdir / "run"
    result = {}
    printed = _run(train, TRAIN_FLAGS + ["--out", str(run)])
    result["train_summary_line"] = printed.splitlines()[-1]
    result["metrics_csv"] = (run / "metrics.csv").read_text()
    result["best_sequence"] = json.loads((run / "best_sequence.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    result["summary"] = summary
    result["classifier"] = _classifier_summary(run / "classifier.pt")

    for stage in (0, 2):
        npz = workdir / f"stage{stage}.npz"
        _run(simulate, ["--manifest", "deployer", "--stage", str(stage), "--sequence",
                        str(run / "best_sequence.json"), "--realisations", "2", "--seed", str(7 + stage),
                        "--out", str(npz)])  # fmt: skip
        result[f"classify_stage{stage}"] = json.loads(
            _run(identify, ["classify", "--run", str(run), "--telemetry", str(npz), "--json"])
        )
    duration = str(sum(slot["duration"] for slot in result["best_sequence"]))
    fitted = workdir / "fitted.pt"
    _run(identify, ["fit", "--telemetry", str(workdir / "stage0.npz"), str(workdir / "stage2.npz"),
                    "--labels", "full", "empty", "--duration", duration, "--out", str(fitted)])  # fmt: skip
    result["fitted_classifier"] = _classifier_summary(fitted)

    _run(robustness, ["--run", str(run), "--multipliers", "1,3", "--seeds", "1"])
    with open(run / "robustness.csv", newline="") as handle:
        result["robustness"] = list(csv.DictReader(handle))
    printed = _run(baselines, ["--run", str(run), "--budget-steps", "12", "--population", "3", "--evals", "1",
                               "--score-envs", "2", "--json"])  # fmt: skip
    result["baselines"] = json.loads(printed.replace(str(run), "run"))  # the row's name holds the folder

    result["gym_deployer_speed"] = _gym_rollout("deployer", "speed", 6, seed=3)
    result["batched_deployer6_fuel"] = _batched_rollout("deployer6", 3, seed=1)

    comparison = json.loads(
        _run(compare, ["--cases", "random", "--no-kernels", "--no-episode", "--json", "--repeats", "1"])
    )
    case = comparison["cases"][0]
    errors = (
        "dist_rel_err",
        "grad_rel_err",
        "min_ari",
        "barycenter_objective_rel_diff",
        "max_inertia_rel_diff",
    )
    result["compare_random"] = {k: case[k] for k in errors}
    result["compare_fields"] = _keys(comparison)
    sim = json.loads(_run(bench, ["sim", "--batches", "2", "--seconds", "0.5", "--repeats", "1",
                                  "--numpy-batch", "1", "--json"]))  # fmt: skip
    result["bench_sim_fields"] = _keys(sim)
    env = json.loads(_run(bench, ["env", "--num-envs", "2", "--steps", "1", "--json"]))
    result["bench_env_fields"] = _keys(env)
    return result


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:] not in (["--write"], ["--write", "--add"]):
        sys.exit("usage: python -m tests.golden --write [--add]")
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        data = json.loads(json.dumps(produce(Path(tmp))))  # the JSON round trip the test compares
    records = read_records() if "--add" in sys.argv else {}
    records[machine_kind()] = data
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n")
    print(f"-> {GOLDEN}: {', '.join(sorted(records))}")
