"""TorchRL's collector over the batched environments: in this process, or in worker processes.

``--num-collectors N > 1`` splits the environments over N worker processes (TorchRL's
multi-process ``Collector``, synchronous, rollouts concatenated along the environment axis), each
with ``--threads`` torch threads. Worker k holds environments k E / N to (k + 1) E / N - 1.

Episodes carry over from one rollout to the next (``reset_at_each_iter=False``, as
Stable-Baselines3's do), so a checkpoint between rollouts must hold the running episodes: every
environment's ``DeployerCore.snapshot`` (state, response so far, clusterer, random streams) and
the torch stream its actions are sampled from. ``InFlight`` reads them. In this process they are
the environments' own; a worker mirrors its environments and its torch stream into shared memory
after every step and reset, and the trainer reads the mirror between rollouts, when synchronous
workers wait. A resumed run hands them back (``make_collector(..., resume=...)``): each worker's
environments keep them at the collector's first reset, so it continues with the same numbers as a
run never interrupted.

Seeding: environment e draws from streams seeded from (seed, e), wherever it runs; worker k seeds
its torch stream from (seed, its first environment). The numbers of ``--num-collectors 1`` and N
differ, as the actions of N workers come from N streams. The mirror holds a worker's CPU torch
stream: with ``--device cuda`` and workers, a resumed run's actions come from fresh GPU streams.
"""

from __future__ import annotations

import functools

import torch
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

from agents.config import RunConfig
from vecsim.env import DeployerEnv


class WorkerEnv(DeployerEnv):
    """A collector worker's environments (module docstring). ``mirror``: shared-memory tensors
    shaped as ``core.snapshot()`` plus ``torch_rng``, overwritten after every step and reset;
    ``resume``: such tensors to carry on from; ``torch_seed``: this worker's torch stream when
    not resuming."""

    def __init__(self, *args, mirror: dict, torch_seed: int, resume: dict | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.mirror, self._torch_rng = mirror, None
        if resume is None:
            torch.manual_seed(torch_seed)
        else:
            self.restore({k: v for k, v in resume.items() if k != "torch_rng"})
            self._torch_rng = resume["torch_rng"]  # set at the collector's first reset

    def _reset(self, tensordict=None, **kwargs):
        out = super()._reset(tensordict, **kwargs)
        if self._torch_rng is not None:
            torch.set_rng_state(self._torch_rng)
            self._torch_rng = None
        self._write_mirror()
        return out

    def _step(self, tensordict):
        out = super()._step(tensordict)
        self._write_mirror()
        return out

    def _write_mirror(self) -> None:
        for name, value in self.core.snapshot().items():
            self.mirror[name].copy_(value)
        self.mirror["torch_rng"].copy_(torch.get_rng_state())


class InFlight:
    """The running episodes of the collector's environments, between rollouts (module docstring):
    ``read()`` gives ``{"episodes": snapshot of all E environments, "worker_torch_rng": one torch
    state per worker ([] in this process)}``."""

    def __init__(self, env: DeployerEnv, mirrors: list[dict] | None = None):
        self.env, self.mirrors = env, mirrors

    @staticmethod
    def check(in_flight, env: DeployerEnv, config: RunConfig) -> None:
        """ValueError, naming the entry, unless ``in_flight`` is what ``read`` returns for
        ``config``'s environments and collectors (``env``: this process's environments)."""
        if not isinstance(in_flight, dict) or not {"episodes", "worker_torch_rng"} <= in_flight.keys():
            raise ValueError("no episodes and worker streams")
        layout, episodes = env.core.snapshot(), in_flight["episodes"]
        if not isinstance(episodes, dict) or set(episodes) != set(layout):
            raise ValueError(
                f"episode entries {sorted(episodes) if isinstance(episodes, dict) else episodes}"
            )
        for name, like in layout.items():
            value = episodes[name]
            want = (config.num_envs,) + tuple(like.shape[1:])
            if not isinstance(value, torch.Tensor) or value.dtype != like.dtype or tuple(value.shape) != want:
                raise ValueError(f"{name} is not a {like.dtype} tensor of shape {want}")
        workers = in_flight["worker_torch_rng"]
        wanted = 0 if config.num_collectors == 1 else config.num_collectors
        like = torch.get_rng_state()
        if (
            not isinstance(workers, list) or len(workers) != wanted
            or not all(isinstance(w, torch.Tensor) and w.dtype == like.dtype and w.shape == like.shape
                       for w in workers)
        ):  # fmt: skip
            raise ValueError(f"worker_torch_rng holds {workers!r:.60}, expected {wanted} torch states")

    def read(self) -> dict:
        if self.mirrors is None:
            return {
                "episodes": {k: v.clone() for k, v in self.env.core.snapshot().items()},
                "worker_torch_rng": [],
            }
        names = [k for k in self.mirrors[0] if k != "torch_rng"]
        return {
            "episodes": {k: torch.cat([m[k] for m in self.mirrors]) for k in names},
            "worker_torch_rng": [m["torch_rng"].clone() for m in self.mirrors],
        }


def make_collector(
    config: RunConfig, env: DeployerEnv, actor, total_frames: int, resume: dict | None = None
) -> tuple[Collector, InFlight]:
    """TorchRL's collector of ``total_frames`` frames in rollouts of ``config.frames_per_update``:
    in this process over ``env`` for one collector, else synchronous worker processes, each over
    its share of the environments (module docstring), counting their steps into
    ``env.step_counter``; and what reads its running episodes. ``resume``: what ``InFlight.read``
    returned, to carry on from."""
    n = config.num_collectors
    common = dict(frames_per_batch=config.frames_per_update, total_frames=total_frames,
                  reset_at_each_iter=False, device=config.device)  # fmt: skip
    if n == 1:
        if resume is not None:
            env.restore(resume["episodes"])
        return Collector(env, actor, auto_register_policy_transforms=False, **common), InFlight(env)
    per = config.num_envs // n
    layout = env.core.snapshot()  # the shapes of one environment's entries

    def mirror() -> dict:
        tensors = {k: torch.zeros((per,) + v.shape[1:], dtype=v.dtype) for k, v in layout.items()}
        tensors["torch_rng"] = torch.zeros_like(torch.get_rng_state())
        return {k: v.share_memory_() for k, v in tensors.items()}

    mirrors = [mirror() for _ in range(n)]
    makers = [
        functools.partial(
            worker_envs, config.manifest, config.scenario, per, k * per, config.device, config.seed
        )
        for k in range(n)
    ]
    kwargs = []
    for k, shared in enumerate(mirrors):
        part = None
        if resume is not None:
            part = {name: v[k * per : (k + 1) * per].clone() for name, v in resume["episodes"].items()}
            part["torch_rng"] = resume["worker_torch_rng"][k]
        kwargs.append({"step_counter": env.step_counter, "mirror": shared, "resume": part})
    # atomic: workers copy the weights when told (after each update), never a half-updated network
    sync = {"policy": SharedMemWeightSyncScheme(atomic=True)}
    collector = Collector(
        makers, actor, num_collectors=n, sync=True, cat_results=0, num_threads=config.threads,
        num_sub_threads=config.threads, weight_sync_schemes=sync, create_env_kwargs=kwargs, **common,
    )  # fmt: skip
    return collector, InFlight(env, mirrors)


def worker_envs(
    manifest: str,
    scenario: str,
    num_envs: int,
    first_env: int,
    device: str,
    seed: int,
    step_counter: torch.Tensor,
    mirror: dict,
    resume: dict | None,
) -> WorkerEnv:
    """One collector worker's environments; each step adds to ``step_counter``, shared with the
    trainer, and overwrites ``mirror`` (they travel as keyword arguments of the worker process,
    which keeps their shared memory; TorchRL pickles the maker itself by value)."""
    return WorkerEnv(
        num_envs, manifest, scenario, seed=seed, device=device, first_env=first_env,
        step_counter=step_counter, mirror=mirror, torch_seed=seed * 1009 + first_env, resume=resume,
    )  # fmt: skip
