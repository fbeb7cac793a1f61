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
import multiprocessing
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

from agents.interrupt import TrainingInterrupted, reliable_interrupt

LAUNCHERS = {"mp": "mp", "remote": "submitit_delayed"}  # ours -> TorchRL's


class WorkerLost(RuntimeError):
    """A collector worker died or could not be reached: the message says which, and what resumes."""


@dataclass(frozen=True)
class Distributed:
    """How the workers of ``--collector-backend distributed`` are reached (module docstring):
    ``launcher`` mp or remote, the trainer's ``port``, ``connect_timeout_s``, how long the
    trainer waits for all workers to join, and ``rollout_timeout_s``, how long for a worker's
    rollout or its answer (s)."""

    launcher: str = "mp"
    port: int = 10003  # TorchRL's default (its TCP_PORT)
    connect_timeout_s: float = 120.0
    rollout_timeout_s: float = 3600.0  # a worker silent this long (a host cut off) ends the run

    def __post_init__(self):
        if self.launcher not in LAUNCHERS:
            raise ValueError(f"--launcher must be one of {', '.join(LAUNCHERS)}, got {self.launcher!r}")
        check_port(self.port, "--master-port")
        for flag, value in (
            ("--connect-timeout", self.connect_timeout_s),
            ("--rollout-timeout", self.rollout_timeout_s),
        ):
            if not value > 0:
                raise ValueError(f"{flag} must be > 0 s, got {value!r}")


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
    join within ``how.connect_timeout_s``; this host's workers of a failed start are stopped."""
    check_port_free(how.port)  # before TorchRL starts any worker
    if how.launcher == "remote":
        print(f"waiting for {len(makers)} workers at {trainer_address()}:{how.port} (python -m agents.worker "
              f"--rank K --num-collectors {len(makers)} --master-addr {trainer_address()} --master-port "
              f"{how.port})", file=sys.stderr, flush=True)  # fmt: skip
    # TorchRL builds one worker's environments here and collects one rollout of them to shape its
    # receive buffers: this process's torch stream is put back afterwards
    rng, before = torch.get_rng_state(), set(multiprocessing.active_children())
    try:
        with connect_timeout(how.connect_timeout_s):
            collector = DistributedCollector(
                makers, actor, frames_per_batch=frames_per_batch, total_frames=total_frames, sync=True,
                launcher=LAUNCHERS[how.launcher], backend="gloo", tcp_port=how.port, reset_at_each_iter=False,
                device=device, postproc=lambda batch: batch.contiguous().reshape(-1, batch.shape[-1]),
                collector_kwargs={"auto_register_policy_transforms": False},  # TorchRL 0.15's way, unwarned
            )  # fmt: skip
    except (dist.DistError, RuntimeError) as err:
        for job in set(multiprocessing.active_children()) - before:  # the workers it started
            job.kill()
            job.join(timeout=10)
        close_group()
        first = str(err).splitlines()[0][:200] if str(err) else type(err).__name__
        if how.launcher == "remote":
            raise ValueError(
                f"the {len(makers)} workers did not all join port {how.port} of this host within "
                f"{how.connect_timeout_s:g} s (--connect-timeout), or failed while starting ({first}); "
                f"start each with python -m agents.worker --rank K --num-collectors {len(makers)} "
                f"--master-addr {trainer_address()} --master-port {how.port}"
            ) from None
        raise ValueError(f"the collector workers did not start ({first})") from None
    finally:
        torch.set_rng_state(rng)
    # joined: from now on a worker's rollout or weights may take up to --rollout-timeout (torch's
    # private setter: the public init_process_group timeout is also the connect timeout)
    dist.distributed_c10d._set_pg_timeout(timedelta(seconds=how.rollout_timeout_s))
    return collector


def check_port_free(port: int) -> None:
    """ValueError naming ``port`` when this host cannot listen on it (another run holds it)."""
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("", port))
        except OSError as err:
            raise ValueError(
                f"--master-port {port}: this host cannot listen on it ({err.strerror})"
            ) from None


def trainer_address() -> str:
    """The address TorchRL's remote launcher listens on: this host name's (``socket.gethostbyname``)."""
    return socket.gethostbyname(socket.gethostname())


def lost_worker(
    collector: DistributedCollector, err: BaseException, update: int, checkpointed: int, first_envs: list[int]
) -> WorkerLost:
    """The ``WorkerLost`` for a collector ``err`` after ``update`` updates: the workers of this host
    that are no longer alive, by number, first environment and exit code, else the peer that gloo
    names (a remote worker: its host's address)."""
    dead = [
        f"collector worker {k} (rank {k + 1}, environments from {first_envs[k]}) exited with code "
        f"{job.exitcode}"
        for k, job in enumerate(getattr(collector, "jobs", []))
        if not job.is_alive()
    ]
    peer = re.search(r"\[([^\]]+)\]:(\d+)", str(err))
    named = "; ".join(dead) or (
        f"the connection to the collector worker at {peer.group(1)} broke" if peer else "a collector worker "
        "stopped answering"
    )  # fmt: skip
    advice = (
        f"--resume continues from update {checkpointed}" if checkpointed else "no checkpoint was written yet"
    )
    detail = str(err).splitlines()[0][:160] if str(err) else type(err).__name__
    return WorkerLost(f"{named} during update {update + 1} ({detail}); {advice}")


def broken_connection(err: BaseException) -> bool:
    """Whether ``err`` is torch.distributed's, or gloo's, for a peer that went away."""
    return isinstance(err, dist.DistError) or (isinstance(err, RuntimeError) and "gloo" in str(err))


def close_collector(collector: DistributedCollector, failed: bool) -> None:
    """Shut the workers down (TorchRL's shutdown); after a failure, or when that fails, without
    waiting on workers that cannot answer: this host's are stopped. The process group is left
    either way, so that the process can start another run."""
    if not failed:
        try:
            collector.shutdown()
        except Exception:  # a worker lost after the last rollout: its answer never comes
            failed = True
    if failed:
        for job in getattr(collector, "jobs", []):
            if job.is_alive():
                job.kill()
                job.join(timeout=10)
        collector._shutdown = True  # its own shutdown would wait on the lost worker's answer
    close_group()


def close_group() -> None:
    """Leave torch.distributed's default group, if this process is in one."""
    if dist.is_initialized():
        with contextlib.suppress(Exception):
            dist.destroy_process_group()


class Ending:
    """How a training loop over a collector ended: ``raise_it()`` after the ``with`` raises
    ``TrainingInterrupted`` or ``WorkerLost`` when one ended it. Raised there, outside the handling
    of the collector's own error, so that error's frames (and the collector's sockets they hold) are
    freed, and a resume in the same process can listen on the same port again."""

    def __init__(self):
        self.error: BaseException | None = None

    def raise_it(self) -> None:
        if self.error is not None:
            raise self.error


@contextlib.contextmanager
def collecting(collector, distributed: Distributed | None, config, run, closers: list):
    """The training loop over ``collector``, with what ends it: Ctrl-C or SIGTERM (even inside the
    compiled step, ``agents.interrupt``) becomes ``TrainingInterrupted`` once everything is closed;
    a distributed collector worker that is lost becomes ``WorkerLost`` naming it; ``closers`` (the
    progress bar, TensorBoard) and the collector are closed either way. Yields the ``Ending``, whose
    ``raise_it()`` follows the ``with``. ``run``: the trainer's progress (``update``,
    ``checkpointed``), read when the loop ends."""
    ending = Ending()
    with reliable_interrupt() as interrupt:  # Ctrl-C is not lost inside torch.compile
        try:
            yield ending
        except KeyboardInterrupt:
            pass  # reported below, once everything is closed
        except Exception as err:
            if distributed is not None and not interrupt.pressed and broken_connection(err):
                per = config.num_envs // config.num_collectors
                first_envs = [k * per for k in range(config.num_collectors)]
                ending.error = lost_worker(collector, err, run.update, run.checkpointed, first_envs)
            elif not interrupt.pressed:  # else a collector worker that the same Ctrl-C stopped
                raise
        finally:
            pressed = interrupt.caught()  # first: no retry may cut the cleanup short
            for close in closers:
                close()
            if distributed is not None:
                close_collector(collector, failed=ending.error is not None or pressed)
            else:
                collector.shutdown()
        if pressed:  # also when a swallowed Ctrl-C let the loop end by itself
            ending.error = TrainingInterrupted(run.update, run.checkpointed, interrupt.signal_name)
