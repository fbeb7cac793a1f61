"""agents.trainer: a training run learns, keeps its best sequence, and resumes as if never stopped."""

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.config import PPOConfig
from agents.metrics import read_metrics
from agents.ppo import (
    make_actor,
    make_advantage,
    make_buffer,
    make_critic,
    make_loss,
    make_optimizer,
    ppo_update,
)
from agents.train import build_parser, main, resolve_config
from agents.trainer import train
from tests.helpers import training_flags
from vecsim.envs.torchrl import DeployerEnv
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario

CFG = PPOConfig()


def small_problem():
    manifest = load_manifest("deployer")
    manifest = dataclasses.replace(manifest, simulation=dataclasses.replace(manifest.simulation, max_slots=2))
    scenario = load_scenario("speed")
    scenario = dataclasses.replace(
        scenario, classifier=dataclasses.replace(scenario.classifier, realisations=3)
    )
    return manifest, scenario


def tiny_args(out: Path, extra=()):
    return training_flags(out, *extra, total_frames=24, n_epochs=2, eval_envs=2)


@pytest.mark.slow
def test_ppo_raises_the_mean_episode_reward():
    """Reduced problem: 2-slot episodes, 3 realisations. Full pitch thrust identifies in one slot
    (reward about -0.5); the initial policy mostly does not (about -1.4 over two slots). No entropy
    bonus here, so that 24 updates show it (measured with the shipped horizon labelling and the
    bounded log-std: -1.43 -> -0.76 for seed 0)."""
    torch.manual_seed(0)
    manifest, scenario = small_problem()
    config = dataclasses.replace(CFG, n_steps=4, batch_size=32, learning_rate=3e-3, n_epochs=10, ent_coef=0.0)
    env = DeployerEnv(16, manifest, scenario, seed=0)
    actor, critic = make_actor(1, 13, config), make_critic(1, config)
    loss, advantage = make_loss(actor, critic, config), make_advantage(critic, config)
    optimizer, buffer = make_optimizer(loss, config), make_buffer(64, config)
    from torchrl.collectors import Collector

    collector = Collector(env, actor, frames_per_batch=64, total_frames=64 * 24, reset_at_each_iter=True,
                          auto_register_policy_transforms=False)  # fmt: skip
    means = []
    for batch in collector:
        means.append(float(batch["next", "reward"].sum() / batch["next", "done"].sum()))
        ppo_update(batch, loss, advantage, optimizer, buffer, config)
    collector.shutdown()
    early, late = np.mean(means[:4]), np.mean(means[-4:])
    assert late > early + 0.4, (early, late, means)


@pytest.mark.slow
def test_a_run_keeps_the_sequence_of_its_best_evaluation(tmp_path, capsys):
    """After update 2 the policy is wrecked (every thruster and wheel at full command at every
    slot): later evaluations fall, and the run hands back update 2's or an earlier one's sequence."""
    config = resolve_config(build_parser().parse_args(tiny_args(tmp_path, ["--total-frames", "40"])))

    def wreck(update, frames, net):
        if update == 2:
            with torch.no_grad():
                net[0][-1].bias.fill_(5.0)
        return False

    summary = train(config, tmp_path, progress=False, on_update=wreck, log_lines=True)
    rows = read_metrics(tmp_path / "metrics.csv")
    returns = [r["candidate_return"] for r in rows]  # of each update's best candidate sequence
    assert all(
        r["candidate_return"] >= r["eval_return"] for r in rows
    )  # the deterministic one is a candidate
    assert len(rows) == 5 and max(returns[2:]) < max(returns[:2])  # the evaluations fell
    best = int(np.argmax(returns)) + 1
    assert summary["best_update"] == best <= 2 and summary["best_eval_return"] == max(returns)
    assert summary["best_candidate"] == rows[best - 1]["candidate"]
    saved = torch.load(tmp_path / "best" / "checkpoint.pt", weights_only=True)
    assert saved["update"] == best
    # log_lines (--no-progress): a line an update, its rollout and the run's best so far
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("update ")]
    assert len(lines) == 5
    for k, (line, row) in enumerate(zip(lines, rows)):
        so_far = int(np.argmax(returns[: k + 1])) + 1
        assert line.startswith(f"update {k + 1}/5: {row['frames']:,} frames, {row['episodes']:,} episodes, ")
        ended = (
            f"reward {row['mean_episode_reward']:.3f}, final F1 {row['mean_final_f1']:.3f}, "
            f"success {row['success_rate']:.3f}"
        )
        ended = ended if row["episodes"] else "no episode ended"
        assert f"{ended}, thruster cost {row['mean_thruster_cost']:.3f}; " in line
        assert f"best candidate {row['candidate_return']:.3f} " in line
        assert f"(the run's best {returns[so_far - 1]:.3f}, update {so_far}); " in line
        assert line.endswith(" s") if k == 4 else line.endswith(" to go")  # but after the last
    sequence = json.loads((tmp_path / "best_sequence.json").read_text())
    assert sequence == json.loads((tmp_path / "best" / "best_sequence.json").read_text())
    assert min(sequence[0]["thrusters"]) < 1.0  # not the wrecked policy's full commands


@pytest.mark.slow
def test_resumed_run_equals_uninterrupted_run(tmp_path):
    config = resolve_config(build_parser().parse_args(tiny_args(tmp_path / "a")))
    whole = train(config, tmp_path / "a", progress=False)
    part = train(config, tmp_path / "b", progress=False, stop_after=1)
    assert part == {"update": 1, "frames": 8, "finished": False}
    running = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["in_flight"]["episodes"]
    assert (running["slot"] > 0).all()  # stopped mid-episode: 4 slots of at most 10
    resumed = train(config, tmp_path / "b", resume=True, progress=False)
    assert (tmp_path / "a" / "metrics.csv").read_text() == (tmp_path / "b" / "metrics.csv").read_text()
    np.testing.assert_equal(whole, resumed)
    for name in (
        "best_sequence.json",
        "classifier.pt",
        "reward.png",
        "actuators.png",
        "config.json",
        "checkpoint.pt",
    ):
        assert (tmp_path / "b" / name).stat().st_size > 0
    saved = torch.load(tmp_path / "b" / "classifier.pt", weights_only=True)
    assert saved["barycenters"].shape[0] == 3 and np.isfinite(saved["threshold"])  # soft-DTW may be < 0
    assert 0.0 <= saved["calibration"]["held_out_accuracy"] <= 1.0
    assert saved["configurations"][0] == "P1 aboard, P2 aboard"
    assert json.loads((tmp_path / "b" / "best_sequence.json").read_text())[0]["duration"] == 5.0


def test_a_run_moved_to_another_checkout_resumes_to_the_same_next_update(tmp_path, capsys):
    """What results/ relies on: a run's folder, committed after update 1 and checked out
    elsewhere, continues with --resume to the update the uninterrupted run made."""
    import shutil

    def flags(out, frames):  # 8 frames an update
        return [*training_flags(out, total_frames=frames, n_epochs=2, eval_envs=2), "--no-progress"]

    assert main(flags(tmp_path / "whole", 16)) == 0
    assert main(flags(tmp_path / "here" / "results" / "run", 8)) == 0
    shutil.move(tmp_path / "here", tmp_path / "clone")  # the folder's old path no longer exists
    assert main([*flags(tmp_path / "clone" / "results" / "run", 16), "--resume"]) == 0
    capsys.readouterr()
    whole = (tmp_path / "whole" / "metrics.csv").read_text()
    resumed = (tmp_path / "clone" / "results" / "run" / "metrics.csv").read_text()
    assert len(whole.splitlines()) == 3 and resumed == whole  # the header and two updates


@pytest.mark.slow
def test_finished_run_extended_equals_longer_run(tmp_path):
    """A finished run resumed with a larger --total-frames goes on as a run given that many from
    the start; a --total-frames below what the checkpoint has trained is refused."""
    short = resolve_config(build_parser().parse_args(tiny_args(tmp_path / "a", ["--total-frames", "16"])))
    assert train(short, tmp_path / "a", progress=False)["finished"]
    longer = resolve_config(build_parser().parse_args(tiny_args(tmp_path / "a")))
    extended = train(longer, tmp_path / "a", resume=True, progress=False)
    whole = train(longer, tmp_path / "b", progress=False)
    assert extended == whole and extended["frames"] == 24
    # the same file, byte for byte: the extension rewrote the earlier rows as they were written
    assert (tmp_path / "a" / "metrics.csv").read_text() == (tmp_path / "b" / "metrics.csv").read_text()
    fewer = resolve_config(build_parser().parse_args(tiny_args(tmp_path / "a", ["--total-frames", "8"])))
    with pytest.raises(CheckpointError, match="--total-frames 8 is below the 24 frames"):
        load_checkpoint(tmp_path / "a" / "checkpoint.pt", fewer)


@pytest.mark.slow
def test_killed_run_resumes(tmp_path):
    """SIGKILL the training command after its first checkpoint, resume it, compare with a run
    never interrupted."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "agents.train", *tiny_args(out, ["--total-frames", "40"])]
    proc = subprocess.Popen(
        cmd, cwd=Path(__file__).parents[1], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    while not (out / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert main(tiny_args(out, ["--total-frames", "40", "--resume"])) == 0
    assert main(tiny_args(tmp_path / "whole", ["--total-frames", "40"])) == 0
    rows = read_metrics(out / "metrics.csv")
    assert len(rows) == 5
    np.testing.assert_equal(rows, read_metrics(tmp_path / "whole" / "metrics.csv"))
