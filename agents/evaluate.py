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


def policy_actions(actor_net, core: DeployerCore) -> torch.Tensor:
    """The deterministic policy's clipped mean actions (max_slots, A), float64, for slots 0, 1, ..."""
    low, high = core.low.cpu(), core.high.cpu()
    with torch.no_grad():
        slots = torch.arange(core.max_slots, dtype=torch.float32)[:, None]
        loc = actor_net(slots)[0].double()
    return torch.maximum(torch.minimum(loc, high), low)


def score_sequences(
    core: DeployerCore, sequences: np.ndarray, evals: int
) -> tuple[np.ndarray, list[dict], int]:
    """Mean episode return (P,) of sequences (P, S, A) over ``evals`` environments each; per
    sequence the mean end-of-episode F1, thruster on-time (s at full output) and wheel electrical
    energy (J) per spacecraft; and the environment steps the episodes took."""
    n = len(sequences)
    if core.num_envs != n * evals:
        raise ValueError(f"core has {core.num_envs} environments, {n} x {evals} needed")
    core.reset()
    returns, f1 = np.zeros(n * evals), np.zeros(n * evals)
    on_time, energy = np.zeros(n * evals), np.zeros(n * evals)
    live = np.ones(n * evals, dtype=bool)
    steps = 0
    owner = np.repeat(np.arange(n), evals)
    for slot in range(core.max_slots):
        r = core.step(torch.as_tensor(sequences[owner, slot]))
        steps += int(live.sum())
        returns[live] += r.reward.numpy()[live]
        on_time[live] += r.thruster_cost.numpy()[live] * core.thruster_norm
        energy[live] += r.wheel_cost.numpy()[live] * core.wheel_norm
        ended = (r.terminated | r.truncated).numpy()
        f1[live & ended] = r.f1.numpy()[live & ended]
        live &= ~ended
        core.reset(torch.as_tensor(ended))  # finished environments restart; their results no longer count
        if not live.any():
            break
    per = lambda x: x.reshape(n, evals).mean(1)  # noqa: E731
    details = [
        {"f1": a, "thruster_on_time_s": b, "wheel_energy_j": c}
        for a, b, c in zip(per(f1), per(on_time), per(energy))
    ]
    return per(returns), details, steps


def evaluate_policy(actor_net, core: DeployerCore, seed: int) -> dict:
    """The deterministic policy's sequence scored by ``score_sequences`` on ``core``'s
    environments, re-seeded with ``seed`` first so that every call meets the same noise: the
    mean episode return (paper Eq. 11 and the episode rules), end-of-episode F1, slots, thruster
    on-time (s at full output) and wheel energy (J) per spacecraft, keyed as metrics.csv's
    ``eval_*`` columns."""
    core.seed(seed)
    actions = policy_actions(actor_net, core).numpy()
    ret, details, steps = score_sequences(core, actions[None], core.num_envs)
    return {
        "eval_return": float(ret[0]), "eval_f1": float(details[0]["f1"]), "eval_slots": steps / core.num_envs,
        "eval_thruster_on_time_s": float(details[0]["thruster_on_time_s"]),
        "eval_wheel_energy_j": float(details[0]["wheel_energy_j"]),
    }  # fmt: skip


def deterministic_sequence(actor_net, core: DeployerCore) -> tuple[Sequence, dict]:
    """The deterministic policy's sequence and its score on ``core``'s fresh environments.

    ``actor_net`` maps slot indices (S, 1) to (action means (S, A), ...). The clipped means are
    fired at every evaluation environment, and the response is clustered after each slot. The
    sequence ends at the first slot where every environment identifies its configurations (mean
    F1 = 1), or else at the slot with the best mean F1. Returns the sequence and, at that slot,
    the mean F1, thruster on-time (s at full output) and wheel electrical energy (J) per spacecraft.
    """
    actions = policy_actions(actor_net, core)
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
