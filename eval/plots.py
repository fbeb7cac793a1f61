"""The paper's figures for a training run.

    python -m eval.plots --run DIR [--out DIR] [--prefix NAME_] [--realisations 10] [--seed 3]

Writes, each 1000 x 700 pixels, with the run's folder name, scenario and manifest in the title:

* ``responses.png``: the responses of every candidate configuration to the run's best sequence,
  ``realisations`` noisy spacecraft each, as the classifier sees them (1 s means of the gyro rates,
  relative to the first, mrad/s), one colour per configuration (paper Figs. 6 and 8);
* ``barycenters.png``: the classifier's barycenter of each configuration (paper Figs. 7 and 9);
* ``reward.png`` and ``actuators.png``: mean episode reward against frames and the sequence's
  actuator utilisation per slot (paper Figs. 11-16), from ``metrics.csv`` and ``best_sequence.json``;
  a folder without ``metrics.csv`` (a designed sequence, ``agents.design``, or a standard
  excitation, ``eval.excite``) gets the other three.

``--prefix`` goes before each file name (``make figures`` writes every run's figures into one
folder).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from agents.figures import SIZE, plot_actuators, plot_reward, pyplot
from agents.metrics import read_metrics
from agents.run_folder import RunError, derived_output, load_run
from vecsim.episodes.calibration import sequence_responses
from vecsim.inputs.action import AXES, ActionLayout
from vecsim.inputs.cli import UsageError, input_dir, output_dir, positive_int, seed_int
from vecsim.inputs.files import write_figure


def plot_series(series: np.ndarray, names: list[str], sample_hz: float, title: str, path: Path) -> None:
    """series (C, R, T, 3) mrad/s, one colour per configuration c; R = 1 draws bold lines."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=SIZE, sharex=True)
    axes[0].set_title(title)
    t = (np.arange(series.shape[2]) + 1) / sample_hz
    style = dict(lw=1.5) if series.shape[1] == 1 else dict(lw=0.7, alpha=0.5)
    for c, name in enumerate(names):
        for r in range(series.shape[1]):
            for k, ax in enumerate(axes):
                label = name if (r == 0 and k == 0) else None
                ax.plot(t, series[c, r, :, k], color=f"C{c}", label=label, **style)
    for k, ax in enumerate(axes):
        ax.set_ylabel(f"d omega_{AXES[k]} [mrad/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    write_figure(fig, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eval.plots", description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=input_dir, required=True, help="training output folder")
    parser.add_argument("--out", type=output_dir, default=None, help="output folder (default: the run's)")
    parser.add_argument("--prefix", default="", help="put before every file name (default none)")
    parser.add_argument(
        "--realisations", type=positive_int, default=10, help="responses per configuration (default 10)"
    )
    parser.add_argument("--seed", type=seed_int, default=3, help="seed of the plotted responses")
    args = parser.parse_args(argv)
    if "/" in args.prefix or "\\" in args.prefix or len(args.prefix) > 100 or not args.prefix.isprintable():
        parser.error(
            f"argument --prefix: a file name prefix (printable, no path, at most 100 characters), got "
            f"{args.prefix!r}"
        )
    try:
        run = load_run(args.run)
        out = derived_output(args.run, args.out)
        rows = read_metrics(args.run / "metrics.csv")  # [] when there is none; load_run checked it
        series, _ = sequence_responses(run.manifest, run.scenario, run.sequence, args.realisations, args.seed)
        clf = run.classifier
        name = f"{args.run.resolve().name} ({run.scenario.name}, {run.manifest.name})"
        paths = {
            k: out / f"{args.prefix}{k}.png" for k in ("responses", "barycenters", "reward", "actuators")
        }
        title = f"Responses of every configuration to the sequence (classifier input): {name}"
        plot_series(series.numpy(), clf.configurations, clf.sample_hz, title, paths["responses"])
        plot_series(clf.barycenters.numpy()[:, None], clf.configurations, clf.sample_hz,
                    f"Soft-DTW barycenters of the configurations: {name}", paths["barycenters"])  # fmt: skip
        if rows:
            plot_reward(rows, paths["reward"], name)
        else:
            del paths["reward"]
        plot_actuators(run.sequence, ActionLayout.of(run.manifest), paths["actuators"], name)
    except (RunError, UsageError, OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{', '.join(p.name for p in paths.values())} -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
