"""Paper Eq. 11, the reward of one slot, in one place:

    r = -a0 C_t - a1 C_GT - a2 C_RW + a3 F1  (- rate_limit_penalty where the rate limit is exceeded)

``C_t`` = 1 for every slot taken; ``C_GT`` the thrusters' on-time at full output over the slot, as a
fraction of every thruster firing the whole slot (in [0, 1]); ``C_RW`` the wheels' electrical energy
``|integral V i dt|`` over the slot, as a fraction of every wheel at stall power (supply voltage
squared over resistance) for the whole slot; ``F1`` the macro F1 of the clusters under their best
map to the configurations. The costs are means over an environment's spacecraft. The weights are the
scenario's ``[reward]`` (``vecsim.inputs.scenario.Reward``).
"""

from __future__ import annotations

import torch

from vecsim.inputs.manifest import Manifest
from vecsim.inputs.scenario import Reward


def cost_normalisers(manifest: Manifest) -> tuple[float, float]:
    """The denominators of ``C_GT`` (s: every thruster at full output for a slot) and ``C_RW``
    (J: every wheel at stall power for a slot)."""
    sim, wheels = manifest.simulation, manifest.wheels
    thruster_s = manifest.n_thrusters * sim.slot_duration
    wheel_j = manifest.n_wheels * wheels.supply_voltage**2 / wheels.resistance * sim.slot_duration
    return thruster_s, wheel_j


def slot_reward(
    reward: Reward,
    thruster_cost: torch.Tensor,
    wheel_cost: torch.Tensor,
    f1: torch.Tensor,
    rate_exceeded: torch.Tensor,
) -> torch.Tensor:
    """Eq. 11 for a batch of slots (every argument (B,); ``rate_exceeded`` bool)."""
    r = -reward.a0 - reward.a1 * thruster_cost - reward.a2 * wheel_cost + reward.a3 * f1
    return r - reward.rate_limit_penalty * rate_exceeded.double()


def best_slot_reward(reward: Reward) -> float:
    """The most one slot can earn: -a0 + a3, at F1 = 1 with no actuation (the scenario refuses
    negative weights, so no slot earns more)."""
    return -reward.a0 + reward.a3
