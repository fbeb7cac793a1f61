"""Sequence x classifier: identification accuracy of soft-DTW, least squares and likelihood.

    python -m eval.classifiers --runs runs/default runs/prbs-10 ... [--noise 1,2,4]
        [--vary both|sensor|actuation] [--series 10] [--methods softdtw,lsq,likelihood] [--seed 0] [--json]

Every folder is a training run or a folder of ``eval.excite`` (config.json, best_sequence.json,
classifier.pt). Its sequence is simulated (``vecsim.physics.simulate``) at every candidate configuration,
``--series`` noisy spacecraft each, with the noise that ``--vary`` names (the sensor's, the
actuation's, or both, the default) multiplied by each ``--noise`` factor, and every response is
classified by each method: ``softdtw``, the folder's classifier (calibrated at 1x); ``lsq``, the
least-squares inertia estimate (``vecsim.identification.least_squares``); ``likelihood``, the multiple-model
likelihood (``vecsim.identification.likelihood``). The classical methods assume the manifest's 1x noise too.
For each: the accuracy of the nearest (most likely) configuration with its 95% Wilson interval, the
share of responses the method's open set calls "unknown" (chi-square or calibrated threshold), and
the sequence's slots, thruster on-time (s at full output, all thrusters) and wheel energy (J), the
means of the 1x responses. Every method identifies the same responses, so ``--paired`` compares
each with the first of ``--methods`` by the exact McNemar test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.run_folder import RunError, load_run
from eval.robustness import mcnemar, wilson
from vecsim.identification.methods import METHODS, build_method
from vecsim.inputs.cli import UsageError, bounded_int, input_dir, interrupted, number_list, seed_int
from vecsim.inputs.scenario import candidate_stages
from vecsim.physics.noise import scale_noise
from vecsim.physics.simulate import simulate

VARIED = ("both", "sensor", "actuation")
COLUMNS = ["sequence", "method", "vary", "noise", "responses", "correct", "accuracy", "ci_low", "ci_high",
           "unknown", "slots", "thruster_on_time_s", "wheel_energy_j"]  # fmt: skip


def compare(
    folder: Path, noise: list[float], series: int, methods: list[str], seed: int, vary: str = "both",
    label: str | None = None, paired: bool = False,
) -> list[dict]:  # fmt: skip
    """The rows (``COLUMNS``) of one folder, with the noise ``vary`` names multiplied; ``label``
    names its sequence in the rows (default: the folder's name). ``paired``: each row also
    compares its method with the first of ``methods`` on the same responses (exact McNemar)."""
    run = load_run(folder)
    manifest, sequence, classifier = run.manifest, run.sequence, run.classifier
    stages = list(candidate_stages(run.scenario, manifest))
    candidates = [manifest.configuration(s) for s in stages]
    identifiers = {m: build_method(m, classifier, manifest, sequence, candidates) for m in methods}
    counts = {(m, k): [0, 0, 0] for m in methods for k in noise}
    right = {(m, k): [] for m in methods for k in noise}  # per response, in one order for every method
    usage = []
    for k in noise:
        noisy = scale_noise(
            manifest, sensor=k if vary != "actuation" else 1.0, actuation=k if vary != "sensor" else 1.0
        )
        for index, stage in enumerate(stages):
            out = simulate(noisy, stage, sequence, realisations=series, seed=seed + 1000 * index)
            if k == 1.0:
                usage.append((out["thruster_on_time"].sum(-1).mean(), out["wheel_energy"].sum(-1).mean()))
            t, rates = out["t"], out["omega_measured"]
            for name, method in identifiers.items():
                results = method.identify(t, rates, out["wheel_speed"])
                tally = counts[(name, k)]
                right[(name, k)] += [r["nearest"] == candidates[index].name for r in results]
                tally[0] += sum(r["nearest"] == candidates[index].name for r in results)
                tally[1] += len(results)
                tally[2] += sum(not r["known"] for r in results)
    on_time, energy = (float(np.mean(u)) for u in zip(*usage)) if usage else (float("nan"),) * 2
    rows = []
    for (method, k), (correct, total, unknown) in counts.items():
        low, high = wilson(correct, total)
        rows.append({
            "sequence": label or folder.name, "method": method, "vary": vary, "noise": k, "responses": total,
            "correct": correct,
            "accuracy": correct / total, "ci_low": low, "ci_high": high, "unknown": unknown / total,
            "slots": len(sequence),
            "thruster_on_time_s": on_time, "wheel_energy_j": energy,
        })  # fmt: skip
        if paired:
            this, first = np.array(right[(method, k)]), np.array(right[(methods[0], k)])
            only_this, only_first, p = mcnemar(this, first)
            rows[-1].update({"against": methods[0], "only_this": only_this, "only_against": only_first,
                             "p_mcnemar": p})  # fmt: skip
    return rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.classifiers", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=input_dir, nargs="+", required=True, help="run or excitation folders")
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
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        unknown = [m for m in methods if m not in METHODS]
        if unknown or not methods:
            raise UsageError(f"--methods: {unknown or methods} not among {', '.join(METHODS)}")
        if len(set(methods)) < len(methods):
            raise UsageError(f"--methods: {args.methods!r} names a method twice (it would be counted twice)")
        if 1.0 not in args.noise:
            raise UsageError("--noise must include 1 (the sequence's usage is measured there)")
        resolved = [folder.resolve() for folder in args.runs]
        twice = [args.runs[k] for k, folder in enumerate(resolved) if folder in resolved[:k]]
        if twice:
            raise UsageError(f"--runs: {twice[0]} is given twice (its rows would be counted twice)")
        names = [folder.name for folder in args.runs]  # rows by the name, by the path where two share one
        labels = [name if names.count(name) == 1 else str(folder) for name, folder in zip(names, args.runs)]
        rows = [
            row
            for folder, label in zip(args.runs, labels)
            for row in compare(
                folder, args.noise, args.series, methods, args.seed, args.vary, label, args.paired
            )
        ]
    except (RunError, UsageError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(None)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    noise = f"{args.vary} noise"
    against = f" only it / only {methods[0]} (McNemar p) |" if args.paired else ""
    head = f"| sequence | method | {noise} | accuracy (95% CI) | unknown | slots | thruster s | wheel J |"
    print(head + against)
    print("| --- | --- | --- | --- | --- | --- | --- | --- |" + (" --- |" if args.paired else ""))
    for r in rows:
        pair = f" {r['only_this']} / {r['only_against']} ({r['p_mcnemar']:.2g}) |" if args.paired else ""
        print(f"| {r['sequence']} | {r['method']} | {r['noise']:g}x | {r['accuracy']:.3f} "
              f"({r['ci_low']:.3f}-{r['ci_high']:.3f}) | {r['unknown']:.2f} | {r['slots']} | "
              f"{r['thruster_on_time_s']:.1f} | {r['wheel_energy_j']:.0f} |{pair}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
