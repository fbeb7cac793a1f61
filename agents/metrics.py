"""What a training run records per update: ``metrics.csv`` (and the same as TensorBoard scalars).

Columns: update, frames and episodes (integers); the mean return, final F1, success rate and
length of the episodes that finished in the update's rollout; the mean thruster and wheel cost
per step (paper Eq. 11's C_GT and C_RW); the mean PPO loss terms and the clip fraction; and the
evaluation after the update (``agents.evaluate.evaluate_policy``): the deterministic sequence's
mean return, F1, slots, thruster on-time (s) and wheel energy (J) on the fixed evaluation
environments.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import torch

METRICS = [
    "update", "frames", "episodes", "mean_episode_reward", "mean_final_f1", "success_rate",
    "mean_episode_slots", "mean_thruster_cost", "mean_wheel_cost", "loss_objective", "loss_critic",
    "loss_entropy", "clip_fraction", "eval_return", "eval_f1", "eval_slots", "eval_thruster_on_time_s",
    "eval_wheel_energy_j",
]  # fmt: skip
COUNTS = ("update", "frames", "episodes")  # the integer columns


def episode_stats(batch) -> dict:
    """Completed episodes of a rollout (num_envs, n_steps): return, final F1, success, length."""
    reward = batch["next", "reward"][..., 0]
    done = batch["next", "done"][..., 0]
    f1, thr, whl = (batch["next", k][..., 0] for k in ("f1", "thruster_cost", "wheel_cost"))
    success = batch["next", "f1"][..., 0] >= 1.0 - 1e-6
    returns, finals, lengths, wins = [], [], [], []
    for e in range(reward.shape[0]):
        start = 0
        for t in torch.nonzero(done[e]).reshape(-1).tolist():
            returns.append(float(reward[e, start : t + 1].sum()))
            finals.append(float(f1[e, t]))
            wins.append(float(success[e, t]))
            lengths.append(t + 1 - start)
            start = t + 1
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
    return {
        "episodes": len(returns),
        "mean_episode_reward": mean(returns),
        "mean_final_f1": mean(finals),
        "success_rate": mean(wins),
        "mean_episode_slots": mean(lengths),
        "mean_thruster_cost": float(thr.mean()),
        "mean_wheel_cost": float(whl.mean()),
    }


def best_update(rows: list[dict]) -> int:
    """The update of the highest evaluation return (the first, on a tie)."""
    return max(rows, key=lambda r: (r["eval_return"], -r["update"]))["update"]


def read_metrics(path: Path) -> list[dict]:
    """The rows of a metrics.csv ([] when there is none)."""
    if not path.exists():
        return []
    with open(path, newline="", errors="replace") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames != METRICS:
            raise ValueError(f"{path}: not a metrics file of this trainer (columns {reader.fieldnames})")
        rows = list(reader)
    try:  # counts stay integers, so a resumed run rewrites its earlier rows as they were written
        return [
            {k: int(float(v)) if k in COUNTS else float(v) for k, v in row.items() if k in METRICS}
            for row in rows
        ]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: not a metrics file of this trainer ({err})") from None


def write_metrics(path: Path, rows: list[dict]) -> None:
    """Write every row (a temporary file, then renamed over the old one)."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=METRICS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in METRICS})
    os.replace(tmp, path)


def tensorboard_writer(out: Path):
    """A TensorBoard writer into ``out/tb``, or None where tensorboard cannot be imported (a
    dependency; a broken install only loses the logs)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(out / "tb"))
