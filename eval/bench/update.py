"""``update``: the wall time of Table 1 updates (2048 steps x 16 environments = 32,768 frames,
collection and PPO update together) of ``python -m agents.train`` on each manifest, with the
environments in this process and split over collector worker processes (``--collectors``), each
process on ``--threads`` torch threads. The first update is timed from the start of the run, so
it includes building the environments, starting the workers and compiling the fused step. The
trainer's evaluation after the update is that of 8 environments without the policy's draws
(``eval_envs=8, eval_draws=0``, as docs/BENCHMARKS.md measured it); the default (7 sequences on 32
environments) adds at most 6 s an update on ``deployer`` (0.82 s a 10-slot sequence).
"""

from __future__ import annotations

import logging
import time

from vecsim.inputs.manifest import load_manifest


def measure(args) -> dict:
    """Wall time of Table 1 updates (n_steps 2048 per environment, 16 environments: 32,768 frames
    each) of our trainer on each manifest, collector backend and number of collector workers, and
    what the distributed backend sends per update (``transfer_bytes``)."""
    import tempfile
    from pathlib import Path

    from agents.config import make_run_config
    from agents.distributed import Distributed
    from agents.trainer import train

    logging.getLogger("torchrl").setLevel(logging.ERROR)  # reset by torchrl's imports; warnings break --json
    rows = []
    for manifest in args.manifests:
        for backend in args.backends:
            for collectors in args.collectors:
                config = make_run_config(
                    scenario=args.scenario, manifest=manifest, num_envs=16, seed=args.seed,
                    n_steps=args.n_steps, total_frames=16 * args.n_steps * args.updates,
                    num_collectors=collectors, threads=args.threads, eval_envs=8, eval_draws=0,
                )  # fmt: skip
                marks = [time.perf_counter()]

                def on_update(update, frames, net, marks=marks):
                    marks.append(time.perf_counter())
                    return False

                how = Distributed(port=args.port) if backend == "distributed" else None
                with tempfile.TemporaryDirectory() as out:
                    summary = train(config, Path(out), progress=False, on_update=on_update, distributed=how)
                walls = [b - a for a, b in zip(marks, marks[1:])]
                rows.append({"manifest": load_manifest(manifest).name, "backend": backend,
                             "collectors": collectors, "frames_per_update": config.frames_per_update,
                             "update_s": walls, "mean_update_s": sum(walls) / len(walls),
                             "frames_per_s": config.frames_per_update * len(walls) / sum(walls),
                             "final_f1": summary["f1"], "slots": summary["slots"],
                             **(transfer_bytes(config) if backend == "distributed" else {})})  # fmt: skip
    return {"benchmark": "update", "scenario": args.scenario, "torch_threads": args.threads, "rows": rows}


def transfer_bytes(config) -> dict:
    """What the distributed backend sends per update for ``config``: every worker's rollout (the
    tensors of its TensorDict, E / N environments x n_steps) to the trainer, and the policy's
    weights to every worker, in bytes, summed over the workers; measured on a one-step rollout of
    one worker's environments."""
    from tensordict import TensorDict
    from torchrl.collectors import Collector

    from agents.ppo import make_actor
    from vecsim.envs.torchrl import DeployerEnv

    per = config.num_envs // config.num_collectors
    env = DeployerEnv(per, config.manifest, config.scenario, seed=config.seed)
    actor = make_actor(1, env.action_spec.shape[-1], config.ppo)
    collector = Collector(
        env, actor, frames_per_batch=per, total_frames=per, auto_register_policy_transforms=False
    )
    step = next(iter(collector))  # its ("collector", "traj_ids") travel too
    collector.shutdown()
    workers = config.num_collectors
    return {"rollout_bytes": tensor_bytes(step) * config.ppo.n_steps * workers,
            "weights_bytes": tensor_bytes(TensorDict.from_module(actor)) * workers}  # fmt: skip


def tensor_bytes(td) -> int:
    """Bytes of every tensor in the TensorDict ``td``."""
    return sum(v.numel() * v.element_size() for v in td.values(True, True))


def report(result: dict) -> None:
    print(
        f"update benchmark: Table 1 updates of {result['rows'][0]['frames_per_update']:,} frames "
        f"(16 environments), scenario {result['scenario']}, torch threads {result['torch_threads']} "
        "per process; the first update counts from the start of the run"
    )
    heads = f"{'workers':>7} {'updates':>8} {'first s':>8} {'s per update':>13} {'frames/s':>9}"
    print(f"{'manifest':<12} {'backend':<12} {heads} {'sent MB/update':>15}")
    for row in result["rows"]:
        sent = (row["rollout_bytes"] + row["weights_bytes"]) / 1e6 if "rollout_bytes" in row else 0.0
        print(
            f"{row['manifest']:<12} {row['backend']:<12} {row['collectors']:>7} {len(row['update_s']):>8} "
            f"{row['update_s'][0]:>8.0f} {row['mean_update_s']:>13.0f} {row['frames_per_s']:>9.1f} "
            f"{sent:>15.2f}"
        )
