"""The deployer environments: specs, reward arithmetic, episode rules, seeding, batching."""

import dataclasses

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from eval.bench.reference_env import ReferenceDeployerEnv
from vecsim.envs.gym import DeployerGymEnv
from vecsim.envs.torchrl import DeployerEnv
from vecsim.episodes.core import DeployerCore
from vecsim.inputs.action import ActionLayout, thruster_about
from vecsim.inputs.manifest import load_manifest
from vecsim.inputs.scenario import ScenarioError, load_scenario

DEPLOYER = load_manifest("deployer")
PITCH = np.zeros(ActionLayout.of(DEPLOYER).size)
PITCH[thruster_about(DEPLOYER, "+y")] = 1.0  # +pitch thruster at full duty


def scenario(**changes):
    """The speed scenario with some sections replaced, e.g. scenario(episode={"labelling": "paper"})."""
    base = load_scenario("speed")
    parts = {k: dataclasses.replace(getattr(base, k), **v) for k, v in changes.items()}
    return dataclasses.replace(base, **parts)


def core(num_envs=2, seed=0, **changes):
    c = DeployerCore(DEPLOYER, scenario(**changes), num_envs, seed=seed)
    c.reset()
    return c


def test_torchrl_specs_and_rollout():
    env = DeployerEnv(num_envs=3, seed=1)
    check_env_specs(env)
    td = env.rollout(3, break_when_any_done=False)
    assert td["next", "observation"][:, 0, 0].tolist() == [1.0, 1.0, 1.0]
    for key in ("f1", "thruster_cost", "wheel_cost", "reward"):
        assert td["next", key].shape == (3, 3, 1)


def test_gymnasium_checker_and_registration():
    env = gymnasium.make("Deployer-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (1,) and obs[0] == 0.0
    _, _, _, _, info = env.step(PITCH.astype(np.float32))
    assert set(info) >= {"f1", "thruster_cost", "wheel_cost"}


def test_reward_is_equation_11_of_its_terms():
    c = core(reward={"a0": 0.7, "a1": 1.3, "a2": 2.1, "a3": 0.9, "rate_limit_penalty": 0.0})
    action = torch.zeros(2, 13, dtype=torch.float64)
    action[0] = torch.as_tensor(PITCH)
    action[1, c.layout.wheels] = 1.0  # env 0: pitch thruster; env 1: all wheels at +Vs
    r = c.step(action)
    expected = -0.7 - 1.3 * r.thruster_cost - 2.1 * r.wheel_cost + 0.9 * r.f1
    torch.testing.assert_close(r.reward, expected, rtol=0, atol=1e-15)
    # one thruster of six firing the whole slot (less the valve lag): on-time fraction near 1/6
    assert r.thruster_cost[0] == pytest.approx(1 / 6, rel=1e-2) and r.wheel_cost[0] == 0.0
    assert r.thruster_cost[1] == 0.0 and 0.0 < r.wheel_cost[1] < 1.0


def test_horizon_labelling_terminates_on_success_and_at_the_slot_limit():
    c = core()  # the shipped scenarios' labelling
    assert c.scenario.episode.labelling == "horizon"
    r = c.step(torch.as_tensor(np.stack([PITCH, np.zeros(13)])))
    assert r.success.tolist() == [True, False] and r.terminated.tolist() == [True, False]
    c.reset(torch.tensor([True, False]))
    for _ in range(c.max_slots - 1):
        r = c.step(torch.zeros(2, 13))
    assert r.terminated.tolist() == [False, True] and not r.truncated.any()


def test_gym_labelling_success_terminates_and_the_slot_limit_truncates():
    c = core(episode={"labelling": "gym"})
    r = c.step(torch.as_tensor(np.stack([PITCH, np.zeros(13)])))
    assert r.success.tolist() == [True, False] and r.f1[0] == 1.0  # one pitch slot identifies
    assert r.terminated.tolist() == [True, False] and not r.truncated.any()
    with pytest.raises(RuntimeError, match=r"environments \[0\] ended: reset them first"):
        c.step(torch.zeros(2, 13))
    c.reset(torch.tensor([True, False]))
    for _ in range(c.max_slots - 1):
        r = c.step(torch.zeros(2, 13))
    assert r.truncated.tolist() == [False, True] and not r.terminated[1]


def test_paper_labelling_flips_success_and_slot_limit():
    c = core(episode={"labelling": "paper"})
    r = c.step(torch.as_tensor(np.stack([PITCH, np.zeros(13)])))
    assert r.success[0] and r.truncated.tolist() == [True, False] and not r.terminated.any()
    c.reset(torch.tensor([True, False]))
    for _ in range(c.max_slots - 1):
        r = c.step(torch.zeros(2, 13))
    assert r.terminated.tolist() == [False, True] and not r.truncated[1]


def test_rate_limit_terminates_with_its_penalty(deployer):
    tight = dataclasses.replace(
        deployer, simulation=dataclasses.replace(deployer.simulation, rate_limit=1e-3)
    )
    c = DeployerCore(tight, scenario(), 1, seed=0)
    c.reset()
    r = c.step(torch.as_tensor(PITCH[None]))  # 2.8e-3 rad/s after a pitch slot
    assert r.rate_exceeded[0] and r.terminated[0]
    expected = -1.0 - 0.1 * r.thruster_cost - 0.1 * r.wheel_cost + 0.5 * r.f1 - 10.0
    torch.testing.assert_close(r.reward, expected, rtol=0, atol=1e-15)


def test_null_action_stays_near_chance_and_thrusters_reach_one():
    c = core(num_envs=8, seed=2)
    f1 = [c.step(torch.zeros(8, 13)).f1 for _ in range(3)]
    assert torch.stack(f1).mean() < 0.75  # chance for 3 balanced classes is about 0.4-0.6
    # full pitch thrust: every environment identifies its configuration within three slots
    c = core(num_envs=8, seed=2)
    reached = torch.zeros(8, dtype=torch.bool)
    for _ in range(3):
        r = c.step(torch.as_tensor(np.tile(PITCH, (8, 1))))
        reached |= r.success
        c.reset(r.terminated | r.truncated)
    assert reached.all()


def test_same_seed_same_rollout_and_environments_are_independent():
    actions = [
        torch.rand(3, 13, generator=torch.Generator().manual_seed(k), dtype=torch.float64) for k in range(3)
    ]
    runs = []
    for _ in range(2):
        c = core(num_envs=3, seed=5)
        runs.append([c.step(a).reward for a in actions] + [c.response.clone()])
    for a, b in zip(runs[0], runs[1]):
        assert torch.equal(a, b)
    # changing environment 2's actions changes no other environment's response
    c = core(num_envs=3, seed=5)
    for a in actions:
        changed = a.clone()
        changed[2] = 0.0
        c.step(changed)
    assert torch.equal(c.response[:2], runs[0][-1][:2]) and not torch.equal(c.response[2], runs[0][-1][2])


def test_batched_step_equals_environments_stepped_alone():
    """Environment e of a batch draws the random numbers of the lone environment that starts the
    batch at e (``first_env``): it gives the same response and F1."""
    batch = core(num_envs=3, seed=4)
    action = torch.rand(3, 13, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
    r = batch.step(action)
    for e in range(3):
        alone = DeployerCore(DEPLOYER, scenario(), 1, seed=4, first_env=e)
        alone.reset()
        single = alone.step(action[e : e + 1])
        torch.testing.assert_close(alone.response[0], batch.response[e], rtol=1e-12, atol=1e-15)
        assert single.f1[0] == r.f1[e]


def test_partial_reset_through_torchrl():
    env = DeployerEnv(num_envs=2, seed=0)
    env.reset()
    td = env.step(TensorDict({"action": torch.zeros(2, 13)}, batch_size=[2]))
    assert td["next", "observation"].tolist() == [[1.0], [1.0]]
    out = env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    assert out["observation"][0].tolist() == [0.0]  # TorchRL defines only the reset entries
    assert env.core.slot.tolist() == [0, 1]  # environment 1 goes on where it was


def test_candidate_set_narrowed_to_one_deployment_event():
    c = core(episode={"stages": (1, 2)})
    assert c.n_configs == 2 and [cfg.name for cfg in c.configurations] == [
        "P1 deployed, P2 aboard",
        "P1 deployed, P2 deployed",
    ]
    assert c.step(torch.as_tensor(np.stack([PITCH, PITCH]))).f1.tolist() == [1.0, 1.0]


def test_reference_env_reproduces_the_batched_core():
    """The reference (tslearn) is the exact mode's peer: exact k-means in float64."""
    exact = scenario(classifier={"mode": "exact", "dtype": "float64"})
    ours, ref = DeployerGymEnv(scenario=exact, seed=3), ReferenceDeployerEnv(scenario=exact, seed=3)
    ours.reset(seed=3), ref.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(2):
        action = rng.uniform(ours.action_space.low, ours.action_space.high).astype(np.float32)
        a, b = ours.step(action), ref.step(action)
        scale = ref.core.response.abs().max()
        assert (ours.core.response - ref.core.response).abs().max() <= 1e-9 * scale
        assert a[4]["f1"] == b[4]["f1"] and a[1] == pytest.approx(b[1], rel=1e-9)


def test_bad_scenarios_and_actions_are_named(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario 'sprint'"):
        load_scenario("sprint")
    bad = tmp_path / "bad.toml"
    bad.write_text("[reward]\na0 = 1.0\na1 = 1.0\na2 = 1.0\na3 = 1.0\nspeed = 2\n")
    with pytest.raises(ScenarioError, match=r"unknown key reward\.speed"):
        load_scenario(bad)
    bad.write_text("[reward]\na0 = 1.0\na1 = 1.0\na2 = 1.0\n")
    with pytest.raises(ScenarioError, match=r"missing required key reward\.a3"):
        load_scenario(bad)
    bad.write_text('[reward]\na0 = 1.0\na1 = 1.0\na2 = 1.0\na3 = 1.0\n[episode]\nlabelling = "sb3"\n')
    with pytest.raises(ScenarioError, match="episode.labelling must be one of"):
        load_scenario(bad)
    c = core()
    with pytest.raises(ValueError, match=r"action must have shape \(2, 13\)"):
        c.step(torch.zeros(2, 12))
    with pytest.raises(ValueError, match="NaN"):
        c.step(torch.full((2, 13), float("nan")))
    with pytest.raises(Exception, match="episode.stages names stage 5"):
        core(episode={"stages": (0, 5)})


@pytest.mark.slow
def test_stable_baselines3_ppo_learns_without_error():
    from stable_baselines3 import PPO

    env = gymnasium.make("Deployer-v0")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))  # it updated
