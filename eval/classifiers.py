"""Sequence x classifier: identification accuracy of soft-DTW, least squares and likelihood.

    python -m eval.classifiers --runs runs/default runs/prbs-10 ... [--noise 1,2,4]
        [--vary both|sensor|actuation] [--series 10] [--methods softdtw,lsq,likelihood,marginal]
        [--seed 0] [--assume-noise]
        [--uncertainty 0,0.5,1,2,4 [--plot accuracy.png]] [--paired] [--json]

Every folder is a training run or a folder of ``eval.excite`` (config.json, best_sequence.json,
classifier.pt). Its sequence is simulated (``vecsim.physics.simulate``) at every candidate
configuration, ``--series`` noisy spacecraft each, with the noise that ``--vary`` names (the
sensor's, the actuation's, or both, the default) multiplied by each ``--noise`` factor, and every
response is classified by each method: ``softdtw``, the folder's classifier (calibrated at 1x);
``lsq``, the least-squares inertia estimate (``vecsim.identification.least_squares``);
``likelihood``, the multiple-model likelihood (``vecsim.identification.likelihood``);
``marginal``, the same with the manifest's ``[uncertainty]`` integrated out; ``limit`` and
``limit-mc``, the Bayes classifier told each row's noise and hardware deviations, linearised and by
Monte Carlo over 2,000 hardware draws (``vecsim.identification.methods``). The other model-based
methods assume the manifest's 1x noise (``--assume-noise``: each row's).

``--uncertainty`` draws the truth outside the model: at each multiplier of the manifest's
``[uncertainty]`` section, the same ``--series`` spacecraft (``vecsim.physics.hardware``) with
hardware deviations of that size (bus inertia and centre of mass, thruster tilts, gyro scale and
misalignment, wheel axes), each spacecraft keeping its hardware through its configurations, while
every method keeps assuming the manifest.

For each: the accuracy of the nearest (most likely) configuration with its 95% Wilson interval;
the shares of responses the method's open set answers right, wrong (a known configuration, not
the true one) and "unknown" (chi-square or calibrated threshold); the sequence's slots, thruster
on-time (s at full output, all thrusters) and wheel energy (J), the means of the 1x responses.
Every method identifies the same responses, so ``--paired`` compares each with the first of
``--methods`` by the exact McNemar test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binom
from tqdm import tqdm

from agents.figures import pyplot
from agents.run_folder import RunError, load_run
from eval.robustness import mcnemar, wilson
from vecsim.identification.methods import HARDWARE_SEED, METHODS, TOLD, build_method
from vecsim.inputs.cli import (
    UsageError,
    bounded_int,
    input_dir,
    input_file,
    interrupted,
    number_list,
    output_file,
    replaceable,
    seed_int,
    writable_dir,
)
from vecsim.inputs.files import write_figure
from vecsim.inputs.scenario import candidate_stages
from vecsim.physics.hardware import draw_spacecraft
from vecsim.physics.noise import scale_noise
from vecsim.physics.simulate import simulate

VARIED = ("both", "sensor", "actuation")
COLUMNS = ["sequence", "method", "vary", "noise", "uncertainty", "responses", "correct", "accuracy",
           "ci_low", "ci_high", "right", "wrong", "unknown", "slots", "thruster_on_time_s",
           "wheel_energy_j", "ece", "reliability"]  # fmt: skip


def compare(
    folder: Path, noise: list[float], series: int, methods: list[str], seed: int, vary: str = "both",
    label: str | None = None, paired: bool = False, uncertainty: list[float] | None = None,
    assume_noise: bool = False,
) -> list[dict]:  # fmt: skip
    """The rows (``COLUMNS``) of one folder, with the noise ``vary`` names multiplied; ``label``
    names its sequence in the rows (default: the folder's name). ``paired``: each row also
    compares its method with the first of ``methods`` on the same responses (exact McNemar).
    ``uncertainty``: multipliers of the manifest's ``[uncertainty]``; each level simulates the same
    ``series`` spacecraft (``vecsim.physics.hardware``), each keeping its hardware through the
    configurations, with deviations of that size (row "uncertainty"); None: every recording draws
    its own output errors and the hardware is the manifest's (row "uncertainty" None).
    ``assume_noise``: the methods built from the manifest assume each level's noise (the
    manifest's times it), not the manifest's own; the run's soft-DTW classifier stays as it was
    calibrated."""
    run = load_run(folder)
    manifest, sequence, classifier = run.manifest, run.sequence, run.classifier
    stages = list(candidate_stages(run.scenario, manifest))
    candidates = [manifest.configuration(s) for s in stages]

    def made(m, model):  # the method, its probabilities fitted (soft-DTW: to the manifest's 1x)
        method = build_method(m, classifier, model, sequence, candidates)
        method.calibrate(manifest, sequence, candidates)
        return method

    identifiers = {m: made(m, manifest) for m in methods}
    told = {}  # the methods made from the manifest, told a level's noise, by noise multiplier
    levels = [(u, k) for u in (uncertainty or [None]) for k in noise]
    counts = {(m, *level): [0, 0, 0, 0] for m in methods for level in levels}  # nearest, total, right, wrong
    hits = {key: [] for key in counts}  # per response, in one order for every method
    confident = {key: [] for key in counts}  # per response, the probability of its answer
    usage = []
    # on stderr, and only where it is a terminal: one step per method and configuration at each level
    bar = tqdm(
        total=len(levels) * len(stages) * len(methods), desc=label or folder.name, disable=None, leave=False
    )
    for u, k in levels:
        noisy = scale_noise(
            manifest, sensor=k if vary != "actuation" else 1.0, actuation=k if vary != "sensor" else 1.0
        )
        craft = None if u is None else draw_spacecraft(noisy, series, seed + HARDWARE_SEED, u)
        if assume_noise and k not in told:
            told[k] = {m: identifiers[m] if m == "softdtw" else made(m, noisy) for m in methods}
        used = dict(told[k] if assume_noise else identifiers)
        for name in set(used) & set(TOLD):  # told the truth: this level's noise and hardware deviations
            used[name] = build_method(name, classifier, noisy, sequence, candidates, uncertainty=u or 0.0)
        for index, stage in enumerate(stages):
            out = simulate(
                noisy, stage, sequence, realisations=series, seed=seed + 1000 * index, spacecraft=craft
            )
            if k == 1.0 and u == (uncertainty or [None])[0]:
                usage.append((out["thruster_on_time"].sum(-1).mean(), out["wheel_energy"].sum(-1).mean()))
            t, rates = out["t"], out["omega_measured"]
            for name, method in used.items():
                results = method.identify(t, rates, out["wheel_speed"])
                bar.update(1)
                # the probability the method gives its own answer
                confident[(name, u, k)] += [
                    p[r["nearest"]] for p, r in zip(method.probabilities(results), results)
                ]
                tally = counts[(name, u, k)]
                for r in results:
                    hit = r["nearest"] == candidates[index].name
                    hits[(name, u, k)].append(hit)
                    tally[0] += hit
                    tally[2] += bool(hit and r["known"])
                    tally[3] += bool(r["known"] and not hit)
                tally[1] += len(results)
    bar.close()
    on_time, energy = (float(np.mean(v)) for v in zip(*usage)) if usage else (float("nan"),) * 2
    rows = []
    for (method, u, k), (correct, total, known_right, wrong) in counts.items():
        low, high = wilson(correct, total)
        rows.append({
            "sequence": label or folder.name, "method": method, "vary": vary, "noise": k, "uncertainty": u,
            "responses": total, "correct": correct,
            "accuracy": correct / total, "ci_low": low, "ci_high": high,
            "right": known_right / total, "wrong": wrong / total,
            "unknown": 1.0 - (known_right + wrong) / total,
            "slots": len(sequence),
            "thruster_on_time_s": on_time, "wheel_energy_j": energy,
            **reliability(np.array(confident[(method, u, k)]), np.array(hits[(method, u, k)])),
        })  # fmt: skip
        if paired:
            this, first = np.array(hits[(method, u, k)]), np.array(hits[(methods[0], u, k)])
            only_this, only_first, p = mcnemar(this, first)
            rows[-1].update({"against": methods[0], "only_this": only_this, "only_against": only_first,
                             "p_mcnemar": p})  # fmt: skip
    return rows


RELIABILITY_BINS = 10  # of equal width in the answer's probability, as Guo et al. (2017) draw them


def reliability(confidence: np.ndarray, correct: np.ndarray) -> dict:
    """The expected calibration error of the probabilities ``confidence`` (n,) that the method gave
    its answers, against whether they were right (``correct`` (n,)): the bins' |accuracy - mean
    confidence| weighted by their share of the responses; and the bins, [count, mean confidence,
    accuracy]."""
    edges = np.linspace(0.0, 1.0, RELIABILITY_BINS + 1)
    which = np.clip(np.searchsorted(edges, confidence, side="right") - 1, 0, RELIABILITY_BINS - 1)
    bins, ece = [], 0.0
    for b in range(RELIABILITY_BINS):
        inside = which == b
        n = int(inside.sum())
        conf = float(confidence[inside].mean()) if n else None
        acc = float(correct[inside].mean()) if n else None
        bins.append([n, conf, acc])
        ece += n / len(confidence) * abs(acc - conf) if n else 0.0
    return {"ece": ece, "reliability": bins}


def chance_ece(bins: list) -> float:
    """The expected calibration error that a perfectly calibrated method shows on as few responses
    as ``reliability``'s ``bins`` hold, from sampling alone: each bin's expected |k/n - p| for k
    right of n, binomial at its mean confidence p, weighted as the ECE is. An ECE near it is as
    calibrated as the responses can show."""
    total = sum(n for n, _, _ in bins)
    expected = 0.0
    for n, p, _ in bins:
        if n:
            k = np.arange(n + 1)
            expected += n / total * float((binom.pmf(k, n, p) * np.abs(k / n - p)).sum())
    return expected


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.classifiers", description=__doc__.split("\n\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--runs", type=input_dir, nargs="+", help="run or excitation folders")
    source.add_argument(
        "--rows", type=input_file, default=None,
        help="print (and --plot) the rows an earlier --json wrote, without measuring them again",
    )  # fmt: skip
    parser.add_argument(
        "--noise", type=number_list(), default=[1.0, 2.0, 4.0],
        help="multipliers of the noise --vary names (default 1,2,4)",
    )  # fmt: skip
    parser.add_argument(
        "--vary", choices=VARIED, default="both",
        help="which noise --noise multiplies: the gyro's (sensor), the actuators' output errors and the "
        "disturbance torque (actuation), or both together (default both); the other stays at 1x",
    )  # fmt: skip
    parser.add_argument(
        "--series",
        type=bounded_int(10_000),
        default=10,
        help="responses per configuration, 1..10000 (default 10)",
    )
    parser.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated, of {', '.join(METHODS)} (default all)"
    )
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the simulated responses (default 0)"
    )
    parser.add_argument(
        "--paired", action="store_true",
        help="also every method against the first of --methods on the same responses: the responses "
        "only one of the two gets right, and the exact McNemar test's p-value",
    )  # fmt: skip
    parser.add_argument(
        "--uncertainty", type=number_list(zero=True), default=None,
        help="multipliers of the manifest's [uncertainty] section, the hardware the methods do not know "
        "(0: the manifest exact, 1: its reference level, docs/MODEL.md): at each, the same --series "
        "spacecraft, each keeping its hardware through its configurations (default: none; every "
        "recording draws its own output errors, the hardware is the manifest's)",
    )  # fmt: skip
    parser.add_argument(
        "--plot", type=output_file(".png", ".pdf", ".svg"), default=None,
        help="also draw the nearest configuration's accuracy against --uncertainty, a line per method "
        "and a panel per sequence and noise (needs two --uncertainty values or more)",
    )  # fmt: skip
    parser.add_argument(
        "--reliability", type=output_file(".png", ".pdf", ".svg"), default=None,
        help="also draw the reliability diagrams: each method's accuracy against the probability of its "
        "answer, a panel per sequence and noise (at --uncertainty 1 where given, else at the first value)",
    )  # fmt: skip
    parser.add_argument(
        "--assume-noise", action="store_true",
        help="the methods that are built from the manifest (lsq, likelihood, marginal, softdtw-hw) assume "
        "each row's noise, the manifest's times --noise, their open sets with it (default: the "
        "manifest's own noise; the run's soft-DTW classifier stays as calibrated, at 1x)",
    )  # fmt: skip
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing --plot or --reliability file"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    return parser


def plot_uncertainty(rows: list[dict], path: Path) -> None:
    """Nearest-right accuracy with its 95% interval against the uncertainty multiplier: a line per
    method, a panel per sequence and noise multiplier."""
    plt = pyplot()
    panels = list(dict.fromkeys((r["sequence"], r["noise"]) for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    columns = min(3, len(panels))
    lines = -(-len(panels) // columns)
    fig, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 3.2 * lines), squeeze=False)
    for ax, (sequence, noise) in zip(axes.flat, panels):
        for method in methods:
            mine = [r for r in rows if (r["sequence"], r["noise"], r["method"]) == (sequence, noise, method)]
            u = [r["uncertainty"] for r in mine]
            accuracy = np.array([r["accuracy"] for r in mine])
            band = np.array([[r["accuracy"] - r["ci_low"], r["ci_high"] - r["accuracy"]] for r in mine]).T
            ax.errorbar(u, accuracy, yerr=band, marker="o", ms=3, capsize=2, label=method)
        ax.axhline(0.95, color="0.6", lw=0.6, ls="--")
        ax.set_title(f"{sequence}, {noise:g}x noise", fontsize=9)
        ax.set_xlabel("uncertainty (x reference)")
        ax.set_ylabel("nearest configuration right")
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    write_figure(fig, path)


def measure(args, methods: list[str]) -> list[dict]:
    """The rows of every ``--runs`` folder (``compare``)."""
    if 1.0 not in args.noise:
        raise UsageError("--noise must include 1 (the sequence's usage is measured there)")
    resolved = [folder.resolve() for folder in args.runs]
    twice = [args.runs[k] for k, folder in enumerate(resolved) if folder in resolved[:k]]
    if twice:
        raise UsageError(f"--runs: {twice[0]} is given twice (its rows would be counted twice)")
    names = [folder.name for folder in args.runs]  # rows by the name, by the path where two share one
    labels = [name if names.count(name) == 1 else str(folder) for name, folder in zip(names, args.runs)]
    return [
        row
        for folder, label in zip(args.runs, labels)
        for row in compare(
            folder, args.noise, args.series, methods, args.seed, args.vary, label, args.paired,
            args.uncertainty, args.assume_noise,
        )
    ]  # fmt: skip


def read_rows(path: Path) -> list[dict]:
    """The rows an earlier ``--json`` printed, refused (UsageError) when they are not."""
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise UsageError(
            f"--rows {path}: not the JSON of eval.classifiers --json ({type(err).__name__})"
        ) from None
    if (
        not isinstance(rows, list)
        or not rows
        or not all(isinstance(r, dict) and set(COLUMNS) <= r.keys() for r in rows)
    ):
        raise UsageError(
            f"--rows {path}: not the rows of eval.classifiers --json (each with {', '.join(COLUMNS)})"
        )
    return rows


def plot_reliability(rows: list[dict], path: Path) -> None:
    """Reliability diagrams: each bin's accuracy against its mean probability of the answer, a line per
    method, a panel per sequence and noise, at the reference uncertainty (1x) where the rows hold
    it, else at their first level; the diagonal is a calibrated method."""
    plt = pyplot()
    levels = list(dict.fromkeys(r["uncertainty"] for r in rows))
    at = 1.0 if 1.0 in levels else levels[0]
    panels = list(
        dict.fromkeys((r["sequence"], r["noise"], r["uncertainty"]) for r in rows if r["uncertainty"] == at)
    )
    columns = min(3, len(panels))
    lines = -(-len(panels) // columns)
    fig, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 3.6 * lines), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        for r in (r for r in rows if (r["sequence"], r["noise"], r["uncertainty"]) == panel):
            filled = [(conf, acc) for _, conf, acc in r["reliability"] if conf is not None]
            ax.plot(
                *zip(*filled),
                marker="o",
                ms=3,
                label=f"{r['method']} (ECE {r['ece']:.3f}, chance {chance_ece(r['reliability']):.3f})",
            )
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.6, ls="--")
        level = "" if panel[2] is None else f", uncertainty {panel[2]:g}x"
        ax.set_title(f"{panel[0]}, {panel[1]:g}x noise{level}", fontsize=9)
        ax.set_xlabel("probability of the answer (bin mean)")
        ax.set_ylabel("answers right")
        ax.set_xlim(0.0, 1.02)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    write_figure(fig, path)


def print_table(rows: list[dict]) -> None:
    """The rows as a Markdown table; an uncertainty column and the paired test where they hold them."""
    hardware, paired = rows[0]["uncertainty"] is not None, "p_mcnemar" in rows[0]
    against = f" only it / only {rows[0]['against']} (McNemar p) |" if paired else ""
    print(f"| sequence | method | {rows[0]['vary']} noise |{' uncertainty |' * hardware} accuracy (95% CI) | "
          f"right / wrong / unknown | ECE (chance) | slots | thruster s | wheel J |{against}")  # fmt: skip
    print("| --- " * (9 + hardware + paired) + "|")
    for r in rows:
        level = f" {r['uncertainty']:g}x |" if hardware else ""
        pair = f" {r['only_this']} / {r['only_against']} ({r['p_mcnemar']:.2g}) |" if paired else ""
        print(f"| {r['sequence']} | {r['method']} | {r['noise']:g}x |{level} {r['accuracy']:.3f} "
              f"({r['ci_low']:.3f}-{r['ci_high']:.3f}) | {r['right']:.2f} / {r['wrong']:.2f} / "
              f"{r['unknown']:.2f} | {r['ece']:.3f} ({chance_ece(r['reliability']):.3f}) | {r['slots']} | "
              f"{r['thruster_on_time_s']:.1f} | {r['wheel_energy_j']:.0f} |{pair}")  # fmt: skip


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        unknown = [m for m in methods if m not in METHODS]
        if unknown or not methods:
            raise UsageError(f"--methods: {unknown or methods} not among {', '.join(METHODS)}")
        if len(set(methods)) < len(methods):
            raise UsageError(f"--methods: {args.methods!r} names a method twice (it would be counted twice)")
        if args.plot is not None:
            if args.rows is None and len(args.uncertainty or []) < 2:
                raise UsageError("--plot draws accuracy against --uncertainty: give two values or more")
            replaceable(args.plot, args.overwrite, "--plot")
        if args.reliability is not None:
            replaceable(args.reliability, args.overwrite, "--reliability")
        rows = measure(args, methods) if args.rows is None else read_rows(args.rows)
        if args.reliability is not None:
            writable_dir(args.reliability.parent, "--reliability")
            plot_reliability(rows, args.reliability)
        if args.plot is not None:
            if len({r["uncertainty"] for r in rows}) < 2:
                raise UsageError(f"--plot: the rows of {args.rows} hold fewer than two --uncertainty values")
            writable_dir(args.plot.parent, "--plot")
            plot_uncertainty(rows, args.plot)
    except (RunError, UsageError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(None)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
