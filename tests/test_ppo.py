"""agents.ppo: the PPO parts against Stable-Baselines3 and hand computations."""

import dataclasses

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import RolloutBuffer
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from agents.config import PPOConfig
from agents.ppo import make_actor, make_advantage, make_critic, make_loss
from vecsim.envs.torchrl import DeployerEnv
from vecsim.episodes.core import DeployerCore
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
