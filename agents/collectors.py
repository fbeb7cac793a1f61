"""TorchRL's collector over the batched environments: in this process, or in worker processes.

``--num-collectors N > 1`` splits the environments over N worker processes (TorchRL's
multi-process ``Collector``, synchronous, rollouts concatenated along the environment axis).
Worker k holds environments k E / N to (k + 1) E / N - 1, which draw the same noise as in one
process (``first_env``); its policy samples come from its own torch stream, seeded from
(seed, k). Those streams live in the workers, so a checkpoint cannot hold them: a resumed run
re-seeds the workers from (seed, update). The same seed and resume points give the same numbers,
but these differ from an uninterrupted run's.
"""

from __future__ import annotations

import functools

import torch
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

from agents.config import RunConfig
from vecsim.env import DeployerEnv


def worker_envs(
    manifest: str, scenario: str, num_envs: int, seed: int, first_env: int, device: str, sample_seed: int
) -> DeployerEnv:
    """One collector worker's environments; runs in the worker, where it also seeds the torch
    stream that the worker's policy samples from."""
    torch.manual_seed(sample_seed)
    return DeployerEnv(num_envs, manifest, scenario, seed=seed, device=device, first_env=first_env)


def make_collector(config: RunConfig, env: DeployerEnv, actor, total_frames: int, update: int) -> Collector:
    """TorchRL's collector of ``total_frames`` frames in rollouts of ``config.frames_per_update``:
    in this process over ``env`` for one collector, else synchronous worker processes, each over
    its share of the environments, seeded from (seed, update) (module docstring). Every rollout
    starts from freshly reset environments."""
    n = config.num_collectors
    common = dict(frames_per_batch=config.frames_per_update, total_frames=total_frames,
                  reset_at_each_iter=True, device=config.device)  # fmt: skip
    if n == 1:
        return Collector(env, actor, auto_register_policy_transforms=False, **common)
    seed, per = config.seed + 1_000_003 * update, config.num_envs // n
    makers = [
        functools.partial(worker_envs, config.manifest, config.scenario, per, seed, k * per, config.device,
                          seed * 1009 + k)
        for k in range(n)
    ]  # fmt: skip
    threads = torch.get_num_threads()
    # atomic: workers copy the weights when told (after each update), never a half-updated network
    sync = {"policy": SharedMemWeightSyncScheme(atomic=True)}
    return Collector(makers, actor, num_collectors=n, sync=True, cat_results=0, num_threads=threads,
                     num_sub_threads=max(1, threads // n), weight_sync_schemes=sync, **common)  # fmt: skip
