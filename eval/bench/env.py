"""``env``: environment steps per second of ``DeployerEnv`` (TorchRL, batched) at several numbers of
environments, on ``--manifest``, in two modes (``--modes``): ``exact`` (exact k-means in float64 and
the eager simulator step: the tslearn-equal path) and ``incremental`` (the shipped default:
incremental k-means in float32 and the fused step); and of the paper-style reference environment
(``eval.bench.reference_env``: numpy one spacecraft at a time, tslearn k-means every step), on the
default scenario, uniform random actions from a fixed seed, ``--steps`` steps each (10 = one full
episode, so every series length of an episode is clustered), finished environments reset as a
collector would. The time is split into simulation, clustering and the rest; the first step, which
compiles the fused step where inductor's cache does not hold it yet, is timed on its own.
"""

from __future__ import annotations

import dataclasses
import platform
import time

import torch

from eval.bench.reference_env import ReferenceDeployerEnv
from vecsim.episodes.core import BatchedSimulator
from vecsim.episodes.labellers import IncrementalClusterer, KMeansClusterer
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario


class Timed:
    """A simulator or clusterer that counts the wall time spent in its ``method``; every other
    attribute is the wrapped object's."""

    def __init__(self, inner, method: str):
        self.inner, self.method, self.seconds = inner, method, 0.0

    def __getattr__(self, name):
        attr = getattr(self.inner, name)
        if name != self.method:
            return attr

        def timed(*args, **kwargs):
            start = time.perf_counter()
            out = attr(*args, **kwargs)
            self.seconds += time.perf_counter() - start
            return out

        return timed


def _random_actions(low: torch.Tensor, high: torch.Tensor, shape: tuple, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return low + (high - low) * torch.rand(*shape, low.numel(), generator=g, dtype=torch.float64)


def bench_deployer_env(num_envs: int, steps: int, scenario: str, manifest: str, mode: str, seed: int) -> dict:
    """Environment steps per second of ``DeployerEnv`` with ``num_envs`` environments: ``mode``
    "exact" is the tslearn-equal path (exact k-means in float64, the eager simulator step),
    "incremental" the shipped default (incremental k-means in float32, the fused step). The first
    step, which compiles the fused step where it is not cached yet, is timed on its own."""

    from vecsim.envs.torchrl import DeployerEnv

    scenario = load_scenario(scenario)
    exact = mode == "exact"
    settings = dataclasses.replace(scenario.classifier, mode=mode, dtype="float64" if exact else "float32")
    scenario = dataclasses.replace(scenario, classifier=settings)
    clusterer = (KMeansClusterer if exact else IncrementalClusterer)(settings)
    simulator, clusterer = Timed(BatchedSimulator(fused=not exact), "run_slot"), Timed(clusterer, "labels")
    env = DeployerEnv(
        num_envs=num_envs, manifest=manifest, scenario=scenario, seed=seed, simulator=simulator,
        clusterer=clusterer,
    )  # fmt: skip
    actions = _random_actions(env.core.low, env.core.high, (steps, num_envs), seed).float()
    start = time.perf_counter()
    env.reset()
    env.step(env.reset().set("action", actions[0]))
    first = time.perf_counter() - start
    simulator.seconds = clusterer.seconds = 0.0
    env.set_seed(seed)
    td = env.reset()
    start = time.perf_counter()
    for k in range(steps):
        td["action"] = actions[k]
        out, td = env.step_and_maybe_reset(td)
    wall = time.perf_counter() - start
    return {
        "mode": mode,
        "first_step_s": first,
        **_row(f"DeployerEnv x{num_envs} {mode}", num_envs * steps, wall, simulator, clusterer),
    }


def bench_reference_env(steps: int, scenario: str, manifest: str, seed: int) -> dict:
    """Steps per second of the numpy + tslearn reference environment (one environment)."""
    env = ReferenceDeployerEnv(manifest=manifest, scenario=scenario, seed=seed)
    env.reset(seed=seed)
    actions = _random_actions(env.core.low, env.core.high, (steps,), seed).numpy()
    env.step(actions[0])  # compiles tslearn's numba kernels outside the timing
    core = env.core
    simulator, clusterer = Timed(core.simulator, "run_slot"), Timed(core.clusterer, "labels")
    core.simulator, core.clusterer = simulator, clusterer
    env.reset(seed=seed)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[k])
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - start
    return {"mode": "exact", **_row("reference (numpy + tslearn)", steps, wall, simulator, clusterer)}


def _row(name: str, env_steps: int, wall: float, simulator: Timed, clusterer: Timed) -> dict:
    sim, cls = simulator.seconds, clusterer.seconds
    return {
        "env": name,
        "env_steps": env_steps,
        "wall_s": wall,
        "steps_per_s": env_steps / wall,
        "simulation_frac": sim / wall,
        "clustering_frac": cls / wall,
        "other_frac": max(0.0, 1.0 - (sim + cls) / wall),
    }


def measure(args) -> dict:
    reference = bench_reference_env(args.steps, args.scenario, args.manifest, args.seed)
    rows = [reference]
    for n in args.num_envs:
        for mode in args.modes:
            row = bench_deployer_env(n, args.steps, args.scenario, args.manifest, mode, args.seed)
            row["x_reference"] = row["steps_per_s"] / reference["steps_per_s"]
            rows.append(row)
    return {
        "benchmark": "env",
        "scenario": args.scenario,
        "manifest": load_manifest(args.manifest).name,
        "steps": args.steps,
        "torch_threads": torch.get_num_threads(),
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch": torch.__version__,
    }


def report(result: dict) -> None:
    print(
        f"env benchmark: {result['manifest']}, scenario {result['scenario']}, {result['steps']} steps "
        f"per run (one episode), random actions, torch threads {result['torch_threads']}"
    )
    print(
        f"{'environment':<32} {'steps/s':>9} {'x ref':>7} {'sim':>6} {'cluster':>8} {'other':>6} "
        f"{'first step s':>13}"
    )
    for row in result["rows"]:
        ratio = f"{row['x_reference']:.1f}" if "x_reference" in row else "1.0"
        first = f"{row['first_step_s']:.1f}" if "first_step_s" in row else "-"
        print(
            f"{row['env']:<32} {row['steps_per_s']:>9.2f} {ratio:>7} {row['simulation_frac']:>6.0%} "
            f"{row['clustering_frac']:>8.0%} {row['other_frac']:>6.0%} {first:>13}"
        )
