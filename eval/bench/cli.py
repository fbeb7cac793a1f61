"""The benchmarks' command, each measured against its peer in the same run.

    python -m eval.bench sim [--json] [--threads 2] [--batches 1,16,256,4096] [--device cpu]
    python -m eval.bench env [--json] [--threads 2] [--num-envs 1,16,64,256] [--steps 10]
                             [--manifest deployer] [--modes exact,incremental]
    python -m eval.bench train [--json] [--budget-s 600] [--n-steps 20]
    python -m eval.bench update [--json] [--manifests deployer,deployer6] [--collectors 1,2]
                                [--updates 1] [--threads 1]
    python -m eval.bench design --ppo-run RUN [--json] [--design-args "..."] [--threads 1]

Each benchmark is a module of ``eval.bench`` with ``measure(args) -> dict`` and
``report(result)``: ``sim``, ``env``, ``train``, ``update``, ``design``; their docstrings say
what each measures.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

import torch

from agents.distributed import tcp_port
from eval.bench import design, env, sim, train, update
from vecsim.inputs.cli import (
    bounded_float,
    bounded_int,
    device,
    number_list,
    positive_float,
    positive_int,
    seed_int,
)
from vecsim.inputs.limits import MAX_THREADS
from vecsim.inputs.manifest import ManifestError
from vecsim.inputs.scenario import MODES, ScenarioError

BENCHMARKS = {"sim": sim, "env": env, "train": train, "update": update, "design": design}


def _names(text: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    if not names:
        raise argparse.ArgumentTypeError(f"must name at least one manifest, got {text!r}")
    return names


def _backends(text: str) -> list[str]:
    backends = [b for b in text.split(",") if b]
    if not backends or set(backends) - {"local", "distributed"}:
        raise argparse.ArgumentTypeError(f"must be among local,distributed, got {text!r}")
    return backends


def _modes(text: str) -> list[str]:
    modes = [m for m in text.split(",") if m]
    if not modes or set(modes) - set(MODES):
        raise argparse.ArgumentTypeError(f"must be among {','.join(MODES)}, got {text!r}")
    return modes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="benchmark", required=True)
    p = sub.add_parser("sim", help="simulator throughput against the numpy per-spacecraft loop")
    p.add_argument("--manifest", default="deployer", help="manifest file or shipped name (default deployer)")
    p.add_argument("--batches", type=number_list(int), default=[1, 16, 256, 4096], help="torch batch sizes")
    p.add_argument(
        "--numpy-batch", type=positive_int, default=16, help="spacecraft the numpy loop runs (default 16)"
    )
    p.add_argument(
        "--seconds", type=bounded_float(3600.0), default=5.0, help="simulated seconds per run (default 5)"
    )
    p.add_argument("--repeats", type=positive_int, default=3, help="runs per measurement; the best is kept")
    p.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=2,
        help=f"torch.set_num_threads, 1..{MAX_THREADS:,} (default 2)",
    )  # fmt: skip
    p.add_argument("--device", type=device, default="cpu", help="torch device (default cpu)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("update", help="wall time of a Table 1 update on each manifest")
    p.add_argument(
        "--manifests", type=_names, default=["deployer", "deployer6"],
        help="comma-separated manifests (default deployer,deployer6)",
    )  # fmt: skip
    p.add_argument(
        "--collectors", type=number_list(int), default=[1, 2],
        help="numbers of collector workers, comma-separated (agents.train --num-collectors; default 1,2)",
    )  # fmt: skip
    p.add_argument(
        "--backends", type=_backends, default=["local"],
        help="collector backends, comma-separated: local, distributed (agents.train --collector-backend; "
        "default local)",
    )  # fmt: skip
    p.add_argument(
        "--port", type=tcp_port, default=10003, help="the distributed backend's --master-port (default 10003)"
    )
    p.add_argument("--updates", type=bounded_int(100), default=1, help="updates per row (default 1)")
    p.add_argument(
        "--n-steps",
        type=bounded_int(2048),
        default=2048,
        help="steps per environment per update (default 2048)",
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the runs")
    p.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=1,
        help="torch threads of each process (agents.train --threads; default 1)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("design", help="agents.design's wall time against PPO's time to a run's best")
    p.add_argument(
        "--ppo-run", required=True, help="finished training run: its manifest, scenario, best update"
    )
    p.add_argument(
        "--design-args", default="", help="flags of agents.design, quoted as one (default: its defaults)"
    )
    p.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=1,
        help="torch threads of the design and of the update (agents.train --threads; default 1)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("train", help="time to an F1 = 1 sequence: ours against SB3 on the reference env")
    p.add_argument(
        "--budget-s", type=positive_float, default=600.0, help="training seconds per stack (default 600)"
    )
    p.add_argument(
        "--n-steps", type=positive_int, default=20, help="steps per environment per update (default 20)"
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of both runs")
    p.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=2,
        help=f"torch.set_num_threads, 1..{MAX_THREADS:,} (default 2)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("env", help="environment steps per second against the reference environment")
    p.add_argument(
        "--num-envs", type=number_list(int), default=[1, 16, 64, 256], help="DeployerEnv batch sizes"
    )
    p.add_argument(
        "--steps", type=bounded_int(1000), default=10, help="steps per run (default 10, one episode)"
    )
    p.add_argument("--scenario", default="speed", help="scenario name or file (default speed)")
    p.add_argument("--manifest", default="deployer", help="manifest file or shipped name (default deployer)")
    p.add_argument(
        "--modes",
        type=_modes,
        default=list(MODES),
        help="clusterer modes, comma-separated (default exact,incremental)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the actions and the environments")
    p.add_argument(
        "--threads", type=bounded_int(MAX_THREADS), default=2,
        help=f"torch.set_num_threads, 1..{MAX_THREADS:,} (default 2)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would mix into stdout
    torch.set_num_threads(args.threads)
    benchmark = BENCHMARKS[args.benchmark]
    try:
        result = benchmark.measure(args)
    except (ManifestError, ScenarioError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        benchmark.report(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
