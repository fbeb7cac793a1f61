"""--num-collectors > 1: environments split over TorchRL worker processes."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import step_mdp

from agents.candidates import policy_net
from agents.collectors import make_collector
from agents.metrics import read_metrics
from agents.ppo import make_actor
from agents.train import build_parser, main, resolve_config
from agents.trainer import train
from tests.helpers import TWO_COLLECTORS, training_flags
from vecsim.envs.torchrl import DeployerEnv


def test_a_split_batch_draws_the_noise_of_the_whole():
    """Environments 2 and 3 of a batch of 4 give the same responses in a batch of their own that
    starts at first_env = 2 (what collector worker 1 of 2 holds)."""
    whole, part = DeployerEnv(4, seed=3), DeployerEnv(2, seed=3, first_env=2)
    action = torch.rand(4, whole.action_spec.shape[-1], generator=torch.Generator().manual_seed(0))
    td_whole, td_part = whole.reset(), part.reset()
    for _ in range(2):
        td_whole = whole.step(td_whole.set("action", action))
        td_part = part.step(td_part.set("action", action[2:]))
        assert torch.equal(td_whole["next", "f1"][2:], td_part["next", "f1"])
        td_whole, td_part = step_mdp(td_whole), step_mdp(td_part)
    assert torch.equal(whole.core.response[2:], part.core.response)


def test_negative_first_env_is_named():
    with pytest.raises(ValueError, match="first_env must be >= 0, got -2"):
        DeployerEnv(2, first_env=-2)


def tiny(out, extra=()):
    return training_flags(out, *extra, **TWO_COLLECTORS)


def test_environments_must_split_evenly(capsys):
    assert main(["--num-envs", "3", "--num-collectors", "2", "--no-progress"]) == 2
    assert "--num-envs 3 must split evenly over --num-collectors 2" in capsys.readouterr().err


@pytest.mark.slow
def test_workers_collect_with_the_weights_of_the_last_update(tmp_path):
    config = resolve_config(build_parser().parse_args(tiny(tmp_path)))
    actor = make_actor(1, DeployerEnv(1).action_spec.shape[-1], config.ppo)
    collector, _ = make_collector(config, DeployerEnv(1), actor, 32)
    try:
        batches = iter(collector)
        first = next(batches)
        with torch.no_grad():
            policy_net(actor)[0][-1].bias.add_(0.5)  # an "update" the workers must see
        collector.update_policy_weights_()
        second = next(batches)
    finally:
        collector.shutdown()
    assert first.shape == second.shape == (4, 4)  # environments x steps, as one process gives
    with torch.no_grad():
        loc, _ = policy_net(actor)(second["observation"])
    torch.testing.assert_close(second["loc"], loc, rtol=0, atol=1e-6)
    assert not torch.allclose(first["loc"][:, 0], loc[:, 0])


@pytest.mark.slow
def test_two_collectors_train_reproducibly_and_resume(tmp_path):
    assert main(tiny(tmp_path / "a")) == 0
    assert main(tiny(tmp_path / "b")) == 0
    rows = read_metrics(tmp_path / "a" / "metrics.csv")
    assert len(rows) == 3 and rows[-1]["frames"] == 48
    np.testing.assert_equal(rows, read_metrics(tmp_path / "b" / "metrics.csv"))
    config = resolve_config(build_parser().parse_args(tiny(tmp_path / "c")))
    assert train(config, tmp_path / "c", progress=False, stop_after=1)["update"] == 1
    running = torch.load(tmp_path / "c" / "checkpoint.pt", weights_only=True)["in_flight"]
    assert (running["episodes"]["slot"] > 0).all() and len(running["worker_torch_rng"]) == 2  # mid-episode
    resumed = train(config, tmp_path / "c", resume=True, progress=False)
    assert resumed["finished"] and resumed["update"] == 3
    # the running episodes and every worker's torch stream are checkpointed: the resumed run is
    # the uninterrupted one
    np.testing.assert_equal(read_metrics(tmp_path / "c" / "metrics.csv"), rows)


@pytest.mark.slow
def test_workers_draw_their_own_policy_noise_and_count_their_steps(tmp_path):
    """Each worker samples from its own torch stream (WorkerEnv seeds it from the run's seed and
    its first environment), and every worker's steps reach the trainer's shared counter (the
    progress bar)."""
    config = resolve_config(build_parser().parse_args(tiny(tmp_path)))
    counter = torch.zeros(1, dtype=torch.int64).share_memory_()
    env = DeployerEnv(1, step_counter=counter)
    actor = make_actor(1, env.action_spec.shape[-1], config.ppo)
    collector, _ = make_collector(config, env, actor, 16)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert int(counter) == batch.numel() == 16
    # environment 0 of worker 0 and environment 0 of worker 1 see the same observations
    assert not torch.equal(batch["action"][0], batch["action"][2])
