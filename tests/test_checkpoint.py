"""agents.checkpoint: damaged checkpoints are refused by name."""

import json
from pathlib import Path

import pytest
import torch

from agents.checkpoint import CHECKPOINT_FORMAT, CheckpointError, load_checkpoint
from agents.train import build_parser, main, resolve_config
from agents.trainer import Learner, load_state, train
from tests.helpers import training_flags
from vecsim.envs.torchrl import DeployerEnv
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario


def tiny_args(out: Path, extra=()):
    return training_flags(out, *extra, total_frames=24, n_epochs=2, eval_envs=2)


def test_damaged_checkpoints_are_refused(tmp_path, capsys):
    config = resolve_config(build_parser().parse_args(tiny_args(tmp_path)))
    with pytest.raises(CheckpointError, match="no checkpoint to resume from"):
        load_checkpoint(tmp_path / "checkpoint.pt", config)
    (tmp_path / "checkpoint.pt").write_bytes(b"\x80\x02garbage")
    with pytest.raises(CheckpointError, match="unreadable or truncated checkpoint"):
        load_checkpoint(tmp_path / "checkpoint.pt", config)
    foreign = {"format": CHECKPOINT_FORMAT, "config": json.dumps({**config.to_dict(), "seed": 9})}
    torch.save(foreign, tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"saved with other settings \(seed 9, now 0\)"):
        load_checkpoint(tmp_path / "checkpoint.pt", config)
    data = (tmp_path / "checkpoint.pt").read_bytes()
    (tmp_path / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    assert main(tiny_args(tmp_path, ["--resume"])) == 2
    assert "truncated checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_a_checkpoint_with_damaged_running_episodes_is_refused(tmp_path, capsys):
    """The running episodes are checked before anything is written: wrong shape, or not what a
    checkpoint holds, or a checkpoint of the format before they were kept (None, a checkpoint that
    holds none, as the distributed backend's, resumes with new episodes: tests/test_distributed)."""
    config = resolve_config(build_parser().parse_args(tiny_args(tmp_path)))
    train(config, tmp_path, progress=False, stop_after=1)
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    cases = [
        ({**state, "in_flight": {**state["in_flight"], "episodes": {**state["in_flight"]["episodes"],
          "slot": torch.zeros(3, dtype=torch.long)}}}, "damaged running episodes (slot is not a torch.int64"),
        ({**state, "in_flight": "junk"}, "damaged running episodes (no episodes"),
        ({**state, "format": 3}, "written by an earlier version of the trainer (format 3"),
    ]  # fmt: skip
    before = (tmp_path / "metrics.csv").read_bytes()
    for damaged, message in cases:
        torch.save(damaged, path)
        assert main(tiny_args(tmp_path, ["--resume"])) == 2
        assert message in capsys.readouterr().err
        assert (tmp_path / "metrics.csv").read_bytes() == before


def test_the_committed_card_run_loads_with_its_documented_resume_command():
    """results/card, the unfinished Table 1 run, continues on this code: the command that
    results/README.md gives accepts its checkpoint, networks, running episodes and metrics (the
    next update itself is what test_trainer's moved-run test checks on a tiny run)."""
    card = Path(__file__).parents[1] / "results" / "card"
    argv = ["--num-envs", "16", "--out", str(card), "--resume", "--total-frames", "983040"]
    config = resolve_config(build_parser().parse_args(argv))
    env = DeployerEnv(config.num_envs, load_manifest(config.manifest), load_scenario(config.scenario))
    learner = Learner.build(config.ppo, env.action_spec.shape[-1], config.frames_per_update)
    state, progress = load_state(card, config, learner, env)
    assert (progress.update, progress.frames) == (1, 32768) and progress.best["update"] == 1
    assert len(progress.rows) == 1 and state["in_flight"]["episodes"]["slot"].shape == (16,)
