"""PPO parts against Stable-Baselines3 and hand computations; learning; kill and resume."""

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import RolloutBuffer
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from agents.checkpoint import CHECKPOINT_FORMAT, CheckpointError, load_checkpoint
from agents.collectors import make_collector
from agents.config import PPOConfig, make_run_config
from agents.metrics import episode_stats, read_metrics, update_line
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
from vecsim.episodes.core import DeployerCore
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import load_scenario

CFG = PPOConfig()


def rollout_with_episode_ends(n_envs=2, steps=7, seed=0):
    """A hand-made rollout: env 0 is truncated at t=2 and terminated at t=5, env 1 never ends."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 10, (n_envs, steps, 1), generator=g).float()
    next_obs = torch.randint(0, 10, (n_envs, steps, 1), generator=g).float()
    reward = torch.randn(n_envs, steps, 1, generator=g)
    terminated = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    truncated = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    truncated[0, 2], terminated[0, 5] = True, True
    done = terminated | truncated
    for t in range(1, steps):  # within an episode the next observation is the next step's observation
        keep = ~done[:, t - 1, 0]
        obs[keep, t] = next_obs[keep, t - 1]
    return TensorDict(
        {"observation": obs, "next": {"observation": next_obs, "reward": reward, "done": done,
                                      "terminated": terminated, "truncated": truncated}},
        batch_size=[n_envs, steps],
    )  # fmt: skip


def test_gae_and_returns_equal_sb3_including_truncation():
    torch.manual_seed(0)
    critic = make_critic(1, CFG)
    td = rollout_with_episode_ends()
    with torch.no_grad():
        make_advantage(critic, CFG)(td)
        values = critic(td.clone())["state_value"][..., 0]
        next_values = critic(td["next"].clone())["state_value"][..., 0]
    n_envs, steps = td.shape
    space = gymnasium.spaces.Box(-1, 1, (1,))
    sb3 = RolloutBuffer(steps, space, space, gae_lambda=CFG.gae_lambda, gamma=CFG.gamma, n_envs=n_envs)
    done = td["next", "done"][..., 0]
    for t in range(steps):
        reward = td["next", "reward"][:, t, 0].clone()
        # SB3's collect_rollouts bootstraps a truncated episode by adding gamma V(terminal obs)
        reward += CFG.gamma * next_values[:, t] * td["next", "truncated"][:, t, 0]
        start = done[:, t - 1].numpy() if t > 0 else np.zeros(n_envs, dtype=bool)
        sb3.add(
            np.zeros((n_envs, 1)),
            np.zeros((n_envs, 1)),
            reward.numpy(),
            start,
            values[:, t],
            torch.zeros(n_envs),
        )
    sb3.compute_returns_and_advantage(last_values=next_values[:, -1], dones=done[:, -1].numpy())
    np.testing.assert_allclose(td["advantage"][..., 0].numpy(), sb3.advantages.T, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(td["value_target"][..., 0].numpy(), sb3.returns.T, rtol=1e-5, atol=1e-6)


def one_episode(labelling: str, steps=4, seed=0):
    """A single episode of ``steps`` slots that reaches the slot limit, labelled as ``labelling``
    labels it there (DeployerCore: horizon terminates, gym truncates)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.arange(steps, dtype=torch.float32)[None, :, None]
    last = torch.zeros(1, steps, 1, dtype=torch.bool)
    last[0, -1] = True
    no = torch.zeros_like(last)
    terminated, truncated = (last, no) if labelling == "horizon" else (no, last)
    return TensorDict(
        {"observation": obs, "next": {"observation": obs + 1, "reward": torch.randn(1, steps, 1, generator=g),
                                      "done": last, "terminated": terminated, "truncated": truncated}},
        batch_size=[1, steps],
    )  # fmt: skip


@pytest.mark.parametrize("labelling", ["horizon", "gym"])
def test_value_target_at_the_slot_limit_bootstraps_only_when_truncated(labelling):
    torch.manual_seed(0)
    critic = make_critic(1, CFG)
    td = one_episode(labelling)
    with torch.no_grad():
        make_advantage(critic, CFG)(td)
        v = critic(td.clone())["state_value"][0, :, 0]
        v_next = critic(td["next"].clone())["state_value"][0, :, 0]
    r = td["next", "reward"][0, :, 0]
    bootstrap = CFG.gamma * v_next[-1] if labelling == "gym" else 0.0  # V(max_slots) only under gym
    adv, gae = torch.zeros_like(r), 0.0
    for t in reversed(range(len(r))):  # GAE by hand: delta_t = r_t + gamma V(s_t+1) - V(s_t)
        delta = r[t] + (bootstrap if t == len(r) - 1 else CFG.gamma * v[t + 1]) - v[t]
        gae = delta + (CFG.gamma * CFG.gae_lambda * gae if t < len(r) - 1 else 0.0)
        adv[t] = gae
    torch.testing.assert_close(td["advantage"][0, :, 0], adv, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(td["value_target"][0, -1, 0], r[-1] + bootstrap, rtol=1e-5, atol=1e-6)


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


@pytest.mark.parametrize("bound", [0.7, None])
def test_log_std_stays_under_its_soft_bound(bound):
    """A huge entropy bonus drives the log-std up: to just under the bound, or, unbounded (SB3's
    parameterisation, sigma = exp(theta)), past it."""
    torch.manual_seed(0)
    config = dataclasses.replace(CFG, ent_coef=100.0, log_std_max=bound)
    actor, critic = make_actor(1, 13, config), make_critic(1, config)
    loss, optimizer = make_loss(actor, critic, config), None
    optimizer = torch.optim.Adam(loss.parameters(), lr=0.05)
    scale = actor.module[0].module[1]
    assert torch.allclose(scale.log_std(), torch.zeros(13), atol=1e-6)  # starts at log_std_init
    n = 64
    td = TensorDict({"observation": torch.randint(0, 10, (n, 1)).float()}, batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"], td["value_target"] = torch.randn(n, 1), torch.randn(n, 1)
    for _ in range(300):
        terms = loss(td.clone())
        optimizer.zero_grad()
        (terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]).backward()
        optimizer.step()
    log_std = scale.log_std().detach()
    if bound is None:
        torch.testing.assert_close(log_std, scale.theta.detach())
        assert (log_std > 2.0).all()
    else:
        assert (log_std <= bound).all() and (log_std > bound - 0.1).all()


def test_loss_terms_equal_a_hand_computation():
    torch.manual_seed(1)
    actor, critic = make_actor(1, 13, CFG), make_critic(1, CFG)
    loss = make_loss(actor, critic, CFG)
    n = 32
    td = TensorDict({"observation": torch.randint(0, 10, (n, 1)).float()}, batch_size=[n])
    with torch.no_grad():
        actor(td)  # samples action and its log-prob under the old policy
    td["advantage"] = torch.randn(n, 1) * 3 + 1
    td["value_target"] = torch.randn(n, 1)
    with torch.no_grad():  # move the policy so that ratios leave the clip range
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    terms = loss(td.clone())
    with torch.no_grad():
        dist = actor.get_dist(td.clone())
        ratio = torch.exp(dist.log_prob(td["action"]) - td["action_log_prob"])
        adv = td["advantage"][:, 0]
        adv = (adv - adv.mean()) / adv.std()  # per minibatch, as SB3 (it adds 1e-8; TorchRL clamps)
        objective = -torch.min(ratio * adv, ratio.clamp(1 - CFG.clip_range, 1 + CFG.clip_range) * adv).mean()
        value = critic(td.clone())["state_value"]
        critic_loss = CFG.vf_coef * ((td["value_target"] - value) ** 2).mean()
        entropy = -CFG.ent_coef * dist.entropy().mean()
    assert ((ratio < 1 - CFG.clip_range) | (ratio > 1 + CFG.clip_range)).any()  # clipping is exercised
    terms = terms.detach()
    assert float(terms["loss_objective"]) == pytest.approx(float(objective), rel=1e-5)
    assert float(terms["loss_critic"]) == pytest.approx(float(critic_loss), rel=1e-5)
    assert float(terms["loss_entropy"]) == pytest.approx(float(entropy), rel=1e-5)


def test_initialisation_matches_sb3():
    torch.manual_seed(0)
    actor = make_actor(1, 13, CFG)
    td = actor(TensorDict({"observation": torch.zeros(5, 1)}, batch_size=[5]))
    assert torch.allclose(td["scale"], torch.ones(5, 13))  # log-std 0
    head = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    assert head.weight.abs().max() < 0.05 and not head.bias.any()  # orthogonal, gain 0.01


def test_stored_actions_unclipped_and_applied_actions_clipped(deployer):
    torch.manual_seed(3)
    env = DeployerEnv(num_envs=4, seed=0)
    actor = make_actor(1, 13, CFG)
    with set_exploration_type(ExplorationType.RANDOM):  # as the collector samples
        td = env.rollout(2, actor, break_when_any_done=False)
    actions = td["action"]
    low, high = env.action_spec.space.low[:, None], env.action_spec.space.high[:, None]
    assert (actions < low).any() and (actions > high).any()
    # what the spacecraft got: a duty of 7 costs what a duty of 1 costs
    costs = []
    for duty in (7.0, 1.0):
        core = DeployerCore(deployer, load_scenario("speed"), 1, seed=0)
        core.reset()
        action = torch.zeros(1, 13, dtype=torch.float64)
        action[0, 1] = duty
        costs.append(core.step(action).thruster_cost)
    assert torch.equal(costs[0], costs[1])


def small_problem():
    manifest = load_manifest("deployer")
    manifest = dataclasses.replace(manifest, simulation=dataclasses.replace(manifest.simulation, max_slots=2))
    scenario = load_scenario("speed")
    scenario = dataclasses.replace(
        scenario, classifier=dataclasses.replace(scenario.classifier, realisations=3)
    )
    return manifest, scenario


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


def test_an_update_line_says_the_time_to_go_in_a_readable_unit():
    row = {"update": 3, "frames": 98304, "episodes": 3269, "mean_episode_reward": -9.2, "mean_final_f1": 0.75,
           "success_rate": 0.025, "mean_thruster_cost": 0.117, "candidate_return": -6.14}  # fmt: skip
    line = update_line(row, 45, 3, -6.14, 526.4, 12.2)
    assert line == (
        "update 3/45: 98,304 frames, 3,269 episodes, reward -9.200, final F1 0.750, success 0.025, thruster "
        "cost 0.117; best candidate -6.140 (the run's best -6.140, update 3); 526 s, about 12 s to go"
    )
    assert line_end(update_line(row, 45, 3, -6.14, 526.4, 600.0)) == "about 10 min to go"
    assert line_end(update_line(row, 45, 3, -6.14, 526.4, 42 * 526.4)) == "about 6.1 h to go"
    assert update_line({**row, "update": 45}, 45, 3, -6.14, 526.4, 0.0).endswith("; 526 s")


def line_end(line: str) -> str:
    return line.rsplit(", ", 1)[1]


def tiny_args(out: Path, extra=()):
    return training_flags(out, *extra, total_frames=24, n_epochs=2, eval_envs=2)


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


def test_a_scenario_can_unbound_the_log_std(tmp_path):
    speed = (Path(__file__).parents[1] / "configs" / "scenarios" / "speed.toml").read_text()
    (tmp_path / "wide.toml").write_text(
        speed.replace("total_frames = 20000", 'total_frames = 20000\nlog_std_max = "none"')
    )
    assert (
        resolve_config(build_parser().parse_args(["--scenario", str(tmp_path / "wide.toml")])).ppo.log_std_max
        is None
    )
    assert resolve_config(build_parser().parse_args([])).ppo.log_std_max == 1.5
    with pytest.raises(ValueError, match="ppo.n_epochs must be int, got 'none'"):
        (tmp_path / "bad.toml").write_text(
            speed.replace("total_frames = 20000", 'total_frames = 20000\nn_epochs = "none"')
        )
        resolve_config(build_parser().parse_args(["--scenario", str(tmp_path / "bad.toml")]))


def test_a_total_that_is_not_whole_rollouts_is_said():
    from agents.train import rollout_note

    config = resolve_config(build_parser().parse_args(["--num-envs", "16"]))  # speed: 20,000 frames
    assert rollout_note(config, "the scenario's ppo.total_frames") == (
        "note: the scenario's ppo.total_frames 20,000 is less than one rollout (2048 steps x 16 "
        "environments = 32,768 frames): the run trains 1 update, 32,768 frames"
    )
    whole = resolve_config(build_parser().parse_args(["--num-envs", "16", "--total-frames", "65536"]))
    assert rollout_note(whole, "--total-frames") is None


def test_cli_help_and_bad_flags(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--n-steps", "--ent-coef", "--resume", "--num-collectors", "--checkpoint-every"):
        assert flag in text
    assert main(["--num-envs", "0", "--no-progress"]) == 2
    assert "--num-envs must be >= 1" in capsys.readouterr().err
    assert main(["--scenario", "sprint"]) == 2
    assert "unknown scenario 'sprint'" in capsys.readouterr().err
