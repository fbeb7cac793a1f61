"""``sim``: simulated spacecraft-seconds per wall-second of the torch simulator at several batch sizes
(the eager step and, on the CPU, the fused one),
and of the plain per-spacecraft numpy RK4 loop of the same model (``eval.bench.numpy_sim``), on the
reference deployer with every actuator active (thrusters, wheels and magnetorquers), float64,
at the manifest's step (0.1 s), gyro sampled every step.
"""

from __future__ import annotations

import platform
import time

import numpy as np
import torch

from eval.bench.numpy_sim import NumpySpacecraft
from vecsim.inputs.action import ActionLayout, thruster_about
from vecsim.inputs.limits import MAX_SPACECRAFT
from vecsim.inputs.manifest import load_manifest
from vecsim.physics.dynamics import Plant, initial_state
from vecsim.physics.noise import draw_realisation
from vecsim.physics.rollout import run_slot


def bench_action(manifest) -> np.ndarray:
    """One slot with every actuator in use (A,): the +pitch thruster at 60% duty and the -yaw one
    at 30% (through PWM and the valve model), the wheels at 1, -0.5, 0.25, 0.8 (repeated) of the
    supply voltage, the rods at 1, -1, 0.5 of the maximum dipole."""
    layout = ActionLayout.of(manifest)
    action = np.zeros(layout.size)
    action[thruster_about(manifest, "+y")], action[thruster_about(manifest, "-z")] = 0.6, 0.3
    action[layout.wheels] = np.resize([1.0, -0.5, 0.25, 0.8], layout.n_wheels)
    action[layout.magnetorquers] = [1.0, -1.0, 0.5]
    return action


def _best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_torch_sim(
    manifest, batch: int, steps: int, device: str, repeats: int, fused: bool = False
) -> float:
    """Spacecraft-seconds per wall-second of ``vecsim`` for ``batch`` spacecraft (the eager or the
    fused step; the warm-up run compiles the fused one)."""
    g = torch.Generator().manual_seed(0)
    realisation = draw_realisation(manifest, (batch,), g, device=device)
    configs = manifest.configurations
    inertia = torch.stack(
        [torch.as_tensor(configs[b % len(configs)].massprops.inertia) for b in range(batch)]
    )
    plant = Plant.build(manifest, inertia.to(device), realisation)
    action = torch.tensor(bench_action(manifest), dtype=torch.float64, device=device)
    state = initial_state(plant, realisation.omega0)

    def run():
        run_slot(plant, state, action, steps, 1, fused=fused)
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
    action = bench_action(manifest)

    def run():
        for craft in crafts:
            craft.reset(np.zeros(3))
            craft.run_slot(action, steps)

    wall = _best_of(repeats, run)
    return batch * steps * manifest.simulation.dt / wall


def measure(args) -> dict:
    manifest = load_manifest(args.manifest)
    steps = round(args.seconds / manifest.simulation.dt)
    if steps < 1:
        raise ValueError(
            f"--seconds {args.seconds:g} is less than one simulation step of {manifest.simulation.dt} s"
        )
    if max(args.batches) > MAX_SPACECRAFT or args.numpy_batch > MAX_SPACECRAFT:
        raise ValueError(f"--batches and --numpy-batch must be at most {MAX_SPACECRAFT:,} spacecraft")
    numpy_rate = bench_numpy_sim(manifest, args.numpy_batch, steps, args.repeats)
    rows = []
    for batch in args.batches:
        rate = bench_torch_sim(manifest, batch, steps, args.device, args.repeats)
        row = {"batch": batch, "torch_sc_s_per_s": rate, "speedup_vs_numpy": rate / numpy_rate}
        if args.device == "cpu":  # the fused step is the CPU's (vecsim.episodes.core)
            fused = bench_torch_sim(manifest, batch, steps, args.device, args.repeats, fused=True)
            row.update(fused_sc_s_per_s=fused, fused_speedup_vs_numpy=fused / numpy_rate)
        rows.append(row)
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


def report(result: dict) -> None:
    print(
        f"sim benchmark: {result['manifest']}, dt {result['dt']} s, {result['dtype']}, device "
        f"{result['device']}, torch threads {result['torch_threads']}, "
        f"{result['simulated_seconds_per_run']:.0f} s simulated per run, best of repeats"
    )
    print(
        f"numpy per-spacecraft loop: {result['numpy_sc_s_per_s']:,.0f} spacecraft-s/s "
        f"(measured over {result['numpy_batch']} spacecraft; a loop, so independent of batch)"
    )
    print(f"{'batch':>6} {'torch sc-s/s':>14} {'x numpy':>9} {'fused sc-s/s':>14} {'x numpy':>9}")
    for row in result["rows"]:
        fused = (
            f"{row['fused_sc_s_per_s']:>14,.0f} {row['fused_speedup_vs_numpy']:>9.1f}"
            if "fused_sc_s_per_s" in row
            else f"{'-':>14} {'-':>9}"
        )
        print(f"{row['batch']:>6} {row['torch_sc_s_per_s']:>14,.0f} {row['speedup_vs_numpy']:>9.1f} {fused}")
