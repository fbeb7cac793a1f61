"""Open-loop actuation sequences from a policy, and their scores.

The observation is the slot index, so what the policy does is a fixed sequence: its mean actions
for slots 0..max_slots-1 (the deterministic sequence), and every episode it samples is another one.
After each update the trainer scores the deterministic sequence, the rollout's best episodes and a
few fresh draws from the policy (``candidate_sequences``) on the same evaluation environments and
keeps the best of them; the run hands it back as ``best_sequence.json`` (``identifying_sequence``).
"""

from __future__ import annotations

import numpy as np
import torch

from vecsim.episodes.core import DeployerCore
from vecsim.episodes.reward import best_slot_reward
from vecsim.inputs.sequence import Sequence


def policy_net(actor) -> torch.nn.Module:
    """observation -> (action mean, scale): the network inside the ``ProbabilisticActor``."""
    return actor.module[0].module


def policy_actions(actor_net, core: DeployerCore) -> torch.Tensor:
    """The deterministic policy's clipped mean actions (max_slots, A), float64, for slots 0, 1, ..."""
    low, high = core.low.cpu(), core.high.cpu()
    with torch.no_grad():
        slots = torch.arange(core.max_slots, dtype=torch.float32)[:, None]
        loc = actor_net(slots)[0].double()
    return loc.clamp(low, high)


def score_sequences(
    core: DeployerCore,
    sequences: np.ndarray,
    evals: int,
    beat: float | None = None,
    keep_returns: bool = False,
) -> tuple[np.ndarray, list[dict], int]:
    """Mean episode return (P,) of sequences (P, S, A) over ``evals`` environments each; per
    sequence the standard deviation of the return over its environments (0 for one), the mean
    end-of-episode F1, thruster on-time (s at full output) and wheel electrical energy (J) per
    spacecraft; and the environment steps the episodes took.

    ``beat``: stop as soon as no sequence can still end above that mean return (a live episode
    earns at most ``best_slot_reward`` in each of the 1 to all remaining slots it takes); the
    returns are then -inf and the details NaN. ``keep_returns``: the details hold each environment's
    return too (``returns``, (evals,)), for paired comparisons on the same environments."""
    n = len(sequences)
    if core.num_envs != n * evals:
        raise ValueError(f"core has {core.num_envs} environments, {n} x {evals} needed")
    core.reset()
    returns, f1 = np.zeros(n * evals), np.zeros(n * evals)
    on_time, energy = np.zeros(n * evals), np.zeros(n * evals)
    live = np.ones(n * evals, dtype=bool)
    steps = 0
    owner = np.repeat(np.arange(n), evals)
    per = lambda x: x.reshape(n, evals).mean(1)  # noqa: E731
    ceiling = best_slot_reward(core.scenario.reward)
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
        if beat is not None:  # a live episode takes 1 to all the slots left
            more = ceiling * (core.max_slots - slot - 1) if ceiling > 0 else ceiling
            if (per(returns) + per(live) * more <= beat).all():
                keys = ("return_sd", "f1", "thruster_on_time_s", "wheel_energy_j")
                return np.full(n, -np.inf), [dict.fromkeys(keys, np.nan)] * n, steps
    spread = returns.reshape(n, evals).std(1, ddof=1) if evals > 1 else np.zeros(n)
    details = [
        {"return_sd": d, "f1": a, "thruster_on_time_s": b, "wheel_energy_j": c}
        for d, a, b, c in zip(spread, per(f1), per(on_time), per(energy))
    ]
    if keep_returns:
        for detail, own in zip(details, returns.reshape(n, evals)):
            detail["returns"] = own.copy()
    return per(returns), details, steps


def evaluate_sequence(
    actions: torch.Tensor, core: DeployerCore, seed: int, beat: float | None = None
) -> dict:
    """The sequence ``actions`` (max_slots, A) scored by ``score_sequences`` on ``core``'s
    environments, re-seeded with ``seed`` first so that every call meets the same noise: the
    mean episode return (paper Eq. 11 and the episode rules), end-of-episode F1, slots, thruster
    on-time (s at full output) and wheel energy (J) per spacecraft, keyed as metrics.csv's
    ``eval_*`` columns. With ``beat``, a sequence that cannot end above it is dropped early: its
    return is then -inf."""
    core.seed(seed)
    ret, details, steps = score_sequences(core, actions.numpy()[None], core.num_envs, beat)
    return {
        "eval_return": float(ret[0]), "eval_f1": float(details[0]["f1"]), "eval_slots": steps / core.num_envs,
        "eval_thruster_on_time_s": float(details[0]["thruster_on_time_s"]),
        "eval_wheel_energy_j": float(details[0]["wheel_energy_j"]),
    }  # fmt: skip


def rollout_episodes(batch, low: torch.Tensor, high: torch.Tensor, count: int) -> list[torch.Tensor]:
    """The clipped actions (slots, A), float64, of the ``count`` episodes of highest return that
    began and ended inside the rollout ``batch`` (num_envs, n_steps), best first (the earlier in the
    batch on a tie). The buffer holds the Gaussian's unclipped samples; the environment fired them
    clipped to [``low``, ``high``]."""
    done = batch["next", "done"][..., 0]
    env, end = done.nonzero(as_tuple=True)
    slots = batch["next", "observation"][..., 0][env, end].round().long()  # slots the episode took
    start = end - slots + 1
    returns = batch["next", "episode_return"][..., 0][env, end].tolist()
    whole = [i for i in range(len(env)) if start[i] >= 0]
    chosen = sorted(whole, key=lambda i: (-returns[i], i))[:count]
    actions = batch["action"]
    return [actions[env[i], start[i] : end[i] + 1].double().clamp(low, high) for i in chosen]


def policy_draws(actor_net, core: DeployerCore, count: int, seed: int) -> list[torch.Tensor]:
    """``count`` whole sequences (max_slots, A), float64, sampled from the policy's Gaussian at every
    slot and clipped to the action box, as the environment fires them. They come from their own
    generator (``seed``), so drawing them leaves torch's stream, and so the training, unchanged."""
    low, high = core.low.cpu(), core.high.cpu()
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        loc, scale = actor_net(torch.arange(core.max_slots, dtype=torch.float32)[:, None])
        noise = torch.randn((count, *loc.shape), generator=generator, dtype=loc.dtype)
        draws = (loc + scale * noise).double()
    return list(draws.clamp(low, high))


def candidate_sequences(
    actor_net, batch, core: DeployerCore, count: int, draws: int = 0, seed: int = 0
) -> list[torch.Tensor]:
    """The sequences (max_slots, A) an update offers: first the deterministic one, then ``draws``
    fresh whole sequences from the policy (``policy_draws`` with ``seed``), typical of what it
    samples, then the rollout's ``count`` best whole episodes (``rollout_episodes``; fewer where the
    rollout holds fewer), the luckiest of thousands by their own return. Each episode is continued
    after its last slot by its own slots again, in turn (an evaluation environment may need more
    slots; the slots that identified once are the likeliest to identify again, where the
    deterministic sequence may identify nothing)."""
    mean = policy_actions(actor_net, core)
    fresh = policy_draws(actor_net, core, draws, seed) if draws else []
    episodes = rollout_episodes(batch, core.low.cpu(), core.high.cpu(), count) if count else []
    cycle = lambda e: e[torch.arange(core.max_slots) % len(e)]  # noqa: E731
    return [mean] + fresh + [cycle(e) for e in episodes]


def score_candidates(candidates: list[torch.Tensor], core: DeployerCore, seed: int) -> list[dict]:
    """``evaluate_sequence`` of each candidate on the same noise: the first (the deterministic
    sequence) in full, each later one only while it can still beat the best before it (else its
    return is -inf), which changes no choice of the best, the first on a tie."""
    scores = [evaluate_sequence(candidates[0], core, seed)]
    for actions in candidates[1:]:
        scores.append(evaluate_sequence(actions, core, seed, beat=max(s["eval_return"] for s in scores)))
    return scores


def candidate_name(index: int, draws: int) -> str:
    """What candidate ``index`` of ``candidate_sequences`` with ``draws`` policy draws is, in words."""
    if index == 0:
        return "the deterministic sequence"
    if index <= draws:
        return f"the policy's draw {index}"
    return f"the rollout's episode {index - draws} by return"


def identifying_sequence(actions: torch.Tensor, core: DeployerCore) -> tuple[Sequence, dict]:
    """The sequence ``actions`` (max_slots, A) cut where it identifies, and its score on ``core``'s
    fresh environments.

    The actions are fired at every evaluation environment, and the response is clustered after
    each slot. The sequence ends at the first slot where every environment identifies its
    configurations (mean F1 = 1), or else at the slot with the best mean F1. Returns the sequence
    and, at that slot, the mean F1, thruster on-time (s at full output) and wheel electrical energy
    (J) per spacecraft.
    """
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
