"""agents.collectors: the rollouts, in this process or split over TorchRL worker processes
(--num-collectors > 1), and episodes that run on from one rollout into the next."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import step_mdp

from agents.candidates import policy_net
from agents.collectors import make_collector
from agents.config import make_run_config
from agents.metrics import episode_stats, read_metrics
from agents.ppo import make_actor, make_advantage, make_critic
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


def test_an_episode_spanning_two_rollouts_is_one_episode():
    """Episodes run on into the next rollout: its first step continues the slot count, the
    metrics count the episode once, where it ends, with its whole return, and GAE bootstraps the
    first rollout's last step from the critic instead of ending the episode there."""
    config = make_run_config(num_envs=2, n_steps=3, batch_size=6, eval_envs=2)
    env = DeployerEnv(2, seed=0)
    torch.manual_seed(0)
    actor, critic = make_actor(1, env.action_spec.shape[-1], config.ppo), make_critic(1, config.ppo)
    collector, _ = make_collector(config, env, actor, 6 * 6)
    try:
        batches = [batch.clone() for batch in collector]
    finally:
        collector.shutdown()
    steps = torch.cat(batches, dim=1)  # (2 environments, 18 steps)
    done, reward = steps["next", "done"][..., 0], steps["next", "reward"][..., 0]
    assert not done[:, :3].any() and done.any()  # no episode ends in the first rollout; some end later
    for a, b in zip(batches, batches[1:]):  # a running episode's next step is its next slot
        running = ~a["next", "done"][:, -1, 0]
        assert torch.equal(b["observation"][running, 0], a["next", "observation"][running, -1])
    ends = []  # (rollout, whole return, slots) of every episode, from the steps strung together
    for e in range(2):
        start = 0
        for t in torch.nonzero(done[e]).reshape(-1).tolist():
            ends.append((t // 3, float(reward[e, start : t + 1].sum()), t + 1 - start))
            start = t + 1
    assert any(slots > 3 for _, _, slots in ends)  # at least one episode spans rollouts
    for k, batch in enumerate(batches):
        mine = [(r, n) for rollout, r, n in ends if rollout == k]
        stats = episode_stats(batch)
        assert stats["episodes"] == len(mine)
        if mine:
            assert stats["mean_episode_reward"] == pytest.approx(np.mean([r for r, _ in mine]), rel=1e-5)
            assert stats["mean_episode_slots"] == pytest.approx(np.mean([n for _, n in mine]))
    first = batches[0]
    with torch.no_grad():
        make_advantage(critic, config.ppo)(first)
        bootstrap = critic(first["next"][:, -1].clone())["state_value"][..., 0]
    expected = first["next", "reward"][:, -1, 0] + config.ppo.gamma * bootstrap
    torch.testing.assert_close(first["value_target"][:, -1, 0], expected, rtol=1e-5, atol=1e-6)
