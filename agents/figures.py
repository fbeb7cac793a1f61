"""The figures of a training run: reward against frames and the sequence's actuator use.

``reward.png`` (paper Figs. 11, 13, 15) and ``actuators.png`` (paper Figs. 12, 14, 16), each
1000 x 700 pixels, with the run and its scenario in the title.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.metrics import best_update
from vecsim.inputs.action import ActionLayout
from vecsim.inputs.files import write_figure
from vecsim.inputs.sequence import Sequence

SIZE = (10, 7)  # inches at 100 dpi: 1000 x 700 pixels, as every figure of eval.plots


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_reward(rows: list[dict], path: Path, title: str) -> None:
    """Mean episode reward of each update's rollout, the evaluation return of its deterministic
    sequence and of its best candidate, with the run's best sequence marked, against frames, from
    metrics.csv rows."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=SIZE)
    frames = [r["frames"] for r in rows]
    curves = (("mean_episode_reward", "o", "rollouts: mean episode reward"),
              ("eval_return", "s", "deterministic sequence: evaluation return"),
              ("candidate_return", "^", "best candidate: evaluation return"))  # fmt: skip
    for key, marker, label in curves:
        ax.plot(frames, [r[key] for r in rows], marker=marker, ms=3, label=label)
    if rows:
        best = rows[best_update(rows) - rows[0]["update"]]
        ax.plot(
            [best["frames"]], [best["candidate_return"]], "k*", ms=14, label=f"best: update {best['update']}"
        )
    ax.legend(loc="lower right")
    ax.set_xlabel("frames (environment steps)")
    ax.set_ylabel("episode return (Eq. 11)")
    ax.set_title(f"Episode return: {title}")
    ax.grid(alpha=0.3)
    write_figure(fig, path)


def plot_actuators(sequence: Sequence, layout: ActionLayout, path: Path, title: str) -> None:
    """Per slot of the sequence: mean thruster duty, mean |wheel voltage| / Vs, mean |dipole| / m_max."""
    plt = pyplot()
    thr, whl, mtq = layout.split(sequence.actions)
    slots = np.arange(1, len(sequence) + 1)
    fig, ax = plt.subplots(figsize=SIZE)
    width = 0.28
    ax.bar(slots - width, thr.mean(1), width, label="thrusters (mean duty)")
    ax.bar(slots, np.abs(whl).mean(1), width, label="wheels (mean |V| / Vs)")
    ax.bar(slots + width, np.abs(mtq).mean(1), width, label="magnetorquers (mean |m| / m_max)")
    ax.set_xlabel("slot")
    ax.set_ylabel("utilisation")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(slots)
    ax.set_title(f"Actuator utilisation of the best sequence: {title}")
    ax.legend(fontsize=8)
    write_figure(fig, path)
