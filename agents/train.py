"""Train PPO on the batched deployer environment: ``python -m agents.train --num-envs 16``.

Reads the scenario (reward weights, classifier, overrides of the paper's Table 1 under ``[ppo]``),
lets any Table 1 value be overridden on the command line under Stable-Baselines3's name
(``agents.config``), trains (``agents.trainer``) and writes the run's outputs to ``--out``.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
import typing
from pathlib import Path

from agents.candidates import candidate_name
from agents.checkpoint import CheckpointError
from agents.config import FLAGS, RUN_FLAGS, RunConfig, flag_type, make_run_config, run_setting_range
from agents.distributed import Distributed, WorkerLost, default_port, tcp_port
from agents.interrupt import TrainingInterrupted
from agents.run_folder import RunFolder
from agents.trainer import train
from vecsim.inputs.cli import UsageError, device, integer_flag, output_dir, positive_float, seed_int
from vecsim.inputs.manifest import ManifestError
from vecsim.inputs.scenario import ScenarioError

RUN_TYPES = typing.get_type_hints(RunConfig)


def run_flag_type(name: str):
    """The argparse type of RunConfig's flag ``name``: seeds and devices checked as such, integers
    as integers, the rest (file names) as given."""
    special = {"seed": seed_int, "device": device}
    return special.get(name, integer_flag if RUN_TYPES[name] in (int, int | None) else str)


def run_flag_note(f) -> str:
    """`` (default D; range)`` for RunConfig's flag field ``f``; the default is left to its help
    where the field has none of its own."""
    low, high = f.metadata["low"], f.metadata["high"]
    notes = [] if f.default is None else [f"default {f.default}"]
    if low is not None:
        notes.append(run_setting_range(low, high))
    return f" ({'; '.join(notes)})" if notes else ""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.train",
        description="Train PPO (TorchRL) to choose the actuation sequence that identifies the "
        "deployer's configuration best for its cost (paper Eq. 11, Table 1).",
    )
    run = parser.add_argument_group("the run (agents.config.RunConfig)")
    for f in RUN_FLAGS:
        run.add_argument(
            "--" + f.name.replace("_", "-"), type=run_flag_type(f.name), default=None,
            help=f.metadata["help"] + run_flag_note(f),
        )  # fmt: skip
    parser.add_argument(
        "--out", type=output_dir, default=Path("runs/train"),
        help="output folder (default runs/train); one that holds files needs --resume or --overwrite",
    )  # fmt: skip
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume", action="store_true",
        help="continue from OUT/checkpoint.pt, with the same flags; a larger --total-frames extends "
        "a finished run",
    )  # fmt: skip
    mode.add_argument(
        "--overwrite", action="store_true",
        help="replace the run in OUT: its files are kept aside until the new run's first checkpoint, "
        "and put back if the new run fails or is stopped before it",
    )  # fmt: skip
    hosts = parser.add_argument_group("collector workers on several hosts (docs/TRAINING.md)")
    hosts.add_argument(
        "--collector-backend", choices=("local", "distributed"), default="local",
        help="local: this host's processes (TorchRL's multi-process Collector); distributed: TorchRL's "
        "DistributedCollector over torch.distributed (gloo), the workers on this host or others, the "
        "same numbers as local with the same seed and split (default %(default)s)",
    )  # fmt: skip
    hosts.add_argument(
        "--launcher", choices=("mp", "remote"), default=None,
        help="distributed only: mp starts the workers as processes on this host; remote waits for "
        "--num-collectors workers started with python -m agents.worker on any host (default mp)",
    )  # fmt: skip
    hosts.add_argument(
        "--master-port", type=tcp_port, default=None,
        help="distributed only: the TCP port this trainer listens on; TorchRL also uses the two above "
        "it (default: $TCP_PORT, else 10003)",
    )  # fmt: skip
    hosts.add_argument(
        "--connect-timeout", type=positive_float, default=None,
        help="distributed only: seconds to wait for every worker to join (default 120)",
    )  # fmt: skip
    hosts.add_argument(
        "--rollout-timeout", type=positive_float, default=None,
        help="distributed only: seconds to wait for a worker's rollout or answer before the run ends "
        "naming it (a host cut off from the network sends no error; default 3600)",
    )  # fmt: skip
    parser.add_argument(
        "--no-progress", action="store_true",
        help="no progress bar: one line an update instead (rollout reward, F1, success, best candidate, time "
        "taken and to go), for the log of a run in the background",
    )  # fmt: skip
    table = parser.add_argument_group(
        "PPO (paper Table 1, SB3 names; default: the scenario's [ppo], else Table 1)"
    )
    for f in FLAGS:
        table.add_argument(
            "--" + f.name.replace("_", "-"), type=flag_type(f.name), default=None,
            help=f"{f.metadata['help']} (default {f.default}: {f.metadata['source']}; "
            f"{f.metadata['check'][0]})",
        )  # fmt: skip
    return parser


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """The run's configuration from parsed flags (``agents.config.make_run_config``)."""
    return make_run_config(
        **{f.name: getattr(args, f.name) for f in RUN_FLAGS}, **{f.name: getattr(args, f.name) for f in FLAGS}
    )


def distributed_settings(args: argparse.Namespace) -> Distributed | None:
    """The distributed backend's settings from parsed flags, or None for the local backend, which
    refuses (UsageError) the flags that only the distributed one reads."""
    given = {"--launcher": args.launcher, "--master-port": args.master_port,
             "--connect-timeout": args.connect_timeout,
             "--rollout-timeout": args.rollout_timeout}  # fmt: skip
    if args.collector_backend == "local":
        named = [flag for flag, value in given.items() if value is not None]
        if named:
            raise UsageError(f"{', '.join(named)}: only with --collector-backend distributed")
        return None
    default = Distributed()
    port = args.master_port if args.master_port is not None else default_port()
    return Distributed(
        launcher=args.launcher or default.launcher, port=port,
        connect_timeout_s=args.connect_timeout or default.connect_timeout_s,
        rollout_timeout_s=args.rollout_timeout or default.rollout_timeout_s,
    )  # fmt: skip


def rollout_note(config: RunConfig, origin: str) -> str | None:
    """What the run does when ``total_frames`` is not a whole number of rollouts (it trains whole
    rollouts, rounding up), or None."""
    rollout, total = config.frames_per_update, config.total_frames
    if total % rollout == 0:
        return None
    updates = -(-total // rollout)
    less = "less than one rollout" if total < rollout else "not a whole number of rollouts"
    return (
        f"note: {origin} {total:,} is {less} ({config.ppo.n_steps} steps x {config.num_envs} "
        f"environments = {rollout:,} frames): the run trains {updates} update{'s' * (updates > 1)}, "
        f"{updates * rollout:,} frames"
    )


def check_resume(out: Path, resume: bool) -> None:
    """``--resume`` needs a checkpoint in ``out`` (UsageError)."""
    if resume and (out / "checkpoint.pt").is_dir():
        raise UsageError(f"--resume: {out / 'checkpoint.pt'} is a directory, not a checkpoint")
    if resume and not (out / "checkpoint.pt").is_file():
        raise UsageError(f"--resume: {out} holds no checkpoint.pt to continue from")


def kept(folder: RunFolder) -> str:
    """What an error or a stop adds when the run that --overwrite would have replaced came back."""
    return f"; the run that --overwrite was to replace is kept in {folder.out}" if folder.restored else ""


class StopSignal:
    """Until ``release``, SIGTERM stops the command as Ctrl-C does (a KeyboardInterrupt, so an
    overwritten run is put back), and ``reason`` and ``exit_code`` say which of the two arrived."""

    def __init__(self):
        self.reason, self.exit_code = "interrupted", 130
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGTERM, self._terminate)

    def _terminate(self, signum, frame) -> None:
        self.reason, self.exit_code = "stopped by SIGTERM", 143
        raise KeyboardInterrupt

    def release(self) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would mix into stdout
    folder = RunFolder(args.out, overwrite=args.overwrite, resume=args.resume, resumable=True)
    stopped = StopSignal()
    try:
        config = resolve_config(args)
        distributed = distributed_settings(args)
        note = rollout_note(
            config, "--total-frames" if args.total_frames is not None else "the scenario's ppo.total_frames"
        )
        with folder:  # an overwritten run comes back unless the new one writes a checkpoint
            check_resume(args.out, args.resume)
            if note:
                print(note, file=sys.stderr)
            start = time.perf_counter()
            summary = train(
                config,
                args.out,
                resume=args.resume,
                progress=not args.no_progress,
                distributed=distributed,
                log_lines=args.no_progress,
                on_checkpoint=folder.stand,
            )
    except TrainingInterrupted as stop:
        print(f"{stop.reason} at update {stop.update}; {stop.advice}{kept(folder)}", file=sys.stderr)
        return stop.exit_code
    except KeyboardInterrupt:  # outside the training loop, which has its own handlers
        if folder.stood:  # after the last checkpoint, while the run's outputs were written
            where = (
                "after the last update's checkpoint, before the run's outputs (best sequence, classifier, "
                "figures) were all written; --resume with the same flags writes them"
            )
        elif args.resume:
            where = "before the next update: nothing more was trained"
        else:
            where = "before the first update: nothing was trained"
        print(f"{stopped.reason} {where}{kept(folder)}", file=sys.stderr)
        return stopped.exit_code
    except WorkerLost as lost:
        print(f"error: {lost}", file=sys.stderr)
        return 1
    except (ManifestError, ScenarioError, CheckpointError, UsageError, ValueError, OSError) as err:
        print(f"error: {err}{kept(folder)}", file=sys.stderr)
        return 2
    finally:
        stopped.release()
    print(
        f"trained {summary['frames']} frames in {time.perf_counter() - start:.0f} s -> {args.out}\n"
        f"best sequence (update {summary['best_update']} of {summary['update']}, "
        f"{candidate_name(summary['best_candidate'], config.eval_draws)}, evaluation return "
        f"{summary['best_eval_return']:.3f}): {summary['slots']} slot{'s' * (summary['slots'] != 1)}, "
        f"F1 {summary['f1']:.3f} on "
        f"{config.eval_envs} fresh environments, thruster on-time {summary['thruster_on_time_s']:.1f} s "
        f"at full output, wheel energy {summary['wheel_energy_j']:.0f} J per spacecraft; classifier "
        f"held-out accuracy "
        f"{summary['held_out_accuracy']:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
