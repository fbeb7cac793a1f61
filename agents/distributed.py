"""Collector workers on several hosts: TorchRL's ``DistributedCollector`` over torch.distributed (gloo).

``--collector-backend distributed`` hands the environments to ``--num-collectors`` N workers,
each a TorchRL ``Collector`` over its share of them (worker k: environments k E / N to
(k + 1) E / N - 1, drawing the numbers they would draw in one process, and its torch stream
seeded as the multi-process collector seeds it), so that a run gives the numbers of
``--collector-backend local`` with the same seed and split. The trainer is rank 0 and the workers
ranks 1..N of one gloo process group; after every update it sends the policy's weights to every
worker (TorchRL's ``DistributedWeightSyncScheme``), and every rollout comes back as tensors.

Launchers: ``mp`` starts the N workers as processes on this host (TorchRL's launcher ``mp``);
``remote`` waits for N workers that ``python -m agents.worker`` starts on any host (TorchRL's
``submitit_delayed``: the trainer sends each its environment maker and the policy once they
join). The trainer listens on ``--master-port`` P (the group), and TorchRL uses P + 1 (its
instruction store) and P + 2 (the weights' store), each moved to a free port if taken.

What is not carried across hosts: the frames stepped during a rollout (the progress bar moves
once a rollout) and the running episodes, which live in the workers. A checkpoint of this backend
holds no running episodes; a resumed run starts new ones, from streams seeded anew
(``agents.collectors.fresh_seed``), so its numbers are not those of a run never interrupted.

A worker that dies or whose connection breaks ends the run with ``WorkerLost``, which names the
worker (this host's processes by their exit, a remote one by the address gloo reports) and the
update that ``--resume`` continues from.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import socket
import sys
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist
import torchrl.collectors.distributed.generic as torchrl_generic
from torchrl.collectors.distributed import DistributedCollector

LAUNCHERS = {"mp": "mp", "remote": "submitit_delayed"}  # ours -> TorchRL's
ROLLOUT_TIMEOUT = timedelta(days=1000)  # TorchRL's own: a rollout may take as long as it takes


class WorkerLost(RuntimeError):
    """A collector worker died or could not be reached: the message says which, and what resumes."""


@dataclass(frozen=True)
class Distributed:
    """How the workers of ``--collector-backend distributed`` are reached (module docstring):
    ``launcher`` mp or remote, the trainer's ``port``, and ``connect_timeout_s``, how long the
    trainer waits for all workers to join."""

    launcher: str = "mp"
    port: int = 10003  # TorchRL's default (its TCP_PORT)
    connect_timeout_s: float = 120.0

    def __post_init__(self):
        if self.launcher not in LAUNCHERS:
            raise ValueError(f"--launcher must be one of {', '.join(LAUNCHERS)}, got {self.launcher!r}")
        check_port(self.port, "--master-port")
        if not self.connect_timeout_s > 0:
            raise ValueError(f"--connect-timeout must be > 0 s, got {self.connect_timeout_s!r}")


def check_port(port: int, flag: str) -> None:
    """ValueError unless ``port`` and the two above it (TorchRL's stores) are TCP ports."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65533:
        raise ValueError(
            f"{flag} must be in 1..65533 (TorchRL also uses the two ports above it), got {port!r}"
        )


def default_port() -> int:
    """The port of a run that names none: ``$TCP_PORT`` (TorchRL's variable), else 10003;
    ValueError naming a bad ``$TCP_PORT``."""
    text = os.environ.get("TCP_PORT", str(Distributed.port))
    try:
        port = int(text)
        check_port(port, "$TCP_PORT")
    except ValueError:
        raise ValueError(f"$TCP_PORT must be an integer in 1..65533, got {text!r}") from None
    return port


def tcp_port(text: str) -> int:
    """argparse type: a port that ``check_port`` accepts."""
    try:
        port = int(text)
        check_port(port, "the port")
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer in 1..65533 (TorchRL also uses the two ports above it), got {text!r}"
        ) from None
    return port


@contextlib.contextmanager
def connect_timeout(seconds: float):
    """Within the block, TorchRL's distributed collectors wait at most ``seconds`` for the process
    group to form (its module constant, in days, is otherwise 1000 days)."""
    saved = torchrl_generic.MAX_TIME_TO_CONNECT
    torchrl_generic.MAX_TIME_TO_CONNECT = seconds / 86400.0
    try:
        yield
    finally:
        torchrl_generic.MAX_TIME_TO_CONNECT = saved


def make_distributed_collector(makers: list, actor, frames_per_batch: int, total_frames: int, device: str,
                               how: Distributed) -> DistributedCollector:  # fmt: skip
    """TorchRL's synchronous ``DistributedCollector`` over one worker per environment maker in
    ``makers``, its rollouts ``(N, E / N, T)`` handed back as ``(E, T)`` like the multi-process
    collector's (``cat_results=0``). Refuses (ValueError) a port in use and workers that do not
    join within ``how.connect_timeout_s``."""
    # TorchRL builds one worker's environments here to shape its receive buffers and samples the
    # policy on them: this process's torch stream is put back afterwards
    rng = torch.get_rng_state()
    if how.launcher == "remote":
        print(f"waiting for {len(makers)} workers at {trainer_address()}:{how.port} (python -m agents.worker "
              f"--rank K --num-collectors {len(makers)} --master-addr {trainer_address()} --master-port "
              f"{how.port})", file=sys.stderr, flush=True)  # fmt: skip
    try:
        with connect_timeout(how.connect_timeout_s):
            collector = DistributedCollector(
                makers, actor, frames_per_batch=frames_per_batch, total_frames=total_frames, sync=True,
                launcher=LAUNCHERS[how.launcher], backend="gloo", tcp_port=how.port, reset_at_each_iter=False,
                device=device, postproc=lambda batch: batch.contiguous().reshape(-1, batch.shape[-1]),
            )  # fmt: skip
    except dist.DistNetworkError as err:
        close_group()
        if "EADDRINUSE" in str(err) or "address already in use" in str(err):
            raise ValueError(f"--master-port {how.port}: the port is in use on this host") from None
        raise ValueError(f"--master-port {how.port}: {str(err).splitlines()[0][:200]}") from None
    except (dist.DistStoreError, dist.DistError, RuntimeError) as err:
        close_group()
        if how.launcher == "remote":
            raise ValueError(
                f"the {len(makers)} workers did not all join port {how.port} of this host within "
                f"{how.connect_timeout_s:g} s (--connect-timeout); start each with python -m agents.worker "
                f"--rank K --num-collectors {len(makers)} --master-addr {trainer_address()} "
                f"--master-port {how.port}"
            ) from None
        raise ValueError(f"the collector workers did not start ({str(err).splitlines()[0][:200]})") from None
    finally:
        torch.set_rng_state(rng)
    dist.distributed_c10d._set_pg_timeout(ROLLOUT_TIMEOUT)  # joined: now wait for rollouts as long as TorchRL
    return collector


def trainer_address() -> str:
    """The address TorchRL's remote launcher listens on: this host name's (``socket.gethostbyname``)."""
    try:
        return socket.gethostbyname(socket.gethostname())
    except OSError:
        return socket.gethostname()


def lost_worker(
    collector: DistributedCollector, err: BaseException, update: int, checkpointed: int
) -> WorkerLost:
    """The ``WorkerLost`` for a collector ``err`` after ``update`` updates: the workers of this host
    that are no longer alive, by number and exit code, else the peer that gloo names."""
    per = getattr(collector, "env_constructors", [])
    dead = [
        f"collector worker {k} (rank {k + 1}, environments from {per[k].args[3]}) exited with code "
        f"{job.exitcode}"
        for k, job in enumerate(getattr(collector, "jobs", []))
        if hasattr(job, "is_alive") and not job.is_alive()
    ]
    peer = re.search(r"\[([^\]]+)\]:(\d+)", str(err))
    named = "; ".join(dead) or (
        f"the connection to the collector worker at {peer.group(1)} (its port {peer.group(2)}) broke"
        if peer
        else "a collector worker stopped answering"
    )
    advice = (
        f"--resume continues from update {checkpointed}" if checkpointed else "no checkpoint was written yet"
    )
    detail = str(err).splitlines()[0][:160] if str(err) else type(err).__name__
    return WorkerLost(f"{named} during update {update + 1} ({detail}); {advice}")


def broken_connection(err: BaseException) -> bool:
    """Whether ``err`` is torch.distributed's, or gloo's, for a peer that went away."""
    return isinstance(err, dist.DistError) or (isinstance(err, RuntimeError) and "gloo" in str(err))


def close_collector(collector: DistributedCollector, failed: bool) -> None:
    """Shut the workers down; after a failure, without waiting on the ones that cannot answer:
    this host's are stopped, and the process group is left either way."""
    if not failed:
        collector.shutdown()
        return
    for job in getattr(collector, "jobs", []):
        if hasattr(job, "is_alive") and job.is_alive():
            job.kill()
            job.join(timeout=10)
    collector._shutdown = True  # its own shutdown would wait on the lost worker's answer
    close_group()


def close_group() -> None:
    """Leave torch.distributed's default group, if this process is in one."""
    if dist.is_initialized():
        with contextlib.suppress(Exception):
            dist.destroy_process_group()
