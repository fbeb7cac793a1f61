"""What a training run records per update: ``metrics.csv`` (and the same as TensorBoard scalars).

Columns: update, frames and episodes (integers); the mean return, final F1, success rate and
length of the episodes that finished in the update's rollout; the mean thruster and wheel cost
per step (paper Eq. 11's C_GT and C_RW); the mean PPO loss terms and the clip fraction; and the
evaluation after the update (``agents.candidates.evaluate_sequence``): the deterministic sequence's
mean return, F1, slots, thruster on-time (s) and wheel energy (J) on the fixed evaluation
environments, then which of the update's candidate sequences scored best there (0 the
deterministic one, 1 to eval_draws the policy's fresh draws, then the rollout's best episodes:
``agents.candidates.candidate_sequences``) and its return, which chooses the run's best sequence.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

METRICS = [
    "update", "frames", "episodes", "mean_episode_reward", "mean_final_f1", "success_rate",
    "mean_episode_slots", "mean_thruster_cost", "mean_wheel_cost", "loss_objective", "loss_critic",
    "loss_entropy", "clip_fraction", "eval_return", "eval_f1", "eval_slots", "eval_thruster_on_time_s",
    "eval_wheel_energy_j", "candidate", "candidate_return",
]  # fmt: skip
COUNTS = ("update", "frames", "episodes", "candidate")  # the integer columns


def episode_stats(batch) -> dict:
    """The episodes that ended in a rollout (num_envs, n_steps), whole even when they began in an
    earlier rollout: return (the environment's ``episode_return``), final F1, success, slots."""
    done = batch["next", "done"][..., 0]
    thr, whl = (batch["next", k][..., 0] for k in ("thruster_cost", "wheel_cost"))
    ended = {k: batch["next", k][..., 0][done] for k in ("episode_return", "f1", "observation")}
    returns, finals = ended["episode_return"].tolist(), ended["f1"].tolist()
    lengths = ended["observation"].tolist()  # slots taken
    wins = [float(f >= 1.0 - 1e-6) for f in finals]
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
    """The update whose best candidate has the highest evaluation return (the first, on a tie)."""
    return max(rows, key=lambda r: (r["candidate_return"], -r["update"]))["update"]


def update_line(
    row: dict, total_updates: int, best_update: int, best_return: float, seconds: float, left_s: float
) -> str:
    """One update's line for a log, printed in place of the progress bar (``--no-progress``): its
    rollout, its best candidate, the run's best so far, the seconds since the last line and,
    before the last update, ``left_s`` (the time the remaining updates take at this pace)."""
    ended = (
        f"reward {row['mean_episode_reward']:.3f}, final F1 {row['mean_final_f1']:.3f}, "
        f"success {row['success_rate']:.3f}"
        if row["episodes"]
        else "no episode ended"
    )
    left = (
        f"{left_s / 3600:.1f} h"
        if left_s >= 3600
        else f"{left_s / 60:.0f} min"
        if left_s >= 60
        else f"{left_s:.0f} s"
    )
    return (
        f"update {row['update']}/{total_updates}: {row['frames']:,} frames, {row['episodes']:,} episodes, "
        f"{ended}, thruster cost {row['mean_thruster_cost']:.3f}; "
        f"best candidate {row['candidate_return']:.3f} (the run's best {best_return:.3f}, update "
        f"{best_update}); {seconds:.0f} s"
        + (f", about {left} to go" if row["update"] < total_updates else "")
    )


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
