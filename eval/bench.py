"""Benchmarks, each measured against its peer in the same run.

    python -m eval.bench sim [--json] [--threads 2] [--batches 1,16,256,4096] [--device cpu]
    python -m eval.bench env [--json] [--threads 2] [--num-envs 1,16,64,256] [--steps 10]

``sim``: simulated spacecraft-seconds per wall-second of the torch simulator at several batch sizes,
and of the plain per-spacecraft numpy RK4 loop of the same model (``eval.numpy_sim``), on the
reference deployer with every actuator active (thrusters, wheels and magnetorquers), float64,
at the manifest's step (0.1 s), gyro sampled every step.

``env``: environment steps per second of ``DeployerEnv`` (TorchRL, batched) at several numbers of
environments and of the paper-style reference environment (``eval.reference_env``: numpy one
spacecraft at a time, tslearn k-means every step), on the default scenario, uniform random
actions from a fixed seed, ``--steps`` steps each (10 = one full episode, so every series length
of an episode is clustered), finished environments reset as a collector would. The time is split
into simulation, clustering and the rest.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np
import torch

from eval.numpy_sim import NumpySpacecraft
from eval.reference_env import ReferenceDeployerEnv
from vecsim.dynamics import Plant, initial_state
from vecsim.manifest import load_manifest
from vecsim.noise import draw_realisation
from vecsim.rollout import run_slot

# one slot with every actuator in use: two thrusters at partial duty, all wheels, all rods
BENCH_ACTION = [0.0, 0.6, 0.0, 0.0, 0.0, 0.3, 1.0, -0.5, 0.25, 0.8, 1.0, -1.0, 0.5]


def _best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_torch_sim(manifest, batch: int, steps: int, device: str, repeats: int) -> float:
    """Spacecraft-seconds per wall-second of ``vecsim`` for ``batch`` spacecraft."""
    g = torch.Generator().manual_seed(0)
    realisation = draw_realisation(manifest, (batch,), g, device=device)
    configs = manifest.configurations
    inertia = torch.stack(
        [torch.as_tensor(configs[b % len(configs)].massprops.inertia) for b in range(batch)]
    )
    plant = Plant.build(manifest, inertia.to(device), realisation)
    action = torch.tensor(BENCH_ACTION, dtype=torch.float64, device=device)
    state = initial_state(plant, realisation.omega0)

    def run():
        run_slot(plant, state, action, steps, 1)
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    run()  # warm-up
    wall = _best_of(repeats, run)
    return batch * steps * plant.dt / wall


def bench_numpy_sim(manifest, batch: int, steps: int, repeats: int) -> float:
    """Spacecraft-seconds per wall-second of the numpy loop, one spacecraft after another."""
    rng = np.random.default_rng(0)
    configs = manifest.configurations
    crafts = [
        NumpySpacecraft(
            manifest,
            configs[b % len(configs)].massprops.inertia,
            1 + 0.02 * rng.standard_normal(manifest.n_thrusters),
            1 + 0.02 * rng.standard_normal(manifest.n_wheels),
            1 + 0.05 * rng.standard_normal(3),
            1e-3 * rng.standard_normal(3),
        )
        for b in range(batch)
    ]
    action = np.array(BENCH_ACTION)

    def run():
        for craft in crafts:
            craft.reset(np.zeros(3))
            craft.run_slot(action, steps)

    wall = _best_of(repeats, run)
    return batch * steps * manifest.simulation.dt / wall


def sim(args) -> dict:
    manifest = load_manifest(args.manifest)
    steps = round(args.seconds / manifest.simulation.dt)
    numpy_rate = bench_numpy_sim(manifest, args.numpy_batch, steps, args.repeats)
    rows = []
    for batch in args.batches:
        rate = bench_torch_sim(manifest, batch, steps, args.device, args.repeats)
        rows.append({"batch": batch, "torch_sc_s_per_s": rate, "speedup_vs_numpy": rate / numpy_rate})
    return {
        "benchmark": "sim",
        "manifest": manifest.name,
        "simulated_seconds_per_run": steps * manifest.simulation.dt,
        "dt": manifest.simulation.dt,
        "dtype": "float64",
        "device": args.device,
        "torch_threads": torch.get_num_threads(),
        "numpy_sc_s_per_s": numpy_rate,
        "numpy_batch": args.numpy_batch,
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch": torch.__version__,
    }


def print_sim(result: dict) -> None:
    print(
        f"sim benchmark: {result['manifest']}, dt {result['dt']} s, {result['dtype']}, device "
        f"{result['device']}, torch threads {result['torch_threads']}, "
        f"{result['simulated_seconds_per_run']:.0f} s simulated per run, best of repeats"
    )
    print(
        f"numpy per-spacecraft loop: {result['numpy_sc_s_per_s']:,.0f} spacecraft-s/s "
        f"(measured over {result['numpy_batch']} spacecraft; a loop, so independent of batch)"
    )
    print(f"{'batch':>6} {'torch sc-s/s':>14} {'x numpy':>9}")
    for row in result["rows"]:
        print(f"{row['batch']:>6} {row['torch_sc_s_per_s']:>14,.0f} {row['speedup_vs_numpy']:>9.1f}")


class _Split:
    """Wall time spent in a core's simulation and clustering, by wrapping the two methods."""

    def __init__(self, core):
        self.sim = self.cls = 0.0
        simulate, classify = core._simulate_slot, core._classify

        def timed_simulate(action):
            start = time.perf_counter()
            out = simulate(action)
            self.sim += time.perf_counter() - start
            return out

        def timed_classify():
            start = time.perf_counter()
            out = classify()
            self.cls += time.perf_counter() - start
            return out

        core._simulate_slot, core._classify = timed_simulate, timed_classify


def _random_actions(low: torch.Tensor, high: torch.Tensor, shape: tuple, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return low + (high - low) * torch.rand(*shape, low.numel(), generator=g, dtype=torch.float64)


def bench_deployer_env(num_envs: int, steps: int, scenario: str, seed: int) -> dict:
    """Environment steps per second of ``DeployerEnv`` with ``num_envs`` environments."""

    from vecsim.env import DeployerEnv

    env = DeployerEnv(num_envs=num_envs, scenario=scenario, seed=seed)
    split = _Split(env.core)
    actions = _random_actions(env.core.low, env.core.high, (steps, num_envs), seed).float()
    td = env.reset()
    start = time.perf_counter()
    for k in range(steps):
        td["action"] = actions[k]
        out, td = env.step_and_maybe_reset(td)
    wall = time.perf_counter() - start
    return _row(f"DeployerEnv x{num_envs}", num_envs * steps, wall, split)


def bench_reference_env(steps: int, scenario: str, seed: int) -> dict:
    """Steps per second of the numpy + tslearn reference environment (one environment)."""
    env = ReferenceDeployerEnv(scenario=scenario, seed=seed)
    env.reset(seed=seed)
    actions = _random_actions(env.core.low, env.core.high, (steps,), seed).numpy()
    env.step(actions[0])  # compiles tslearn's numba kernels outside the timing
    env.reset(seed=seed)
    split = _Split(env.core)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[k])
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - start
    return _row("reference (numpy + tslearn)", steps, wall, split)


def _row(name: str, env_steps: int, wall: float, split: _Split) -> dict:
    return {
        "env": name,
        "env_steps": env_steps,
        "wall_s": wall,
        "steps_per_s": env_steps / wall,
        "simulation_frac": split.sim / wall,
        "clustering_frac": split.cls / wall,
        "other_frac": max(0.0, 1.0 - (split.sim + split.cls) / wall),
    }


def env(args) -> dict:
    reference = bench_reference_env(args.steps, args.scenario, args.seed)
    rows = [reference]
    for n in args.num_envs:
        row = bench_deployer_env(n, args.steps, args.scenario, args.seed)
        row["x_reference"] = row["steps_per_s"] / reference["steps_per_s"]
        rows.append(row)
    return {
        "benchmark": "env",
        "scenario": args.scenario,
        "steps": args.steps,
        "torch_threads": torch.get_num_threads(),
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch": torch.__version__,
    }


def print_env(result: dict) -> None:
    print(
        f"env benchmark: scenario {result['scenario']}, {result['steps']} steps per run (one episode), "
        f"random actions, torch threads {result['torch_threads']}"
    )
    print(f"{'environment':<28} {'steps/s':>9} {'x ref':>7} {'sim':>6} {'cluster':>8} {'other':>6}")
    for row in result["rows"]:
        ratio = f"{row['x_reference']:.1f}" if "x_reference" in row else "1.0"
        print(
            f"{row['env']:<28} {row['steps_per_s']:>9.2f} {ratio:>7} {row['simulation_frac']:>6.0%} "
            f"{row['clustering_frac']:>8.0%} {row['other_frac']:>6.0%}"
        )


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"batch sizes must be >= 1, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="benchmark", required=True)
    p = sub.add_parser("sim", help="simulator throughput against the numpy per-spacecraft loop")
    p.add_argument("--manifest", default="deployer", help="manifest file or shipped name (default deployer)")
    p.add_argument("--batches", type=_int_list, default=[1, 16, 256, 4096], help="torch batch sizes")
    p.add_argument("--numpy-batch", type=int, default=16, help="spacecraft the numpy loop runs (default 16)")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run (default 5)")
    p.add_argument("--repeats", type=int, default=3, help="runs per measurement; the best is kept")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("env", help="environment steps per second against the reference environment")
    p.add_argument("--num-envs", type=_int_list, default=[1, 16, 64, 256], help="DeployerEnv batch sizes")
    p.add_argument("--steps", type=int, default=10, help="steps per run (default 10, one episode)")
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--seed", type=int, default=0, help="seed of the actions and the environments")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    if getattr(args, "device", "cpu").startswith("cuda") and not torch.cuda.is_available():
        print(f"error: --device {args.device}: CUDA is not available", file=sys.stderr)
        return 2
    run, show = {"sim": (sim, print_sim), "env": (env, print_env)}[args.benchmark]
    result = run(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        show(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
