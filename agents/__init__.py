"""PPO on TorchRL for actuation-sequence optimisation."""
