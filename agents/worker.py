"""A collector worker of agents.train --collector-backend distributed --launcher remote, on any host.

    python -m agents.worker --rank K --num-collectors N --master-addr ADDR [--master-port P]
                            [--connect-timeout S]

Joins the trainer at ADDR:P as rank K of N workers (1 <= K <= N) and collects for it until the
trainer shuts it down: the trainer sends the environment maker (manifest and scenario included,
so this host needs the package, not the files) and the policy, then the weights after every
update (``agents.distributed``). The worker first waits at most S seconds for the trainer to
listen, so a wrong address or port ends it with a message, not a hang.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
import time

from agents.distributed import Distributed, close_group, default_port, tcp_port
from vecsim.inputs.cli import positive_float, positive_int


def wait_for_trainer(address: str, port: int, timeout_s: float) -> None:
    """Return once a TCP connection to ``address``:``port`` opens; ValueError naming them when the
    address does not resolve, or nothing listens there within ``timeout_s`` seconds."""
    try:
        socket.getaddrinfo(address, port, type=socket.SOCK_STREAM)
    except OSError as err:
        raise ValueError(f"--master-addr {address}: not a known host or address ({err})") from None
    deadline, last = time.monotonic() + timeout_s, None
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((address, port), timeout=max(0.1, min(left, 5.0))):
                return
        except OSError as err:
            last = err
        if time.monotonic() + 1.0 > deadline:
            raise ValueError(
                f"no trainer listens at {address}:{port} (waited {timeout_s:g} s, --connect-timeout; "
                f"last: {last}); start python -m agents.train --collector-backend distributed --launcher "
                "remote there first"
            )
        time.sleep(1.0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.worker", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rank", type=positive_int, required=True, help="this worker's number, 1..N")
    parser.add_argument(
        "--num-collectors", type=positive_int, required=True, help="N, the trainer's --num-collectors"
    )
    parser.add_argument(
        "--master-addr", required=True,
        help="the trainer's host: the address its 'waiting for workers' line prints",
    )  # fmt: skip
    parser.add_argument(
        "--master-port", type=tcp_port, default=None,
        help="the trainer's --master-port (default: $TCP_PORT, else 10003)",
    )  # fmt: skip
    parser.add_argument(
        "--connect-timeout", type=positive_float, default=Distributed().connect_timeout_s,
        help="seconds to wait for the trainer to listen (default %(default)s)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    try:
        args.master_port = default_port() if args.master_port is None else args.master_port
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.rank > args.num_collectors:
        print(
            f"error: --rank {args.rank} must be in 1..{args.num_collectors} (--num-collectors)",
            file=sys.stderr,
        )
        return 2
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    try:
        wait_for_trainer(args.master_addr, args.master_port, args.connect_timeout)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from torchrl.collectors.distributed.generic import _distributed_init_delayed  # TorchRL's remote entry

    print(
        f"worker {args.rank} of {args.num_collectors}: joining {args.master_addr}:{args.master_port}",
        flush=True,
    )
    code = 0
    try:
        _distributed_init_delayed(
            args.rank, "gloo", args.master_addr, args.master_port, args.num_collectors + 1
        )
        print(f"worker {args.rank}: the trainer shut the run down", flush=True)
    except Exception as err:  # the trainer gone, or what it sent unusable here: said, not a traceback
        where = f"{args.master_addr}:{args.master_port}"
        print(f"error: the trainer at {where} went away or sent what this host cannot use "
              f"({type(err).__name__}: {str(err)[:200]})", file=sys.stderr, flush=True)  # fmt: skip
        code = 1
    close_group()
    return code


if __name__ == "__main__":
    code = main()
    # TorchRL's weight receiver leaves a thread waiting on the trainer's store, which aborts the
    # interpreter's normal exit once the trainer has gone: leave without running it
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
