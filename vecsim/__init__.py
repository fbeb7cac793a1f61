"""Batched deployer simulator, soft-DTW clustering and the environments built on them."""

import gymnasium

gymnasium.register(id="Deployer-v0", entry_point="vecsim.gym_env:DeployerGymEnv")
