"""The TorchRL and gymnasium environments over the core. Importing this package registers the
gymnasium environment ``Deployer-v0``; nothing below it imports gymnasium or TorchRL."""

import gymnasium

gymnasium.register(id="Deployer-v0", entry_point="vecsim.envs.gym:DeployerGymEnv")
