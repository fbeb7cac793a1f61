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
from pathlib import Path

import torch
from tqdm import tqdm

from agents.candidates import candidate_sequences, identifying_sequence, policy_net, score_candidates
from agents.checkpoint import CheckpointError, load_checkpoint, restore_rng, save_checkpoint
from agents.collectors import InFlight, make_collector
from agents.config import RunConfig
from agents.distributed import Distributed, broken_connection, close_collector, lost_worker
from agents.figures import plot_actuators, plot_reward
from agents.interrupt import reliable_interrupt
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


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training: ``update`` is the last update done, ``advice`` what
    resumes it, ``reason`` what stopped it, ``exit_code`` the shell's for that signal."""

    def __init__(self, update: int, checkpointed: int, signal_name: str = "SIGINT"):
        super().__init__(update)
        self.update = update
        self.reason = "interrupted" if signal_name == "SIGINT" else f"stopped by {signal_name}"
        self.exit_code = 143 if signal_name == "SIGTERM" else 130
        self.advice = (
            f"--resume continues from update {checkpointed}"
            if checkpointed
            else "no checkpoint was written yet"
        )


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
    ppo = config.ppo
    manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
    torch.manual_seed(config.seed)
    local = config.num_collectors == 1 and distributed is None  # else they live in collector workers
    counter = torch.zeros(1, dtype=torch.int64).share_memory_()  # frames stepped, for the progress bar
    env = DeployerEnv(  # with collector workers, only its specs and counter are used here
        config.num_envs if local else 1, manifest, scenario, seed=config.seed, device=config.device,
        step_counter=counter,
    )  # fmt: skip
    obs_dim, act_dim = 1, env.action_spec.shape[-1]
    actor, critic = make_actor(obs_dim, act_dim, ppo), make_critic(obs_dim, ppo)
    loss, advantage = make_loss(actor, critic, ppo), make_advantage(critic, ppo)
    optimizer = make_optimizer(loss, ppo)
    frames_per_batch = config.frames_per_update
    buffer = make_buffer(frames_per_batch, ppo)
    modules = {"actor": actor, "critic": critic, "optimizer": optimizer}
    best = None  # the best update so far: update, frames, eval_return, networks
    evaluator = DeployerCore(manifest, scenario, config.eval_envs, seed=config.seed + 1, device=config.device)
    update, frames, rows = 0, 0, []
    state = None
    if resume:  # refused (CheckpointError) before anything in out is written
        state = load_checkpoint(out / "checkpoint.pt", config)
        try:
            actor.load_state_dict(state["actor"])
            critic.load_state_dict(state["critic"])
            optimizer.load_state_dict(state["optimizer"])
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise CheckpointError(
                f"{out / 'checkpoint.pt'}: damaged networks or optimiser ({str(err)[:200]})"
            ) from None
        update, frames = state["update"], state["frames"]
        best = state.get("best")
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
    write_text(out / "config.json", json.dumps(config.to_dict(), indent=2, sort_keys=True))
    if best is not None:
        write_best(out, best, config)  # best/ as of the checkpoint, whatever a killed run left there
    checkpointed = update
    total_updates = -(-config.total_frames // frames_per_batch)
    remaining = total_updates - update
    if stop_after is not None:
        remaining = min(remaining, stop_after - update)
    if remaining > 0:
        resumed = state["in_flight"] if state is not None else None
        collector, in_flight = make_collector(
            config, env, actor, remaining * frames_per_batch, resumed, update, distributed
        )
        # torch's stream after the collector's own first reset
        if state is not None:
            try:
                restore_rng(state)
            except (KeyError, TypeError, ValueError, RuntimeError) as err:
                collector.shutdown()
                raise CheckpointError(
                    f"{out / 'checkpoint.pt'}: damaged random streams ({str(err)[:200]})"
                ) from None
        writer = tensorboard_writer(out)
        bar = tqdm(total=total_updates * frames_per_batch, initial=frames, unit="frame", disable=not progress)
        follower = RolloutProgress(bar, counter, frames, follow=progress)
        lost = None  # the WorkerLost of a distributed worker that failed
        with reliable_interrupt() as interrupt:  # Ctrl-C is not lost inside torch.compile
            try:
                started, first = time.perf_counter(), update  # for the lines' time to go
                since = started
                for batch in collector:
                    stats = episode_stats(batch)
                    losses = ppo_update(batch, loss, advantage, optimizer, buffer, ppo)
                    if not local:
                        collector.update_policy_weights_()
                    update += 1
                    frames += batch.numel()
                    candidates = candidate_sequences(
                        policy_net(actor), batch, evaluator, config.eval_candidates, config.eval_draws,
                        seed=draw_seed(config.seed, update),
                    )  # fmt: skip
                    scores = score_candidates(candidates, evaluator, config.seed + 1)
                    pick = max(range(len(scores)), key=lambda i: (scores[i]["eval_return"], -i))
                    row = {"update": update, "frames": frames, **stats, **losses, **scores[0],
                           "candidate": pick, "candidate_return": scores[pick]["eval_return"]}  # fmt: skip
                    if best is None or row["candidate_return"] > best["eval_return"]:  # the first, on a tie
                        best = {"update": update, "frames": frames, "eval_return": row["candidate_return"],
                                "candidate": pick, "actions": candidates[pick],
                                "networks": networks(modules)}  # fmt: skip
                        write_best(out, best, config)
                    rows.append(row)
                    write_metrics(out / "metrics.csv", rows)
                    if writer is not None:
                        for key in METRICS[2:]:
                            writer.add_scalar(key, row[key], frames)
                    follower.rollout_done(frames)
                    bar.set_postfix(
                        reward=f"{stats['mean_episode_reward']:.3f}", f1=f"{stats['mean_final_f1']:.2f}",
                        fuel=f"{stats['mean_thruster_cost']:.3f}",
                    )  # fmt: skip
                    if update % config.checkpoint_every == 0 or update == total_updates:
                        save_checkpoint(
                            out / "checkpoint.pt",
                            update,
                            frames,
                            networks(modules),
                            in_flight.read(),
                            config,
                            best,
                        )
                        checkpointed = update
                        if on_checkpoint is not None:
                            on_checkpoint()
                    if log_lines:  # after the checkpoint: a failing stdout loses no update
                        now = time.perf_counter()
                        left = (now - started) / (update - first) * (total_updates - update)
                        line = update_line(
                            row, total_updates, best["update"], best["eval_return"], now - since, left
                        )
                        print(line, flush=True)
                        since = now
                    if on_update is not None and on_update(update, frames, policy_net(actor)):
                        break
            except KeyboardInterrupt:
                pass  # Ctrl-C: reported below, once everything is closed
            except Exception as err:
                if distributed is not None and not interrupt.pressed and broken_connection(err):
                    per = config.num_envs // config.num_collectors
                    lost = lost_worker(
                        collector, err, update, checkpointed, [k * per for k in range(config.num_collectors)]
                    )
                elif not interrupt.pressed:  # else a collector worker that the same Ctrl-C stopped
                    raise
            finally:
                pressed = interrupt.caught()  # first: no retry may cut the cleanup short
                follower.close()
                bar.close()
                if distributed is not None:
                    close_collector(collector, failed=lost is not None or pressed)
                else:
                    collector.shutdown()
                if writer is not None:
                    writer.close()
            if pressed:  # also when a swallowed Ctrl-C let the loop end by itself
                raise TrainingInterrupted(update, checkpointed, interrupt.signal_name)
            if lost is not None:
                raise lost
    if update < total_updates:
        return {"update": update, "frames": frames, "finished": False}
    return finish(config, out, rows, best)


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
