"""The training loop: TorchRL's collector, the PPO update, metrics, checkpoints, and the outputs.

``train(config, out)`` runs (or resumes) the run that ``config`` (``agents.config.RunConfig``)
describes and writes to ``out``:

    config.json         the run's configuration
    metrics.csv         one row per update (``agents.metrics``)
    tb/                 the same as TensorBoard scalars
    checkpoint.pt       every ``checkpoint_every`` updates (``agents.checkpoint``): the last, to resume
    best/checkpoint.pt  the networks of the best update so far (highest evaluation return)
    best_sequence.json  the best sequence of the run (``agents.candidates``), also in best/
    classifier.pt       barycenters and open-set threshold of that sequence (``vecsim.episodes.calibration``),
                        also in best/
    reward.png          rollouts' mean episode reward and the evaluation return against frames,
                        the best update starred (``agents.figures``)
    actuators.png       actuator utilisation per slot of the sequence
    summary.json        what the command prints at the end

Evaluation: after every update the deterministic policy's sequence is scored on ``eval_envs``
fixed environments (seed + 1, re-seeded each time, so every update meets the same noise) by its
Eq. 11 return (``agents.candidates.evaluate_sequence``), as Stable-Baselines3's ``EvalCallback``
does, and so are ``eval_draws`` whole sequences drawn afresh from the policy (from a stream of
their own, so the training is unchanged) and the ``eval_candidates`` best whole episodes of the
rollout: the policy sees only the slot index, so each sampled episode is an open-loop sequence
too, and under the wide Gaussian that the entropy bonus keeps, sampled episodes can identify
where the mean does not (docs/TRAINING.md). The run keeps the sequence of the highest return
(the first, on a tie; in the checkpoint too) with its update's networks and hands it back,
whatever the later updates do. Its own score comes from other environments (seed + 2), not the
ones that chose it.

Rollouts: every update collects ``n_steps`` steps from each of ``num_envs`` environments (SB3's
per-environment convention); episodes run on from one rollout into the next, as SB3's do
(``agents.collectors``), so an episode longer than what is left of a rollout is still one episode
in the metrics and in GAE (the rollout's last step bootstraps from the critic). Resuming restores
the networks, the optimiser, torch's random stream and the running episodes with their random
streams, so a resumed run continues with the same numbers as one never interrupted.
"""

from __future__ import annotations

import contextlib
import copy
import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from agents.candidates import candidate_sequences, identifying_sequence, policy_net, score_candidates
from agents.checkpoint import CheckpointError, load_checkpoint, restore_rng, save_checkpoint
from agents.collectors import InFlight, make_collector
from agents.config import RunConfig
from agents.distributed import Distributed, collecting
from agents.figures import plot_actuators, plot_reward
from agents.metrics import (
    METRICS,
    episode_stats,
    read_metrics,
    tensorboard_writer,
    update_line,
    write_metrics,
)
from agents.ppo import (
    make_actor,
    make_advantage,
    make_buffer,
    make_critic,
    make_loss,
    make_optimizer,
    ppo_update,
)
from vecsim.envs.torchrl import DeployerEnv
from vecsim.episodes.calibration import calibrate_classifier
from vecsim.episodes.core import DeployerCore
from vecsim.inputs.files import write_text
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario
from vecsim.inputs.sequence import sequence_to_json

BEST_KEYS = {"update", "frames", "eval_return", "candidate", "actions", "networks"}  # the checkpoint's best


class RolloutProgress:
    """Moves the progress ``bar`` while a rollout is collected: every second a thread shows the
    frames of the finished updates plus what ``counter`` (frames stepped since, shared with the
    collector workers) holds. Without a bar to show (``follow`` False), no thread runs."""

    def __init__(self, bar: tqdm, counter: torch.Tensor, frames: int, follow: bool = True):
        self.bar, self.counter, self.frames = bar, counter, frames
        self.lock, self.stop = threading.Lock(), threading.Event()
        counter.zero_()
        self.thread = threading.Thread(target=self._follow, daemon=True) if follow else None
        if self.thread is not None:
            self.thread.start()

    def _follow(self) -> None:
        while not self.stop.wait(1.0):
            with self.lock:
                self.bar.n = self.frames + int(self.counter)
                self.bar.refresh()

    def rollout_done(self, frames: int) -> None:
        """An update ended at ``frames`` in all: the count starts again for the next rollout."""
        with self.lock:
            self.frames = frames
            self.counter.zero_()
            self.bar.n = frames
            self.bar.refresh()

    def close(self) -> None:
        self.stop.set()
        if (
            self.thread is not None
        ):  # a daemon: a thread stuck on a lock that Ctrl-C left held cannot hold up the exit
            self.thread.join(timeout=5.0)


@contextlib.contextmanager
def torch_threads(count: int):
    """Run the block with ``count`` torch threads, then restore the caller's number."""
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def train(
    config: RunConfig,
    out: Path,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    on_update=None,
    distributed: Distributed | None = None,
    log_lines: bool = False,
    on_checkpoint=None,
) -> dict:
    """Run (or resume) the training described by ``config`` on ``config.threads`` torch threads;
    ``stop_after`` ends the run after that many updates in all (to test resuming);
    ``on_update(update, frames, actor_net)`` is called after every update and ends training when
    it returns True (benchmarks); ``distributed``: the collector workers are TorchRL's distributed
    collector's (``agents.distributed``), which raises ``WorkerLost`` when one is lost;
    ``log_lines``: one line an update on stdout (``agents.metrics.update_line``), the command's
    ``--no-progress``; ``on_checkpoint()`` is called after each checkpoint is written (the command's
    overwrite lets the replaced run go at the first). Returns the summary."""
    with torch_threads(config.threads):
        return _train(
            config, out, resume, progress, stop_after, on_update, distributed, log_lines, on_checkpoint
        )


@dataclass
class Learner:
    """The networks and what updates them (``agents.ppo``)."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: torch.nn.Module
    advantage: torch.nn.Module
    optimizer: torch.optim.Optimizer
    buffer: object

    @classmethod
    def build(cls, ppo, act_dim: int, frames_per_batch: int) -> Learner:
        """In the order that draws the networks' initial weights from torch's stream."""
        actor, critic = make_actor(1, act_dim, ppo), make_critic(1, ppo)  # the observation: the slot
        loss = make_loss(actor, critic, ppo)
        advantage, optimizer = make_advantage(critic, ppo), make_optimizer(loss, ppo)
        return cls(actor, critic, loss, advantage, optimizer, make_buffer(frames_per_batch, ppo))

    def modules(self) -> dict:
        return {"actor": self.actor, "critic": self.critic, "optimizer": self.optimizer}


@dataclass
class Progress:
    """Where the run stands: the updates and frames done, the last update checkpointed, the
    metric rows, and the best update so far (``BEST_KEYS``)."""

    update: int = 0
    frames: int = 0
    checkpointed: int = 0
    rows: list = field(default_factory=list)
    best: dict | None = None


def _train(
    config: RunConfig,
    out: Path,
    resume: bool,
    progress: bool,
    stop_after,
    on_update,
    distributed,
    log_lines: bool,
    on_checkpoint,
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
    torch.manual_seed(config.seed)
    local = config.num_collectors == 1 and distributed is None  # else they live in collector workers
    counter = torch.zeros(1, dtype=torch.int64).share_memory_()  # frames stepped, for the progress bar
    env = DeployerEnv(  # with collector workers, only its specs and counter are used here
        config.num_envs if local else 1, manifest, scenario, seed=config.seed, device=config.device,
        step_counter=counter,
    )  # fmt: skip
    learner = Learner.build(config.ppo, env.action_spec.shape[-1], config.frames_per_update)
    evaluator = DeployerCore(manifest, scenario, config.eval_envs, seed=config.seed + 1, device=config.device)
    state, run = load_state(out, config, learner, env) if resume else (None, Progress())  # before any write
    write_text(out / "config.json", json.dumps(config.to_dict(), indent=2, sort_keys=True))
    if run.best is not None:
        write_best(out, run.best, config)  # best/ as of the checkpoint, whatever a killed run left there
    total_updates = -(-config.total_frames // config.frames_per_update)
    remaining = total_updates - run.update
    if stop_after is not None:
        remaining = min(remaining, stop_after - run.update)
    if remaining > 0:
        collector, in_flight = make_collector(
            config, env, learner.actor, remaining * config.frames_per_update,
            state["in_flight"] if state is not None else None, run.update, distributed,
        )  # fmt: skip
        if state is not None:
            restore_streams(out, state, collector)  # torch's stream after the collector's first reset
        writer = tensorboard_writer(out)
        bar = tqdm(total=total_updates * config.frames_per_update, initial=run.frames, unit="frame",
                   disable=not progress)  # fmt: skip
        follower = RolloutProgress(bar, counter, run.frames, follow=progress)
        clock = UpdateClock(run.update, total_updates)
        closers = [follower.close, bar.close] + ([writer.close] if writer is not None else [])
        with collecting(collector, distributed, config, run, closers) as ending:
            for batch in collector:
                stats = episode_stats(batch)
                losses = ppo_update(batch, learner.loss, learner.advantage, learner.optimizer, learner.buffer,
                                    config.ppo)  # fmt: skip
                if not local:
                    collector.update_policy_weights_()
                run.update, run.frames = run.update + 1, run.frames + batch.numel()
                row, actions = evaluate_update(run, stats, losses, batch, learner, evaluator, config)
                keep_best(run, row, actions, learner, out, config)
                record(run, row, out, writer, follower, bar)
                if run.update % config.checkpoint_every == 0 or run.update == total_updates:
                    save_checkpoint(
                        out / "checkpoint.pt", run.update, run.frames, networks(learner.modules()),
                        in_flight.read(), config, run.best,
                    )  # fmt: skip
                    run.checkpointed = run.update
                    if on_checkpoint is not None:
                        on_checkpoint()
                if log_lines:  # after the checkpoint: a failing stdout loses no update
                    print(clock.line(row, run), flush=True)
                if on_update is not None and on_update(run.update, run.frames, policy_net(learner.actor)):
                    break
        ending.raise_it()
    if run.update < total_updates:
        return {"update": run.update, "frames": run.frames, "finished": False}
    return finish(config, out, run.rows, run.best)


def load_state(out: Path, config: RunConfig, learner: Learner, env) -> tuple[dict, Progress]:
    """The checkpoint of ``out`` loaded into ``learner``, and the progress it holds; every
    problem is a CheckpointError naming the file, raised before anything in ``out`` is written."""
    state = load_checkpoint(out / "checkpoint.pt", config)
    try:
        learner.actor.load_state_dict(state["actor"])
        learner.critic.load_state_dict(state["critic"])
        learner.optimizer.load_state_dict(state["optimizer"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(
            f"{out / 'checkpoint.pt'}: damaged networks or optimiser ({str(err)[:200]})"
        ) from None
    update, frames, best = state["update"], state["frames"], state.get("best")
    if not isinstance(best, dict) or not BEST_KEYS <= best.keys():
        raise CheckpointError(f"{out / 'checkpoint.pt'}: damaged checkpoint (no best update)")
    try:
        InFlight.check(state.get("in_flight"), env, config)
    except ValueError as err:
        raise CheckpointError(f"{out / 'checkpoint.pt'}: damaged running episodes ({err})") from None
    rows = [r for r in read_metrics(out / "metrics.csv") if r["update"] <= update]
    if [r["update"] for r in rows] != list(range(1, update + 1)) or rows and rows[-1]["frames"] != frames:
        raise CheckpointError(
            f"{out / 'metrics.csv'} does not hold a row for every update up to {update} ({frames} "
            f"frames) that {out / 'checkpoint.pt'} has trained ({len(rows)} rows): the run's metrics "
            "were lost or replaced, so its summary could not be written; start a new run (--overwrite)"
        )
    return state, Progress(update, frames, update, rows, best)


def restore_streams(out: Path, state: dict, collector) -> None:
    """torch's random streams as the checkpoint saved them (CheckpointError when damaged)."""
    try:
        restore_rng(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        collector.shutdown()
        raise CheckpointError(f"{out / 'checkpoint.pt'}: damaged random streams ({str(err)[:200]})") from None


def evaluate_update(run: Progress, stats, losses, batch, learner: Learner, evaluator, config) -> tuple:
    """The update's metric row and the actions of its best candidate: the deterministic sequence,
    the rollout's best episodes and fresh policy draws, scored on the evaluation environments."""
    candidates = candidate_sequences(
        policy_net(learner.actor), batch, evaluator, config.eval_candidates, config.eval_draws,
        seed=draw_seed(config.seed, run.update),
    )  # fmt: skip
    scores = score_candidates(candidates, evaluator, config.seed + 1)
    pick = max(range(len(scores)), key=lambda i: (scores[i]["eval_return"], -i))
    row = {"update": run.update, "frames": run.frames, **stats, **losses, **scores[0],
           "candidate": pick, "candidate_return": scores[pick]["eval_return"]}  # fmt: skip
    return row, candidates[pick]


def keep_best(run: Progress, row: dict, actions, learner: Learner, out: Path, config: RunConfig) -> None:
    """The update becomes the best when its candidate beats the best so far (the first, on a tie)."""
    if run.best is None or row["candidate_return"] > run.best["eval_return"]:
        run.best = {"update": run.update, "frames": run.frames, "eval_return": row["candidate_return"],
                    "candidate": row["candidate"], "actions": actions,
                    "networks": networks(learner.modules())}  # fmt: skip
        write_best(out, run.best, config)


def record(run: Progress, row: dict, out: Path, writer, follower, bar) -> None:
    """The row in metrics.csv, TensorBoard and the progress bar."""
    run.rows.append(row)
    write_metrics(out / "metrics.csv", run.rows)
    if writer is not None:
        for key in METRICS[2:]:
            writer.add_scalar(key, row[key], run.frames)
    follower.rollout_done(run.frames)
    bar.set_postfix(reward=f"{row['mean_episode_reward']:.3f}", f1=f"{row['mean_final_f1']:.2f}",
                    fuel=f"{row['mean_thruster_cost']:.3f}")  # fmt: skip


class UpdateClock:
    """The seconds of each update and the time the remaining ones take at the pace so far."""

    def __init__(self, first: int, total_updates: int):
        self.first, self.total = first, total_updates
        self.started = self.since = time.perf_counter()

    def line(self, row: dict, run: Progress) -> str:
        now = time.perf_counter()
        left = (now - self.started) / (run.update - self.first) * (self.total - run.update)
        line = update_line(
            row, self.total, run.best["update"], run.best["eval_return"], now - self.since, left
        )
        self.since = now
        return line


def draw_seed(seed: int, update: int) -> int:
    """The seed of update ``update``'s policy draws, a generator apart from torch's stream (so the
    training is unchanged) and from the evaluation environments' (seeded (seed + 1) * 100_003 + e,
    so the draws are independent of the noise that scores them)."""
    return seed * 1_000_003 + update


def networks(modules: dict) -> dict:
    """Copies of the state dicts of actor, critic and optimizer."""
    return {name: copy.deepcopy(module.state_dict()) for name, module in modules.items()}


def write_best(out: Path, best: dict, config: RunConfig) -> None:
    """best/checkpoint.pt: the networks and optimiser of the best update."""
    (out / "best").mkdir(exist_ok=True)
    path = out / "best" / "checkpoint.pt"
    save_checkpoint(path, best["update"], best["frames"], best["networks"], None, config)


def finish(config: RunConfig, out: Path, rows: list[dict], best: dict) -> dict:
    """The best sequence, its score on fresh environments (seed + 2: not the ones that chose
    it), its classifier, the figures, the summary."""
    manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
    evaluator = DeployerCore(manifest, scenario, config.eval_envs, seed=config.seed + 2, device=config.device)
    sequence, score = identifying_sequence(best["actions"], evaluator)
    classifier = calibrate_classifier(
        manifest, scenario, sequence, realisations=scenario.classifier.realisations
    )
    for folder in (out / "best", out):
        write_text(folder / "best_sequence.json", json.dumps(sequence_to_json(sequence, manifest), indent=2))
        classifier.save(folder / "classifier.pt")
    title = f"{out.name} ({scenario.name}, {manifest.name})"
    plot_reward(rows, out / "reward.png", title)
    plot_actuators(sequence, evaluator.layout, out / "actuators.png", title)
    summary = {
        "finished": True,
        "update": int(rows[-1]["update"]) if rows else 0,
        "frames": int(rows[-1]["frames"]) if rows else 0,
        "best_update": best["update"],
        "best_eval_return": best["eval_return"],
        "best_candidate": best["candidate"],
        "slots": len(sequence),
        **score,
        "held_out_accuracy": classifier.calibration["held_out_accuracy"],
    }
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    return summary
