"""agents.candidates: the sequences scored after every update (the deterministic one, the
rollout's best episodes, fresh policy draws) and their early stop."""

from pathlib import Path

import numpy as np
import pytest
import torch

from agents.collectors import make_collector
from agents.config import PPOConfig, make_run_config
from agents.ppo import make_actor
from vecsim.envs.torchrl import DeployerEnv
from vecsim.episodes.core import DeployerCore
from vecsim.inputs.scenario import load_scenario


def test_the_rollouts_best_whole_episodes_are_the_candidates(deployer):
    """The candidates after the deterministic sequence are the policy's draws, then the rollout's
    episodes that began and ended in it, by return, their actions clipped to the box as the
    environment fired them, each continued by its own slots again; ``candidate_name`` names them."""
    config = make_run_config(num_envs=3, n_steps=24, batch_size=24, eval_envs=2)
    env = DeployerEnv(3, seed=1)
    torch.manual_seed(1)
    actor = make_actor(1, env.action_spec.shape[-1], config.ppo)
    collector, _ = make_collector(config, env, actor, 144)
    try:
        batch = [b.clone() for b in collector][1]  # the second rollout: some episodes began in the first
    finally:
        collector.shutdown()
    core = DeployerCore(deployer, load_scenario("speed"), 2, seed=2)
    low, high = core.low.cpu(), core.high.cpu()
    whole, spanning = [], 0  # (return, environment, first step, actions), walking each environment's steps
    for e in range(3):
        start = None
        for t in range(24):
            if batch["observation"][e, t, 0] == 0:
                start = t
            if batch["next", "done"][e, t, 0]:
                if start is None:
                    spanning += 1
                    continue
                ret = float(batch["next", "reward"][e, start : t + 1].sum())
                assert ret == pytest.approx(float(batch["next", "episode_return"][e, t, 0]), rel=1e-5)
                whole.append((ret, e, start, batch["action"][e, start : t + 1].double()))
                start = None
    assert len(whole) >= 3 and spanning >= 1
    whole.sort(key=lambda w: -w[0])
    from agents.candidates import (
        candidate_name,
        candidate_sequences,
        policy_actions,
        policy_draws,
        policy_net,
        rollout_episodes,
    )

    chosen = rollout_episodes(batch, low, high, 2)
    assert len(chosen) == 2
    for (_, _, _, actions), got in zip(whole, chosen):
        clipped = torch.maximum(torch.minimum(actions, high), low)  # thruster duties: [0, 1]
        torch.testing.assert_close(got, clipped, rtol=0, atol=0)
    assert len(rollout_episodes(batch, low, high, 100)) == len(whole)
    candidates = candidate_sequences(policy_net(actor), batch, core, 2)
    mean = policy_actions(policy_net(actor), core)
    assert len(candidates) == 3 and torch.equal(candidates[0], mean)
    for got, episode in zip(candidates[1:], chosen):  # each episode, then its slots again in turn
        assert got.shape == mean.shape
        for slot in range(core.max_slots):
            assert torch.equal(got[slot], episode[slot % len(episode)])
    assert len(candidate_sequences(policy_net(actor), batch, core, 0)) == 1
    with_draws = candidate_sequences(policy_net(actor), batch, core, 2, draws=3, seed=4)
    assert len(with_draws) == 6 and torch.equal(with_draws[0], mean)  # mean, 3 draws, 2 episodes
    for got, want in zip(with_draws[1:], policy_draws(policy_net(actor), core, 3, seed=4) + candidates[1:]):
        assert torch.equal(got, want)
    names = [candidate_name(i, 3) for i in (0, 1, 3, 4, 5)]
    assert names == ["the deterministic sequence", "the policy's draw 1", "the policy's draw 3",
                     "the rollout's episode 1 by return", "the rollout's episode 2 by return"]  # fmt: skip


def test_policy_draws_are_the_clipped_gaussian_from_their_own_stream(deployer):
    """The policy's fresh draws: the same seed gives the same sequences, torch's stream is left as
    it was (so the training is unchanged), every action lies in the box, and before clipping they
    are the policy's Gaussian (mean and spread per slot within sampling error)."""
    from agents.candidates import policy_draws, policy_net

    core = DeployerCore(deployer, load_scenario("speed"), 1, seed=0)
    net = policy_net(make_actor(1, len(core.low), PPOConfig()))
    torch.manual_seed(11)
    before = torch.get_rng_state()
    draws = policy_draws(net, core, 400, seed=3)
    assert torch.equal(torch.get_rng_state(), before)
    assert all(torch.equal(a, b) for a, b in zip(draws, policy_draws(net, core, 400, seed=3)))
    assert not torch.equal(draws[0], policy_draws(net, core, 1, seed=4)[0])
    stacked = torch.stack(draws)  # (400, max_slots, A)
    assert stacked.shape == (400, core.max_slots, len(core.low)) and stacked.dtype == torch.float64
    assert bool(((stacked >= core.low) & (stacked <= core.high)).all())
    # SB3's initial policy is N(~0, 1): a wheel voltage (box [-1, 1]) is left unclipped with
    # probability P(|x| < 1) = 0.683
    inside = ((stacked > core.low) & (stacked < core.high)).double().mean((0, 1))
    wheels = (core.low == -1) & (core.high == 1)
    assert bool(wheels.any())
    assert torch.allclose(inside[wheels], torch.full_like(inside[wheels], 0.6827), atol=0.03)


def test_candidates_dropped_early_change_no_choice(deployer):
    """A candidate stops being scored once it cannot beat the best before it; the scores of the
    others and the choice are those of scoring every candidate in full, on the same noise."""
    from agents.candidates import evaluate_sequence, score_candidates
    from vecsim.inputs.sequence import load_sequence

    core = DeployerCore(deployer, load_scenario("speed"), 4, seed=5)
    slots, width = core.max_slots, len(core.low)
    pitch = load_sequence(Path(__file__).parents[1] / "configs" / "sequences" / "thrusters4.json", deployer)
    good = torch.zeros(slots, width, dtype=torch.float64)
    good[: len(pitch)] = torch.as_tensor(pitch.actions)
    null = torch.zeros(slots, width, dtype=torch.float64)
    noise = torch.rand(slots, width, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    random = core.low + (core.high - core.low) * noise
    candidates = [null, good, random, null.clone()]
    pruned = score_candidates(candidates, core, seed=9)
    full = [evaluate_sequence(c, core, seed=9) for c in candidates]
    assert pruned[0] == full[0] and pruned[1] == full[1]  # the first in full; the second beats it
    assert full[1]["eval_return"] > max(full[i]["eval_return"] for i in (0, 2, 3))
    assert pruned[2]["eval_return"] == -np.inf and pruned[3]["eval_return"] == -np.inf  # dropped early
    pick = lambda scores: max(range(4), key=lambda i: (scores[i]["eval_return"], -i))  # noqa: E731
    assert pick(pruned) == pick(full) == 1
