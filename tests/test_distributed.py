"""--collector-backend distributed: TorchRL's DistributedCollector, every worker on 127.0.0.1."""

import multiprocessing
import os
import re
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest

from agents.distributed import WorkerLost
from agents.metrics import read_metrics
from agents.train import build_parser, distributed_settings, main, resolve_config
from agents.trainer import train
from agents.worker import main as worker
from tests.helpers import TWO_COLLECTORS, training_flags


def free_port() -> int:
    """A port with the two above it free on this host (TorchRL's stores use them)."""
    while True:
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        if port > 65533:
            continue
        try:
            for p in (port + 1, port + 2):
                with socket.socket() as probe:
                    probe.bind(("127.0.0.1", p))
            return port
        except OSError:
            continue


def tiny(out, extra=()):
    return training_flags(out, *extra, **TWO_COLLECTORS)


def distributed(out, port, extra=()):
    return tiny(out, ["--collector-backend", "distributed", "--master-port", str(port), *extra])


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The tiny run with two multi-process collector workers (the local backend)."""
    out = tmp_path_factory.mktemp("local")
    assert main(tiny(out)) == 0
    return out


@pytest.mark.slow
def test_two_distributed_workers_give_the_multi_process_run(local_run, tmp_path):
    assert main(distributed(tmp_path, free_port())) == 0
    rows = read_metrics(tmp_path / "metrics.csv")
    assert len(rows) == 3 and rows[-1]["frames"] == 48
    np.testing.assert_equal(rows, read_metrics(local_run / "metrics.csv"))
    assert (tmp_path / "best_sequence.json").read_text() == (local_run / "best_sequence.json").read_text()


@pytest.mark.slow
def test_a_killed_worker_is_named_and_the_run_resumes(tmp_path):
    args = build_parser().parse_args(distributed(tmp_path, free_port(), ["--total-frames", "64"]))
    config, how = resolve_config(args), distributed_settings(args)

    def kill_a_worker(update, frames, actor_net):
        if update == 2:  # after the checkpoint of update 2, during the collection of update 3
            workers = [p for p in multiprocessing.active_children() if p.is_alive()]
            os.kill(workers[0].pid, signal.SIGKILL)
        return False

    with pytest.raises(WorkerLost) as lost:
        train(config, tmp_path, progress=False, on_update=kill_a_worker, distributed=how)
    message = str(lost.value)
    assert re.search(
        r"collector worker [01] \(rank [12], environments from [02]\) exited with code -9", message
    )
    assert "during update 3" in message
    assert "--resume continues from update 2" in message
    before = read_metrics(tmp_path / "metrics.csv")
    assert len(before) == 2
    resumed = train(config, tmp_path, resume=True, progress=False, distributed=how)
    assert resumed["finished"] and resumed["update"] == 4
    rows = read_metrics(tmp_path / "metrics.csv")
    assert [r["update"] for r in rows] == [1, 2, 3, 4] and rows[-1]["frames"] == 64
    np.testing.assert_equal(rows[:2], before)  # the updates done before the loss are kept as they were


def test_workers_refuse_bad_addresses_and_ports_without_hanging(capsys):
    assert worker(["--rank", "1", "--num-collectors", "2", "--master-addr", "no-such-host.invalid"]) == 2
    assert "--master-addr no-such-host.invalid: not a known host or address" in capsys.readouterr().err
    port = free_port()  # nothing listens there
    args = ["--rank", "1", "--num-collectors", "2", "--master-addr", "127.0.0.1", "--master-port", str(port)]
    assert worker([*args, "--connect-timeout", "2"]) == 2
    assert f"no trainer listens at 127.0.0.1:{port} (waited 2 s" in capsys.readouterr().err
    assert worker(["--rank", "3", "--num-collectors", "2", "--master-addr", "127.0.0.1"]) == 2
    assert "--rank 3 must be in 1..2" in capsys.readouterr().err
    for bad in ("0", "65534", "port"):
        with pytest.raises(SystemExit):
            worker(
                ["--rank", "1", "--num-collectors", "2", "--master-addr", "127.0.0.1", "--master-port", bad]
            )
        assert "argument --master-port: must be an integer in 1..65533" in capsys.readouterr().err


def test_the_trainer_refuses_bad_ports_and_absent_workers(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(distributed(tmp_path / "a", port)) == 2
    assert (
        f"--master-port {port}: this host cannot listen on it (Address already in use)"
        in capsys.readouterr().err
    )
    args = distributed(tmp_path / "b", free_port(), ["--launcher", "remote", "--connect-timeout", "3"])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "the 2 workers did not all join" in err and "within 3 s (--connect-timeout)" in err
    assert "python -m agents.worker --rank K --num-collectors 2" in err
    assert main(tiny(tmp_path / "c", ["--launcher", "remote"])) == 2
    assert "--launcher: only with --collector-backend distributed" in capsys.readouterr().err


@pytest.mark.slow
def test_remote_workers_started_by_hand_train_the_run(local_run, tmp_path):
    """Two `python -m agents.worker` processes join a trainer of the remote launcher: the run is
    the multi-process one."""
    port = free_port()
    command = [
        sys.executable,
        "-m",
        "agents.train",
        *distributed(tmp_path / "dist", port, ["--launcher", "remote"]),
    ]
    trainer = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    workers = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "agents.worker",
                "--rank",
                str(k),
                "--num-collectors",
                "2",
                "--master-addr",
                "127.0.0.1",
                "--master-port",
                str(port),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for k in (1, 2)
    ]
    try:
        assert trainer.wait(timeout=400) == 0, trainer.stderr.read()
        for w in workers:
            assert w.wait(timeout=60) == 0
            assert "the trainer shut the run down" in w.stdout.read()
    finally:
        for p in (trainer, *workers):
            p.kill()
    np.testing.assert_equal(
        read_metrics(tmp_path / "dist" / "metrics.csv"), read_metrics(local_run / "metrics.csv")
    )
