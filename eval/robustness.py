"""Classifier accuracy against noise multipliers (paper 3.5, Figs. 17-18).

    python -m eval.robustness --run DIR [--multipliers 1,1.5,2,3,4,5] [--seeds 5] [--out DIR]

Fires the run's best sequence (``DIR/best_sequence.json``) at every candidate configuration with the
sensor noise (gyro white noise and bias) or, separately, the actuation noise (thruster, wheel and
magnetorquer output errors and the disturbance torque) multiplied, and classifies each response
with the run's classifier (``DIR/classifier.pt``, nearest barycenter). For each multiplier: the
accuracy over ``seeds`` x configurations x realisations responses and its 95% Wilson interval.

Writes ``robustness.csv`` (columns ``kind, multiplier, responses, correct, accuracy, ci_low,
ci_high``), ``robustness_sensor.png`` and ``robustness_actuation.png``. Seed 0 of each multiplier
reuses the classifier's held-out draws, so at 1x it reproduces the classifier's held-out accuracy.
Both kinds use the same draws (seeds), so their k-th responses differ only in the noise scaled: at
each multiplier the exact McNemar test of sensor against actuation noise is printed.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.stats import binomtest
from tqdm import tqdm

from agents.figures import pyplot
from agents.run_folder import RunError, TrainedRun, derived_output, load_run
from vecsim.episodes.calibration import HELD_OUT_SEED_OFFSET, sequence_responses
from vecsim.inputs.cli import UsageError, bounded_int, input_dir, interrupted, number_list, output_dir
from vecsim.inputs.files import replacing, write_figure
from vecsim.inputs.limits import NOISE_MULTIPLIER_RANGE
from vecsim.physics.noise import scale_noise

COLUMNS = ["kind", "multiplier", "responses", "correct", "accuracy", "ci_low", "ci_high"]


def wilson(correct: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval of the proportion ``correct`` of ``n`` (scipy's binomtest)."""
    interval = binomtest(correct, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(interval.low), float(interval.high)


def sweep(run: TrainedRun, multipliers: list[float], seeds: int, outcomes: dict | None = None) -> list[dict]:
    """The rows (``COLUMNS``) of the sweep; ``outcomes``, where given, receives each (kind,
    multiplier)'s right or wrong per response (bool array), in the order of the draws, which both
    kinds share (the same seeds: their k-th responses differ only in the noise scaled)."""
    manifest, scenario, sequence, classifier = run.manifest, run.scenario, run.sequence, run.classifier
    if not {"realisations", "seed"} <= set(classifier.calibration):
        raise RunError(
            f"{run.folder / 'classifier.pt'} was not calibrated by simulation (fitted from telemetry?)"
        )
    realisations = int(classifier.calibration["realisations"])
    rows = []
    # on stderr, and only where it is a terminal
    bar = tqdm(total=2 * len(multipliers) * seeds, unit="draw", disable=None, leave=False)
    for kind in ("sensor", "actuation"):
        for factor in multipliers:
            noisy = scale_noise(manifest, **{kind: factor})
            correct = total = 0
            right = []
            for k in range(seeds):
                bar.update()
                seed = classifier.calibration["seed"] + HELD_OUT_SEED_OFFSET + 1000 * k
                series, _ = sequence_responses(noisy, scenario, sequence, realisations, seed)
                flat = series.reshape(-1, *series.shape[2:])
                truth = torch.arange(series.shape[0]).repeat_interleave(realisations)
                guess = classifier.predict(flat)
                right.append((guess == truth).numpy())
                correct += int((guess == truth).sum())
                total += len(truth)
            if outcomes is not None:
                outcomes[(kind, factor)] = np.concatenate(right)
            low, high = wilson(correct, total)
            rows.append({"kind": kind, "multiplier": factor, "responses": total, "correct": correct,
                         "accuracy": correct / total, "ci_low": low, "ci_high": high})  # fmt: skip
    bar.close()
    return rows


def mcnemar(first: np.ndarray, second: np.ndarray) -> tuple[int, int, float]:
    """Exact McNemar test of two classifications of the same responses (bool (N,) each): the
    responses only the first gets right, only the second, and the two-sided p-value."""
    only_first, only_second = int((first & ~second).sum()), int((second & ~first).sum())
    if only_first + only_second == 0:
        return 0, 0, 1.0
    return only_first, only_second, float(binomtest(only_first, only_first + only_second).pvalue)


def plot(rows: list[dict], out: Path, name: str) -> None:
    """robustness_sensor.png and robustness_actuation.png in ``out``, titled with ``name`` (the run)."""
    plt = pyplot()
    for kind, title in (
        ("sensor", "Classifier accuracy vs sensor noise"),
        ("actuation", "Classifier accuracy vs actuation noise"),
    ):
        mine = [r for r in rows if r["kind"] == kind]
        x = [r["multiplier"] for r in mine]
        y = np.array([r["accuracy"] for r in mine])
        err = np.array(
            [[r["accuracy"] - r["ci_low"] for r in mine], [r["ci_high"] - r["accuracy"] for r in mine]]
        )
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3)
        ax.set_xlabel(f"{kind} noise multiplier (1 = training level)")
        ax.set_ylabel("accuracy (95% Wilson interval)")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{title}: {name}")
        ax.grid(alpha=0.3)
        write_figure(fig, out / f"robustness_{kind}.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eval.robustness", description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=input_dir, required=True, help="training output folder")
    parser.add_argument(
        "--multipliers", type=number_list(float, NOISE_MULTIPLIER_RANGE), default=[1, 1.5, 2, 3, 4, 5],
        help=f"noise multipliers, comma-separated, each in [{NOISE_MULTIPLIER_RANGE[0]:g}, "
        f"{NOISE_MULTIPLIER_RANGE[1]:g}] (default 1,1.5,2,3,4,5)",
    )  # fmt: skip
    parser.add_argument(
        "--seeds",
        type=bounded_int(1000),
        default=5,
        help="independent draws per multiplier, 1..1000 (default 5)",
    )
    parser.add_argument(
        "--out", type=output_dir, default=None, help="output folder (default: the run folder)"
    )
    args = parser.parse_args(argv)
    try:
        run = load_run(args.run)
        out = derived_output(args.run, args.out)  # before the sweep: a refusal comes first
        outcomes = {}
        rows = sweep(run, args.multipliers, args.seeds, outcomes)
        with replacing(out / "robustness.csv") as tmp, open(tmp, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        plot(rows, out, f"{args.run.resolve().name} ({run.scenario.name}, {run.manifest.name})")
    except (RunError, UsageError, OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(None)
    for r in rows:
        print(f"{r['kind']:<9} x{r['multiplier']:<4g} accuracy {r['accuracy']:.3f} "
              f"[{r['ci_low']:.3f}, {r['ci_high']:.3f}] over {r['responses']} responses")  # fmt: skip
    for factor in args.multipliers:  # paired: the same draws, the one noise or the other scaled
        sensor, actuation = outcomes[("sensor", factor)], outcomes[("actuation", factor)]
        b, c, p = mcnemar(sensor, actuation)
        print(f"x{factor:<4g} sensor against actuation, the same {len(sensor)} draws: {b} right only under "
              f"sensor noise, {c} only under actuation noise; exact McNemar p = {p:.2g}")  # fmt: skip
    print(f"-> {out / 'robustness.csv'}, robustness_sensor.png, robustness_actuation.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
