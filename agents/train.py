"""Train PPO on the batched deployer environment: ``python -m agents.train --num-envs 16``.

Reads the scenario (reward weights, classifier, the paper's Table 1 under ``[ppo]``), lets any
Table 1 value be overridden on the command line under Stable-Baselines3's name, trains with
TorchRL's ``Collector`` and the PPO of ``agents/ppo.py``, and writes to ``--out``:

    config.json         the resolved configuration of the run
    metrics.csv         one row per update: frames, episodes, mean episode reward, F1, costs, losses
    tb/                 the same as TensorBoard scalars
    checkpoint.pt       saved atomically every --checkpoint-every updates (write, then rename)
    best_sequence.json  the deterministic policy's actuation sequence (vecsim.simulate --sequence)
    classifier.pt       barycenters and open-set threshold of that sequence (agents/classifier.py)
    reward.png          mean episode reward against frames (paper Figs. 11, 13, 15)
    actuators.png       actuator utilisation per slot of the sequence (paper Figs. 12, 14, 16)

Rollouts: every update collects ``n_steps`` steps from each of ``num_envs`` environments (SB3's
per-environment convention), and every rollout starts from freshly reset environments (TorchRL's
``reset_at_each_iter``; episodes are at most ``max_slots`` = 10 steps, so at Table 1's 2048 steps
this changes nothing but makes every update boundary a clean restart point). ``--resume`` restores
the networks, the optimiser, torch's and every environment's random streams, so a resumed run
continues with the same numbers as one never interrupted. Only ``--total-frames`` may differ on
resuming: a larger one extends a finished run.

``--num-collectors N > 1`` splits the environments over N worker processes (TorchRL's
multi-process ``Collector``, synchronous, rollouts concatenated along the environment axis).
Worker k holds environments k E / N to (k + 1) E / N - 1, which draw the same noise as in one
process; its policy samples come from its own torch stream, seeded from (seed, k). Those streams
live in the workers, so a checkpoint cannot hold them. A resumed run re-seeds the workers from
(seed, update): the same seed and resume points give the same numbers, but these differ from an
uninterrupted run's.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme
from tqdm import tqdm

from agents.classifier import fit_classifier
from agents.ppo import (
    PPOConfig,
    make_actor,
    make_advantage,
    make_buffer,
    make_critic,
    make_loss,
    make_optimizer,
    ppo_update,
)
from vecsim.core import DeployerCore
from vecsim.env import DeployerEnv
from vecsim.manifest import ManifestError, load_manifest
from vecsim.scenario import ScenarioError, load_scenario
from vecsim.sequence import Sequence, sequence_to_json

CHECKPOINT_FORMAT = 1
METRICS = [
    "update", "frames", "episodes", "mean_episode_reward", "mean_final_f1", "success_rate",
    "mean_episode_slots", "mean_thruster_cost", "mean_wheel_cost", "loss_objective", "loss_critic",
    "loss_entropy", "clip_fraction",
]  # fmt: skip
COUNTS = ("update", "frames", "episodes")  # the integer columns of metrics.csv
PPO_FLAGS = {
    f.name: f.type
    for f in dataclasses.fields(PPOConfig)
    if f.name not in ("hidden", "log_std_init", "adam_eps")
}


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: truncated, corrupted, or from another run's settings."""


# ---------------------------------------------------------------------------------------- config
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.train",
        description="Train PPO (TorchRL) to choose the actuation sequence that identifies the "
        "deployer's configuration best for its cost (paper Eq. 11, Table 1).",
    )
    parser.add_argument("--num-envs", type=int, default=16, help="batched environments (default 16)")
    parser.add_argument("--scenario", default="speed", help="speed, fuel, fuel-long, or a scenario TOML file")
    parser.add_argument("--manifest", default="deployer", help="deployer, deployer6, or a manifest TOML file")
    parser.add_argument(
        "--total-frames",
        type=int,
        default=None,
        help="environment steps in all (default: the scenario's ppo.total_frames)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the networks, the environments and the sampling"
    )
    parser.add_argument("--device", default="cpu", help="torch device of the simulation and the networks")
    parser.add_argument(
        "--out", type=Path, default=Path("runs/train"), help="output folder (default runs/train)"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue from OUT/checkpoint.pt, with the same flags; a larger --total-frames extends "
        "a finished run",
    )
    parser.add_argument(
        "--checkpoint-every", type=int, default=1, help="updates between checkpoints (default 1)"
    )
    parser.add_argument(
        "--num-collectors", type=int, default=1,
        help="collector processes (TorchRL's multi-process Collector, synchronous); 1 collects in "
        "this process, N splits --num-envs over N workers. Beyond one machine, TorchRL's distributed "
        "collectors are the path (docs/TRAINING.md)",
    )  # fmt: skip
    parser.add_argument(
        "--eval-envs", type=int, default=8, help="environments that score the final sequence (default 8)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    table = parser.add_argument_group("PPO (paper Table 1, SB3 names; default: the scenario's [ppo])")
    helps = {
        "n_steps": "steps per environment per rollout, as SB3 counts them",
        "batch_size": "minibatch size",
        "learning_rate": "Adam learning rate",
        "gamma": "discount factor",
        "gae_lambda": "GAE lambda",
        "clip_range": "PPO clip range",
        "ent_coef": "entropy coefficient",
        "vf_coef": "value-loss coefficient",
        "max_grad_norm": "gradient-norm clip",
        "n_epochs": "passes over each rollout",
    }
    for name, kind in PPO_FLAGS.items():
        kinds = {"int": int, "float": float}
        table.add_argument("--" + name.replace("_", "-"), type=kinds[kind], default=None, help=helps[name])
    return parser


def resolve_config(args) -> dict:
    """The run's settings as plain data: the scenario's [ppo] overridden by the flags."""
    scenario = load_scenario(args.scenario)
    manifest = load_manifest(args.manifest)
    ppo = {name: getattr(scenario.ppo, name) for name in PPO_FLAGS}
    for name in PPO_FLAGS:
        value = getattr(args, name)
        if value is not None:
            ppo[name] = value
    total = args.total_frames if args.total_frames is not None else scenario.ppo.total_frames
    positive = {
        "num-envs": args.num_envs,
        "total-frames": total,
        "n-steps": ppo["n_steps"],
        "batch-size": ppo["batch_size"],
        "n-epochs": ppo["n_epochs"],
        "checkpoint-every": args.checkpoint_every,
        "num-collectors": args.num_collectors,
    }
    for key, value in positive.items():
        if value < 1:
            raise ValueError(f"--{key} must be >= 1, got {value}")
    if args.num_envs % args.num_collectors:
        raise ValueError(
            f"--num-envs {args.num_envs} must split evenly over --num-collectors {args.num_collectors}"
        )
    return {
        "scenario": scenario.source,
        "manifest": manifest.source,
        "num_envs": args.num_envs,
        "total_frames": total,
        "seed": args.seed,
        "device": args.device,
        "num_collectors": args.num_collectors,
        "checkpoint_every": args.checkpoint_every,
        "eval_envs": args.eval_envs,
        "ppo": ppo,
        "n_steps_convention": "per environment (SB3)",
        "labelling": scenario.episode.labelling,
    }


# ---------------------------------------------------------------------------------------- state
def _kmeans_state(rs: np.random.RandomState) -> list:
    name, keys, pos, has_gauss, cached = rs.get_state()
    return [name, torch.as_tensor(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)]


def _set_kmeans_state(rs: np.random.RandomState, state: list) -> None:
    name, keys, pos, has_gauss, cached = state
    rs.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))


def save_checkpoint(
    path: Path, update: int, frames: int, modules: dict, core: DeployerCore | None, config: dict
) -> None:
    """Write the checkpoint to a temporary file, then rename it over the old one (atomic).
    ``core``: the in-process environments, whose random streams are saved; None when they live in
    collector workers."""
    state = {
        "format": CHECKPOINT_FORMAT,
        "update": update,
        "frames": frames,
        "config": json.dumps(config, sort_keys=True),
        "actor": modules["actor"].state_dict(),
        "critic": modules["critic"].state_dict(),
        "optimizer": modules["optimizer"].state_dict(),
        "torch_rng": torch.get_rng_state(),
        "env_rng": [g.get_state() for g in core._generators] if core is not None else [],
        "kmeans_rng": [_kmeans_state(rs) for rs in core._kmeans_streams] if core is not None else [],
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: Path, config: dict) -> dict:
    """Read a checkpoint; refuse (CheckpointError) a missing, truncated, corrupted or foreign one."""
    if not path.exists():
        raise CheckpointError(f"{path}: no checkpoint to resume from")
    try:
        state = torch.load(path, weights_only=True)
    except Exception as err:  # torch raises several types for a damaged file; none is recoverable
        raise CheckpointError(
            f"{path}: unreadable or truncated checkpoint ({type(err).__name__}: {err})"
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: not a checkpoint of this trainer "
            f"(format {state.get('format') if isinstance(state, dict) else None})"
        )
    saved = json.loads(state["config"])
    # total_frames only says when to stop (the learning rate is constant), so a run may be extended
    changed = sorted(
        k for k in set(saved) | set(config) if k != "total_frames" and saved.get(k) != config.get(k)
    )
    if changed:
        raise CheckpointError(
            f"{path}: saved with other settings ({', '.join(changed)}); resume with the same flags"
        )
    if config["total_frames"] < state["frames"]:
        raise CheckpointError(
            f"{path}: --total-frames {config['total_frames']} is below the {state['frames']} frames "
            "this checkpoint has trained; give at least that many"
        )
    return state


# ---------------------------------------------------------------------------------------- metrics
def episode_stats(batch) -> dict:
    """Completed episodes of a rollout (num_envs, n_steps): return, final F1, success, length."""
    reward = batch["next", "reward"][..., 0]
    done = batch["next", "done"][..., 0]
    f1, thr, whl = (batch["next", k][..., 0] for k in ("f1", "thruster_cost", "wheel_cost"))
    success = batch["next", "f1"][..., 0] >= 1.0 - 1e-6
    returns, finals, lengths, wins = [], [], [], []
    for e in range(reward.shape[0]):
        start = 0
        for t in torch.nonzero(done[e]).reshape(-1).tolist():
            returns.append(float(reward[e, start : t + 1].sum()))
            finals.append(float(f1[e, t]))
            wins.append(float(success[e, t]))
            lengths.append(t + 1 - start)
            start = t + 1
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
    return {
        "episodes": len(returns),
        "mean_episode_reward": mean(returns),
        "mean_final_f1": mean(finals),
        "success_rate": mean(wins),
        "mean_episode_slots": mean(lengths),
        "mean_thruster_cost": float(thr.mean()),
        "mean_wheel_cost": float(whl.mean()),
    }


def read_metrics(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    # counts stay integers, so a resumed run rewrites its earlier rows as they were written
    return [{k: int(float(v)) if k in COUNTS else float(v) for k, v in row.items()} for row in rows]


def write_metrics(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=METRICS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in METRICS})
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------- results
def deterministic_sequence(actor_net, core: DeployerCore) -> tuple[Sequence, dict]:
    """The deterministic policy's sequence and its score on ``core``'s fresh environments.

    The observation is the slot index, so the policy's mean actions for slots 0..max_slots-1 are a
    fixed open-loop sequence. It is fired at every evaluation environment, and the response is
    clustered after each slot. The sequence ends at the first slot where every environment
    identifies its configurations (mean F1 = 1), or else at the slot with the best mean F1.
    Returns the sequence and, at that slot, the mean F1, thruster on-time (s at full output) and
    wheel electrical energy (J) per spacecraft.
    """
    low, high = core.low.cpu(), core.high.cpu()
    with torch.no_grad():
        slots = torch.arange(core.max_slots, dtype=torch.float32)[:, None]
        loc = actor_net(slots)[0].double()
    actions = torch.maximum(torch.minimum(loc, high), low)
    core.reset()
    f1, on_time, energy = [], [0.0], [0.0]
    for action in actions:
        _, thr, whl = core.advance(action.expand(core.num_envs, -1))
        f1.append(float(np.mean(core._classify())))
        on_time.append(on_time[-1] + float(thr.sum(-1).mean()))
        energy.append(energy[-1] + float(whl.abs().sum(-1).mean()))
        if f1[-1] >= 1.0 - 1e-12:
            break
    best = len(f1) if f1[-1] >= 1.0 - 1e-12 else int(np.argmax(f1)) + 1
    durations = np.full(best, core.manifest.simulation.slot_duration)
    sequence = Sequence(actions=actions[:best].numpy(), durations=durations)
    return sequence, {"f1": f1[best - 1], "thruster_on_time_s": on_time[best], "wheel_energy_j": energy[best]}


def plot_results(out: Path, rows: list[dict], sequence: Sequence, n_thr: int, n_whl: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 7))  # 1000 x 700 pixels, as every figure of eval.plots
    frames = [r["frames"] for r in rows]
    ax.plot(frames, [r["mean_episode_reward"] for r in rows], marker="o", ms=3)
    ax.set_xlabel("frames (environment steps)")
    ax.set_ylabel("mean episode reward")
    ax.set_title("Mean episode reward")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "reward.png", dpi=100)
    plt.close(fig)

    a = sequence.actions
    slots = np.arange(1, len(a) + 1)
    fig, ax = plt.subplots(figsize=(10, 7))
    width = 0.28
    ax.bar(slots - width, a[:, :n_thr].sum(1) / n_thr, width, label="thrusters (mean duty)")
    ax.bar(slots, np.abs(a[:, n_thr : n_thr + n_whl]).mean(1), width, label="wheels (mean |V| / Vs)")
    ax.bar(
        slots + width, np.abs(a[:, n_thr + n_whl :]).mean(1), width, label="magnetorquers (mean |m| / m_max)"
    )
    ax.set_xlabel("slot")
    ax.set_ylabel("utilisation")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(slots)
    ax.set_title("Actuator utilisation of the deterministic sequence")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "actuators.png", dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- training
def _worker_envs(
    manifest: str, scenario: str, num_envs: int, seed: int, first_env: int, device: str, sample_seed: int
) -> DeployerEnv:
    """One collector worker's environments; runs in the worker, where it also seeds the torch
    stream that the worker's policy samples from."""
    torch.manual_seed(sample_seed)
    return DeployerEnv(num_envs, manifest, scenario, seed=seed, device=device, first_env=first_env)


def make_collector(
    config: dict, env: DeployerEnv, actor, frames_per_batch: int, total_frames: int, update: int
):
    """TorchRL's collector: in this process over ``env`` for one collector, else synchronous worker
    processes, each over its share of the environments, seeded from (seed, update) (module
    docstring); their rollouts are concatenated along the environment axis, as one process gives."""
    n = config["num_collectors"]
    common = dict(frames_per_batch=frames_per_batch, total_frames=total_frames, reset_at_each_iter=True,
                  device=config["device"])  # fmt: skip
    if n == 1:
        return Collector(env, actor, auto_register_policy_transforms=False, **common)
    seed, per = config["seed"] + 1_000_003 * update, config["num_envs"] // n
    makers = [
        functools.partial(_worker_envs, config["manifest"], config["scenario"], per, seed, k * per,
                          config["device"], seed * 1009 + k)
        for k in range(n)
    ]  # fmt: skip
    threads = torch.get_num_threads()
    # atomic: workers copy the weights when told (after each update), never a half-updated network
    sync = {"policy": SharedMemWeightSyncScheme(atomic=True)}
    return Collector(makers, actor, num_collectors=n, sync=True, cat_results=0, num_threads=threads,
                     num_sub_threads=max(1, threads // n), weight_sync_schemes=sync, **common)  # fmt: skip


def train(
    config: dict,
    out: Path,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    on_update=None,
) -> dict:
    """Run (or resume) the training described by ``config``; ``stop_after`` ends the run after
    that many updates in all (to test resuming); ``on_update(update, frames, actor_net)`` is called
    after every update and ends training when it returns True (benchmarks). Returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    ppo = PPOConfig(**config["ppo"])
    manifest, scenario = load_manifest(config["manifest"]), load_scenario(config["scenario"])
    torch.manual_seed(config["seed"])
    local = config["num_collectors"] == 1  # else the environments live in collector workers
    env = DeployerEnv(  # with collector workers, only its specs are used here
        config["num_envs"] if local else 1, manifest, scenario, seed=config["seed"], device=config["device"]
    )
    obs_dim, act_dim = 1, env.action_spec.shape[-1]
    actor, critic = make_actor(obs_dim, act_dim, ppo), make_critic(obs_dim, ppo)
    loss, advantage = make_loss(actor, critic, ppo), make_advantage(critic, ppo)
    optimizer = make_optimizer(loss, ppo)
    frames_per_batch = ppo.n_steps * config["num_envs"]
    buffer = make_buffer(frames_per_batch, ppo)
    modules = {"actor": actor, "critic": critic, "optimizer": optimizer}
    (out / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True))
    update, frames, rows = 0, 0, []
    state = None
    if resume:
        state = load_checkpoint(out / "checkpoint.pt", config)
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        optimizer.load_state_dict(state["optimizer"])
        update, frames = state["update"], state["frames"]
        rows = [r for r in read_metrics(out / "metrics.csv") if r["update"] <= update]
    total_updates = -(-config["total_frames"] // frames_per_batch)
    remaining = total_updates - update
    if stop_after is not None:
        remaining = min(remaining, stop_after - update)
    if remaining > 0:
        collector = make_collector(config, env, actor, frames_per_batch, remaining * frames_per_batch, update)
        # restore the random streams after the collector's own first reset (module docstring)
        if state is not None:
            torch.set_rng_state(state["torch_rng"])
            if local:
                for g, s in zip(env.core._generators, state["env_rng"]):
                    g.set_state(s)
                for rs, s in zip(env.core._kmeans_streams, state["kmeans_rng"]):
                    _set_kmeans_state(rs, s)
        writer = _tensorboard(out)
        bar = tqdm(total=total_updates * frames_per_batch, initial=frames, unit="frame", disable=not progress)
        for batch in collector:
            stats = episode_stats(batch)
            losses = ppo_update(batch, loss, advantage, optimizer, buffer, ppo)
            if not local:
                collector.update_policy_weights_()
            update += 1
            frames += batch.numel()
            row = {"update": update, "frames": frames, **stats, **losses}
            rows.append(row)
            write_metrics(out / "metrics.csv", rows)
            if writer is not None:
                for key in METRICS[2:]:
                    writer.add_scalar(key, row[key], frames)
            bar.update(batch.numel())
            bar.set_postfix(reward=f"{stats['mean_episode_reward']:.3f}", f1=f"{stats['mean_final_f1']:.2f}",
                            fuel=f"{stats['mean_thruster_cost']:.3f}")  # fmt: skip
            if update % config["checkpoint_every"] == 0 or update == total_updates:
                core = env.core if local else None
                save_checkpoint(out / "checkpoint.pt", update, frames, modules, core, config)
            if on_update is not None and on_update(update, frames, policy_net(actor)):
                break
        bar.close()
        collector.shutdown()
        if writer is not None:
            writer.close()
    if update < total_updates:
        return {"update": update, "frames": frames, "finished": False}
    return finish(config, out, actor, manifest, scenario, rows)


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is a dependency; a broken install only loses the logs
        return None
    return SummaryWriter(str(out / "tb"))


def policy_net(actor) -> torch.nn.Module:
    """observation -> (action mean, scale): the network inside the ``ProbabilisticActor``."""
    return actor.module[0].module


def finish(config: dict, out: Path, actor, manifest, scenario, rows: list[dict]) -> dict:
    """Best sequence, its score on fresh environments, its classifier, the figures, the summary."""
    net = policy_net(actor)
    evaluator = DeployerCore(manifest, scenario, config["eval_envs"], seed=config["seed"] + 1)
    sequence, score = deterministic_sequence(net, evaluator)
    (out / "best_sequence.json").write_text(json.dumps(sequence_to_json(sequence, manifest), indent=2))
    classifier = fit_classifier(manifest, scenario, sequence, realisations=scenario.classifier.realisations)
    torch.save(classifier, out / "classifier.pt")
    plot_results(out, rows, sequence, manifest.n_thrusters, manifest.n_wheels)
    summary = {
        "finished": True,
        "update": len(rows),
        "frames": int(rows[-1]["frames"]) if rows else 0,
        "slots": len(sequence),
        **score,
        "held_out_accuracy": classifier["held_out_accuracy"],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would mix into stdout
    try:
        config = resolve_config(args)
        if args.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"--device {args.device}: CUDA is not available on this machine")
        start = time.perf_counter()
        summary = train(config, args.out, resume=args.resume, progress=not args.no_progress)
    except (ManifestError, ScenarioError, CheckpointError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(
        f"trained {summary['frames']} frames in {time.perf_counter() - start:.0f} s -> {args.out}\n"
        f"best sequence: {summary['slots']} slots, F1 {summary['f1']:.3f} on {config['eval_envs']} fresh "
        f"environments, thruster on-time {summary['thruster_on_time_s']:.1f} s at full output, wheel "
        f"energy {summary['wheel_energy_j']:.0f} J per spacecraft; classifier held-out accuracy "
        f"{summary['held_out_accuracy']:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
