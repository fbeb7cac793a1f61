"""Batched episodes of the deployer: the core, its labellers, the classifier calibrated on it."""
