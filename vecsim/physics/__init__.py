"""The deployer's physics: actuators, noise, the dynamics of one step, rollouts, the simulate command."""
