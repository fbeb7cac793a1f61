"""The deterministic policy as an open-loop actuation sequence, and its score.

The observation is the slot index, so the policy's mean actions for slots 0..max_slots-1 are a
fixed sequence: the one a trained run hands back (``best_sequence.json``).
"""

from __future__ import annotations

import numpy as np
import torch

from vecsim.core import DeployerCore
from vecsim.sequence import Sequence


def policy_net(actor) -> torch.nn.Module:
    """observation -> (action mean, scale): the network inside the ``ProbabilisticActor``."""
    return actor.module[0].module


def deterministic_sequence(actor_net, core: DeployerCore) -> tuple[Sequence, dict]:
    """The deterministic policy's sequence and its score on ``core``'s fresh environments.

    ``actor_net`` maps slot indices (S, 1) to (action means (S, A), ...). The clipped means are
    fired at every evaluation environment, and the response is clustered after each slot. The
    sequence ends at the first slot where every environment identifies its configurations (mean
    F1 = 1), or else at the slot with the best mean F1. Returns the sequence and, at that slot,
    the mean F1, thruster on-time (s at full output) and wheel electrical energy (J) per spacecraft.
    """
    low, high = core.low.cpu(), core.high.cpu()
    with torch.no_grad():
        slots = torch.arange(core.max_slots, dtype=torch.float32)[:, None]
        loc = actor_net(slots)[0].double()
    actions = torch.maximum(torch.minimum(loc, high), low)
    core.reset()
    f1, on_time, energy = [], [0.0], [0.0]
    for action in actions:
        _, thr, whl = core.advance(action.expand(core.num_envs, -1))
        f1.append(float(np.mean(core.classify())))
        on_time.append(on_time[-1] + float(thr.sum(-1).mean()))
        energy.append(energy[-1] + float(whl.abs().sum(-1).mean()))
        if f1[-1] >= 1.0 - 1e-12:
            break
    best = len(f1) if f1[-1] >= 1.0 - 1e-12 else int(np.argmax(f1)) + 1
    durations = np.full(best, core.manifest.simulation.slot_duration)
    sequence = Sequence(actions=actions[:best].numpy(), durations=durations)
    return sequence, {"f1": f1[best - 1], "thruster_on_time_s": on_time[best], "wheel_energy_j": energy[best]}
