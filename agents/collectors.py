"""TorchRL's collector over the batched environments: in this process, or in worker processes.

``--num-collectors N > 1`` splits the environments over N worker processes (TorchRL's
multi-process ``Collector``, synchronous, rollouts concatenated along the environment axis), each
with ``--threads`` torch threads. Worker k holds environments k E / N to (k + 1) E / N - 1.

Seeding with workers: the workers' random streams live in their processes, where a checkpoint
cannot reach them, so every rollout is seeded instead. Before rollout u the trainer calls
``seed_rollout``: every worker re-seeds its environments from ``rollout_seed(seed, u)`` (the
streams of environment e are those of environment e of one process seeded so) and its torch
stream, from which its policy samples, from (that seed, its first environment). A resumed run
therefore continues with the same numbers as one never interrupted. They differ from the numbers
of ``--num-collectors 1``, whose streams run on from rollout to rollout (and are checkpointed).
"""

from __future__ import annotations

import functools

import torch
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

from agents.config import RunConfig
from vecsim.env import DeployerEnv


class WorkerEnv(DeployerEnv):
    """A collector worker's environments; seeding them also seeds the worker's torch stream.

    TorchRL's worker answers a seed by seeding the environment and then ``torch.manual_seed``
    with the same seed in every worker, so the worker's own stream is seeded at the next reset
    (``set_seed`` ends with one), from (seed, first environment)."""

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        self._torch_seed = (0 if seed is None else int(seed)) * 1009 + self.core.first_env

    def _reset(self, tensordict=None, **kwargs):
        if getattr(self, "_torch_seed", None) is not None:
            torch.manual_seed(self._torch_seed)
            self._torch_seed = None  # once per seeding: partial resets inside a rollout draw on
        return super()._reset(tensordict, **kwargs)


def rollout_seed(seed: int, update: int) -> int:
    """The seed of the rollout that starts after ``update`` updates (module docstring), within
    numpy's 32-bit range."""
    return (seed + 1_000_003 * update) % 2**32


def seed_rollout(collector: Collector, config: RunConfig, update: int) -> None:
    """Seed every worker for the rollout after ``update`` updates (workers only)."""
    collector.set_seed(rollout_seed(config.seed, update), static_seed=True)


def worker_envs(
    manifest: str, scenario: str, num_envs: int, first_env: int, device: str, step_counter: torch.Tensor
) -> WorkerEnv:
    """One collector worker's environments (seeded before each rollout by ``seed_rollout``); each
    step adds to ``step_counter``, shared with the trainer (it travels as a keyword argument of the
    worker process, which keeps its shared memory; TorchRL pickles the maker itself by value)."""
    return WorkerEnv(
        num_envs, manifest, scenario, seed=0, device=device, first_env=first_env, step_counter=step_counter
    )


def make_collector(config: RunConfig, env: DeployerEnv, actor, total_frames: int) -> Collector:
    """TorchRL's collector of ``total_frames`` frames in rollouts of ``config.frames_per_update``:
    in this process over ``env`` for one collector, else synchronous worker processes, each over
    its share of the environments (module docstring), counting their steps into
    ``env.step_counter``. Every rollout starts from freshly reset environments."""
    n = config.num_collectors
    common = dict(frames_per_batch=config.frames_per_update, total_frames=total_frames,
                  reset_at_each_iter=True, device=config.device)  # fmt: skip
    if n == 1:
        return Collector(env, actor, auto_register_policy_transforms=False, **common)
    per = config.num_envs // n
    makers = [
        functools.partial(worker_envs, config.manifest, config.scenario, per, k * per, config.device)
        for k in range(n)
    ]
    counters = [{"step_counter": env.step_counter} for _ in range(n)]
    # atomic: workers copy the weights when told (after each update), never a half-updated network
    sync = {"policy": SharedMemWeightSyncScheme(atomic=True)}
    return Collector(makers, actor, num_collectors=n, sync=True, cat_results=0, num_threads=config.threads,
                     num_sub_threads=config.threads, weight_sync_schemes=sync, create_env_kwargs=counters,
                     **common)  # fmt: skip
