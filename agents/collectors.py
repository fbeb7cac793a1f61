"""TorchRL's collector over the batched environments: in this process, in worker processes, or
in workers on other hosts.

``--num-collectors N > 1`` splits the environments over N worker processes (TorchRL's
multi-process ``Collector``, synchronous, rollouts concatenated along the environment axis), each
with ``--threads`` torch threads. Worker k holds environments k E / N to (k + 1) E / N - 1.
``--collector-backend distributed`` splits them the same way over N workers of TorchRL's
``DistributedCollector``, on this host or others (``agents.distributed``).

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
A checkpoint without running episodes (the distributed backend's) resumes with new episodes, from
streams seeded with ``fresh_seed``.
"""

from __future__ import annotations

import functools

import torch
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

from agents.config import RunConfig
from agents.distributed import Distributed, make_distributed_collector
from vecsim.envs.torchrl import DeployerEnv
from vecsim.inputs.manifest import Manifest, load_manifest
from vecsim.inputs.scenario import Scenario, load_scenario


class WorkerEnv(DeployerEnv):
    """A collector worker's environments (module docstring). ``mirror``: shared-memory tensors
    shaped as ``core.snapshot()`` plus ``torch_rng``, overwritten after every step and reset (None:
    a worker on another host, not mirrored); ``resume``: such tensors to carry on from;
    ``torch_seed``: this worker's torch stream when not resuming; ``threads``: torch threads to
    set in this process (None: the collector sets them)."""

    def __init__(self, *args, mirror: dict | None, torch_seed: int, resume: dict | None = None,
                 threads: int | None = None, **kwargs):  # fmt: skip
        if threads is not None:
            torch.set_num_threads(threads)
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
        if self.mirror is None:
            return
        for name, value in self.core.snapshot().items():
            self.mirror[name].copy_(value)
        self.mirror["torch_rng"].copy_(torch.get_rng_state())


class InFlight:
    """The running episodes of the collector's environments, between rollouts (module docstring):
    ``read()`` gives ``{"episodes": snapshot of all E environments, "worker_torch_rng": one torch
    state per worker ([] in this process)}``."""

    def __init__(self, env: DeployerEnv, mirrors: list[dict] | None = None, held: bool = True):
        self.env, self.mirrors, self.held = env, mirrors, held

    @staticmethod
    def check(in_flight, env: DeployerEnv, config: RunConfig) -> None:
        """ValueError, naming the entry, unless ``in_flight`` is what ``read`` returns for
        ``config``'s environments and collectors (``env``: this process's environments), or None
        (no running episodes were held)."""
        if in_flight is None:
            return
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

    def read(self) -> dict | None:
        if not self.held:  # the workers on other hosts hold them
            return None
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


def fresh_seed(seed: int, update: int) -> int:
    """The seed of the environments' streams when a run starts (``update`` 0: ``seed`` itself)
    or resumes after ``update`` updates without its running episodes: new streams, not those of
    the run's start again."""
    return seed if update == 0 else (seed + 1_000_003 * update) % 2**31  # within the seeds' range


def make_collector(
    config: RunConfig, env: DeployerEnv, actor, total_frames: int, resume: dict | None = None,
    update: int = 0, distributed: Distributed | None = None,
) -> tuple[Collector, InFlight]:  # fmt: skip
    """TorchRL's collector of ``total_frames`` frames in rollouts of ``config.frames_per_update``:
    in this process over ``env`` for one collector, else synchronous worker processes, each over
    its share of the environments (module docstring), counting their steps into
    ``env.step_counter``, or with ``distributed`` workers of TorchRL's distributed collector
    (``agents.distributed``); and what reads its running episodes. ``resume``: what
    ``InFlight.read`` returned, to carry on from; ``update``: the updates done, which seed new
    episodes when ``resume`` is None after some."""
    n = config.num_collectors
    seed = config.seed if resume is not None else fresh_seed(config.seed, update)
    common = dict(frames_per_batch=config.frames_per_update, total_frames=total_frames,
                  reset_at_each_iter=False, device=config.device)  # fmt: skip
    if n == 1 and distributed is None:
        if resume is not None:
            env.restore(resume["episodes"])
        elif seed != config.seed:
            env.core.seed(seed)
        return Collector(env, actor, auto_register_policy_transforms=False, **common), InFlight(env)
    per = config.num_envs // n
    parts = []
    for k in range(n):
        part = None
        if resume is not None:
            part = {name: v[k * per : (k + 1) * per].clone() for name, v in resume["episodes"].items()}
            part["torch_rng"] = resume["worker_torch_rng"][k]
        parts.append(part)
    if distributed is not None:  # no shared memory across hosts: the maker carries what it needs,
        # the manifest and scenario as loaded here included (a remote host need not hold the files)
        manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
        makers = [
            functools.partial(
                worker_envs, manifest, scenario, per, k * per, config.device, seed,
                step_counter=None, mirror=None, resume=parts[k], threads=config.threads,
            )
            for k in range(n)
        ]  # fmt: skip
        collector = make_distributed_collector(
            makers, actor, config.frames_per_update, total_frames, config.device, distributed
        )
        return collector, InFlight(env, held=False)
    layout = env.core.snapshot()  # the shapes of one environment's entries

    def mirror() -> dict:
        tensors = {k: torch.zeros((per,) + v.shape[1:], dtype=v.dtype) for k, v in layout.items()}
        tensors["torch_rng"] = torch.zeros_like(torch.get_rng_state())
        return {k: v.share_memory_() for k, v in tensors.items()}

    mirrors = [mirror() for _ in range(n)]
    makers = [
        functools.partial(worker_envs, config.manifest, config.scenario, per, k * per, config.device, seed)
        for k in range(n)
    ]
    kwargs = [{"step_counter": env.step_counter, "mirror": shared, "resume": part}
              for shared, part in zip(mirrors, parts)]  # fmt: skip
    # atomic: workers copy the weights when told (after each update), never a half-updated network
    sync = {"policy": SharedMemWeightSyncScheme(atomic=True)}
    # use_buffers and no policy transforms: what TorchRL 0.15 does unasked, said so that it does not
    # warn at each start (as for the one collector above)
    collector = Collector(
        makers, actor, num_collectors=n, sync=True, cat_results=0, num_threads=config.threads,
        num_sub_threads=config.threads, weight_sync_schemes=sync, create_env_kwargs=kwargs, use_buffers=True,
        auto_register_policy_transforms=False, **common,
    )  # fmt: skip
    return collector, InFlight(env, mirrors)


def worker_envs(
    manifest: str | Manifest,
    scenario: str | Scenario,
    num_envs: int,
    first_env: int,
    device: str,
    seed: int,
    step_counter: torch.Tensor | None,
    mirror: dict | None,
    resume: dict | None,
    threads: int | None = None,
) -> WorkerEnv:
    """One collector worker's environments; each step adds to ``step_counter``, shared with the
    trainer, and overwrites ``mirror`` (they travel as keyword arguments of the worker process,
    which keeps their shared memory; TorchRL pickles the maker itself by value). A worker of the
    distributed backend has neither, and sets its own ``threads``."""
    return WorkerEnv(
        num_envs, manifest, scenario, seed=seed, device=device, first_env=first_env,
        step_counter=step_counter, mirror=mirror, torch_seed=seed * 1009 + first_env, resume=resume,
        threads=threads,
    )  # fmt: skip
