"""``DeployerGymEnv``: one deployer environment as a ``gymnasium.Env`` (registered ``Deployer-v0``).

The paper's single-environment interface over the same core as the batched TorchRL environment
(``vecsim.envs.torchrl``), so Stable-Baselines3 can train on it too. Spaces: observation ``Box(0, max_slots,
(1,), float32)``, the slots taken; action ``Box`` of thruster duties [0, 1], wheel voltages and
magnetorquer dipoles [-1, 1]. ``info`` carries the reward terms (``f1``, ``thruster_cost``,
``wheel_cost``) and ``rate_exceeded`` / ``success``. Episode rules: ``vecsim.episodes.core``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from vecsim.episodes.core import DeployerCore
from vecsim.inputs.manifest import Manifest, load_manifest
from vecsim.inputs.scenario import Scenario, load_scenario


class DeployerGymEnv(gym.Env):
    """One deployer environment (module docstring); ``manifest`` and ``scenario`` are objects,
    files or shipped names; ``simulator`` and ``clusterer`` go to ``DeployerCore``."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        manifest: Manifest | str = "deployer",
        scenario: Scenario | str = "speed",
        seed: int = 0,
        simulator=None,
        clusterer=None,
    ):
        manifest, scenario = load_manifest(manifest), load_scenario(scenario)
        self.core = DeployerCore(
            manifest, scenario, num_envs=1, seed=seed, simulator=simulator, clusterer=clusterer
        )
        low, high = self.core.low.cpu(), self.core.high.cpu()
        self.observation_space = gym.spaces.Box(0.0, float(self.core.max_slots), shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(low.numpy().astype(np.float32), high.numpy().astype(np.float32))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed(seed)
        obs = self.core.reset()
        return obs.numpy().reshape(1).astype(np.float32), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(1, -1)
        r = self.core.step(torch.as_tensor(action))
        info = {
            "f1": float(r.f1[0]),
            "thruster_cost": float(r.thruster_cost[0]),
            "wheel_cost": float(r.wheel_cost[0]),
            "rate_exceeded": bool(r.rate_exceeded[0]),
            "success": bool(r.success[0]),
        }
        obs = r.observation.numpy().reshape(1).astype(np.float32)
        return obs, float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), info
