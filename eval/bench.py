"""Benchmarks, each measured against its peer in the same run.

    python -m eval.bench sim [--json] [--threads 2] [--batches 1,16,256,4096] [--device cpu]

``sim``: simulated spacecraft-seconds per wall-second of the torch simulator at several batch sizes,
and of the plain per-spacecraft numpy RK4 loop of the same model (``eval.numpy_sim``), on the
reference deployer with every actuator active (thrusters, wheels and magnetorquers), float64,
at the manifest's step (0.1 s), gyro sampled every step.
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
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(f"error: --device {args.device}: CUDA is not available", file=sys.stderr)
        return 2
    result = sim(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_sim(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
