"""Identify a deployer's configuration from gyro telemetry recorded while a sequence was fired.

    python -m eval.identify classify --run DIR --telemetry FILE [--method softdtw|lsq|likelihood|marginal]
        [--json]
    python -m eval.identify classify --classifier classifier.pt --telemetry FILE [--json]
    python -m eval.identify fit --telemetry A.csv B.csv ... --labels NAME_A NAME_B ... --out classifier.pt

Telemetry is a CSV with header ``t,wx,wy,wz`` (s since the sequence started, rad/s in body axes),
or the npz that ``python -m vecsim.physics.simulate`` writes (``t`` and ``omega_measured``; each realisation
is classified). The rates are preprocessed exactly as in training (``vecsim.identification.classifier``:
means over each period of the classifier's sample rate, relative to the first, scaled), then
compared with each configuration's barycenter by soft-DTW. The answer is the nearest
configuration, its margin over the second nearest, and, when even the nearest is farther than the
classifier's threshold (calibrated on held-out responses, ``vecsim.episodes.calibration``), "unknown": no
known configuration matches, for example a payload of the wrong mass.

``--method lsq`` is classical identification instead (``vecsim.identification.least_squares``): the inertia
is estimated by least squares on Euler's equation from the gyro rates, the wheel speeds (the
telemetry must hold them: ``wheel_speed`` in the npz, columns ``wheel1..wheelM`` rad/s relative to
the body in the CSV) and the commanded sequence (the run's, or the one the classifier file was
calibrated for, with its manifest); the answer is the configuration nearest in Mahalanobis
distance, "unknown" beyond the chi-square quantile ``1 - --alpha``, and the estimate with its
1-sigma, which also describes a configuration that is not in the manifest. ``--method
likelihood`` (``vecsim.identification.likelihood``) simulates every configuration under the sequence, with the
response changes of each actuation error and of the initial rate, and answers the most likely
given the gyro noise, "unknown" when even its chi-square statistic is beyond the quantile
``1 - --alpha``; it needs no wheel speeds. ``--method marginal`` is the same likelihood with the
hardware deviations of the manifest's ``[uncertainty]`` section (bus inertia and centre of mass,
thruster and wheel tilts, gyro scale and misalignment) integrated out at their stated size: the
method for a spacecraft that does not match its manifest exactly; ``--method lsq-hw`` and
``softdtw-hw`` are least squares and the soft-DTW classifier that allow for it too.

``fit`` builds a classifier from recorded, labelled responses alone (the paper's telemetry case,
where the sequence cannot be changed): one barycenter per label, and the open-set threshold from
those same responses (``vecsim.identification.classifier.open_set_threshold``), at least 2 of each label.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from agents.run_folder import RunError, TrainedRun, load_run, run_owning
from vecsim.identification.classifier import BarycenterClassifier, ClassifierError
from vecsim.identification.least_squares import PARAMETERS, inertia_parameters
from vecsim.identification.methods import METHODS, TOLD, SoftDTW, build_method
from vecsim.identification.preprocessing import TelemetryError, telemetry_series
from vecsim.identification.telemetry import check_rates, read_telemetry, read_wheel_speeds
from vecsim.inputs.cli import (
    UsageError,
    bounded_float,
    input_dir,
    input_file,
    output_file,
    positive_float,
    replaceable,
    writable_dir,
)
from vecsim.inputs.limits import MAX_GAMMA, MAX_SERIES, MIN_GAMMA, RATE_SCALE_RANGE
from vecsim.inputs.manifest import ManifestError, load_manifest, reachable_rate
from vecsim.inputs.scenario import load_scenario
from vecsim.inputs.sequence import SequenceError, parse_sequence


def recorded_elsewhere(path: Path, run: TrainedRun | None, classifier: BarycenterClassifier) -> str | None:
    """An npz of ``vecsim.physics.simulate`` names the manifest it was simulated with (its
    content digest): a note where it is not the run's, or the classifier's calibration's (an
    off-nominal spacecraft simulated on purpose, or the recording of another one), else None. A
    CSV carries no such name."""
    if path.suffix.lower() != ".npz":
        return None
    with np.load(path, allow_pickle=False) as data:  # read_telemetry has read it already
        if "manifest_digest" not in data.files:
            return None
        name = str(data["manifest"]) if "manifest" in data.files else "?"
        digest = str(data["manifest_digest"])
    if run is not None:
        expected, whose = run.manifest.digest, f"{run.manifest.name}, the run's"
    else:
        expected = classifier.calibration.get("manifest_digest")
        whose = f"{classifier.calibration.get('manifest', '?')}, the classifier's"
    if expected and digest != expected:
        return (
            f"{path}: simulated with the manifest {name} (content {digest}), not with {whose} "
            f"({expected}): a spacecraft other than the one the classifier knows"
        )
    return None


def recording_manifest(run: TrainedRun | None, classifier: BarycenterClassifier):
    """The manifest the telemetry should come from: the run's, or the one the classifier was
    calibrated on where it still loads; None for a classifier fitted from telemetry alone."""
    if run is not None:
        return run.manifest
    source = classifier.calibration.get("manifest")
    try:
        return load_manifest(source) if isinstance(source, str) else None
    except ManifestError:
        return None


MIN_RESPONSES = 2  # per configuration, for ``fit``: one response has no spread to widen the threshold by


def check_output(path: Path, overwrite: bool) -> None:
    """Refuse (UsageError) an existing ``--out`` without ``--overwrite``, and a file of a run
    folder's own (``checkpoint.pt``, ``classifier.pt``, ... beside a ``config.json``) even with it:
    the run's command writes those, and a classifier put there would no longer belong to the run."""
    owner = run_owning(path)
    if owner is not None:
        raise UsageError(
            f"--out {path}: {owner[1]} is a file of the run in {owner[0]}, which its own command writes; "
            "give another --out"
        )
    replaceable(path, overwrite, "--out")


def fit(args) -> int:
    """``fit``: one barycenter per label of the telemetry files, written to ``--out``."""
    if len(args.labels) != len(args.telemetry):
        raise TelemetryError(f"{len(args.telemetry)} telemetry files but {len(args.labels)} labels")
    if not all(label.strip() for label in args.labels):
        raise UsageError(f"--labels: a configuration name must not be empty, got {args.labels}")
    odd = [label for label in args.labels if len(label) > 100 or not label.isprintable()]
    if odd:
        raise UsageError(
            f"--labels: a configuration name is printable text of at most 100 characters, got {odd[0]!r}"
        )
    check_output(args.out, args.overwrite)
    if len(set(args.labels)) < 2:
        raise UsageError(
            "--labels: a classifier tells configurations apart, so it needs at least 2; got only "
            f"{args.labels[0]!r}"
        )
    files = [path.resolve() for path in args.telemetry]
    twice = [args.telemetry[k] for k, path in enumerate(files) if path in files[:k]]
    if twice:
        raise UsageError(f"--telemetry: {twice[0]} is given twice: a copy of a response is not a second one")
    samples = args.duration * args.sample_hz
    if not samples <= MAX_SERIES:
        raise UsageError(
            f"--duration {args.duration:g} s at --sample-hz {args.sample_hz:g} is {samples:g} classifier "
            f"samples; at most {MAX_SERIES:,} (soft-DTW costs their square)"
        )
    if abs(samples - round(samples)) > 1e-9 * max(1.0, samples) or round(samples) < 1:
        raise UsageError(
            f"--duration {args.duration:g} s is not a whole number of classifier samples at --sample-hz "
            f"{args.sample_hz:g} ({samples:g})"
        )
    groups: dict = {}
    for path, label in zip(args.telemetry, args.labels):
        t, rates = read_telemetry(path)
        groups.setdefault(label, []).append(
            telemetry_series(t, rates, args.duration, args.sample_hz, args.rate_scale, str(path))
        )
    few = {label: sum(len(s) for s in parts) for label, parts in groups.items()}
    few = {label: n for label, n in few.items() if n < MIN_RESPONSES}
    if few:  # the threshold is the largest distance plus its spread over the responses
        raise UsageError(
            f"--labels: responses per configuration {few}; the open-set threshold needs at least "
            f"{MIN_RESPONSES} of each (a telemetry file may hold several)"
        )
    lengths = {s.shape[1] for parts in groups.values() for s in parts}
    if len(lengths) != 1:
        raise TelemetryError(f"all telemetry must give series of one length, got {sorted(lengths)}")
    X = torch.cat([s for parts in groups.values() for s in parts])
    y = [label for label, parts in groups.items() for s in parts for _ in range(len(s))]
    if len(torch.unique(X.flatten(1), dim=0)) < len(X):
        raise TelemetryError(
            "--telemetry: two of the responses are identical to the last digit: a copy of a recording is "
            "not a second response (noise makes every real one differ)"
        )
    try:
        classifier = BarycenterClassifier.fit(
            X, y, gamma=args.gamma, sample_hz=args.sample_hz, rate_scale=args.rate_scale,
            duration=args.duration,
        )  # fmt: skip
    except ValueError as err:
        raise TelemetryError(f"--telemetry: {err}") from None
    fewest = min(Counter(y).values())
    if fewest < 20:  # a fresh response passes the largest of n exchangeable ones with probability 1/(n + 1)
        print(
            f"note: the threshold comes from {fewest} responses of a configuration: a fresh response of the "
            f"right configuration lies beyond the largest of them with probability 1/{fewest + 1} before the "
            "widening, and may be answered unknown; 20 or more responses of each make that rarer",
            file=sys.stderr,
        )
    writable_dir(args.out.parent, "--out")
    classifier.save(args.out)
    print(f"classifier of {len(groups)} configurations ({', '.join(groups)}), threshold "
          f"{classifier.threshold:.4g} -> {args.out}")  # fmt: skip
    return 0


def identification_method(args, classifier: BarycenterClassifier, run: TrainedRun | None):
    """The ``--method`` over the classifier's configurations, with the sequence and manifest of
    the ``run`` (or of the classifier's calibration) for the classical methods."""
    if args.method == "softdtw":
        return SoftDTW(classifier)
    if run is not None:
        manifest, sequence = run.manifest, run.sequence
    else:
        source = classifier.calibration.get("manifest")
        if not classifier.sequence or not isinstance(source, str):
            raise UsageError(
                f"{args.classifier}: --method {args.method} needs the sequence and manifest the telemetry "
                "was recorded with; this classifier file was fitted from telemetry alone and names neither "
                "(use --run)"
            )
        manifest = load_manifest(source)
        sequence = parse_sequence(classifier.sequence, manifest, source=str(args.classifier))
    known = {c.name: c for c in manifest.configurations}
    candidates = [known[name] for name in classifier.configurations if name in known]
    return build_method(args.method, classifier, manifest, sequence, candidates, alpha=args.alpha)


def identify(method, path: Path, t: np.ndarray, rates: np.ndarray) -> list[dict]:
    """``method``'s answers for the telemetry of ``path``, read with its wheel speeds where the
    method needs them; the method's refusals as TelemetryError naming the file."""
    speeds = read_wheel_speeds(path, method.manifest.n_wheels) if method.needs_wheel_speeds else None
    try:
        return method.identify(t, rates, speeds, source=str(path))
    except TelemetryError:
        raise
    except torch.linalg.LinAlgError:
        raise TelemetryError(
            f"{path}: the telemetry does not excite the inertia (singular normal equations)"
        ) from None
    except ValueError as err:
        raise TelemetryError(f"{path}: {err}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.identify", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("classify", help="which configuration produced this telemetry")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", type=input_dir, help="training output folder holding classifier.pt")
    source.add_argument("--classifier", type=input_file, help="a classifier.pt file")
    p.add_argument(
        "--telemetry", type=input_file, required=True, help="CSV t,wx,wy,wz (s, rad/s) or a simulate npz"
    )
    p.add_argument(
        "--method", choices=[m for m in METHODS if m not in TOLD], default="softdtw",  # limit: told the truth
        help="softdtw: the soft-DTW barycenter classifier (default); lsq: least-squares inertia "
        "estimate and the nearest configuration in Mahalanobis distance (needs wheel speeds); "
        "likelihood: the configuration whose simulated response is the most likely (multiple models); "
        "marginal: the same with the manifest's [uncertainty] (the hardware it does not know) integrated "
        "out",
    )  # fmt: skip
    p.add_argument(
        "--alpha", type=bounded_float(0.5), default=1e-3,
        help="lsq, likelihood: beyond the chi-square quantile 1 - ALPHA the answer is unknown "
        "(default %(default)s)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("fit", help="build a classifier from labelled telemetry alone")
    p.add_argument("--telemetry", type=input_file, nargs="+", required=True, help="telemetry files")
    p.add_argument(
        "--labels", nargs="+", required=True,
        help="configuration name of each file; at least 2 responses of each configuration in all",
    )  # fmt: skip
    p.add_argument(
        "--duration", type=positive_float, required=True,
        help="s of actuation the telemetry covers, a whole number of classifier samples",
    )  # fmt: skip
    trained = load_scenario("speed").classifier  # the defaults are the training's
    p.add_argument(
        "--gamma",
        type=bounded_float(MAX_GAMMA, MIN_GAMMA),
        default=trained.gamma,
        help=f"soft-DTW gamma, in [{MIN_GAMMA:g}, {MAX_GAMMA:g}] (default %(default)s)",
    )
    p.add_argument(
        "--sample-hz",
        type=positive_float,
        default=trained.sample_hz,
        help="classifier rate, Hz (default %(default)s)",
    )
    p.add_argument(
        "--rate-scale", type=bounded_float(RATE_SCALE_RANGE[1], RATE_SCALE_RANGE[0]),
        default=trained.rate_scale,
        help=f"rad/s multiplier, in [{RATE_SCALE_RANGE[0]:g}, {RATE_SCALE_RANGE[1]:g}] (default %(default)s: "
        "mrad/s)",
    )  # fmt: skip
    p.add_argument("--out", type=output_file(".pt"), required=True, help="classifier file to write (.pt)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    return parser


def _strict(value):
    """``value`` with every non-finite float as None, so that the JSON is strict (no NaN, Infinity)."""
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_strict(v) for v in value]
    return None if isinstance(value, float) and not math.isfinite(value) else value


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "fit":
            return fit(args)
        run = load_run(args.run) if args.run is not None else None  # its files must belong together
        classifier = run.classifier if run is not None else BarycenterClassifier.load(args.classifier)
        t, rates = read_telemetry(args.telemetry)
        note = recorded_elsewhere(args.telemetry, run, classifier)
        if note is not None:  # said, and in --json beside every answer, so that a script sees it too
            print(f"note: {note}", file=sys.stderr)
        manifest = recording_manifest(run, classifier)
        if manifest is not None:
            bound = reachable_rate(manifest, float(t[-1] - t[0]))
            reach = f"what {manifest.name}'s actuators reach in the recording"
            check_rates(args.telemetry, t, rates, bound, reach)
        method = identification_method(args, classifier, run)
        results = identify(method, args.telemetry, t, rates)
        for k, r in enumerate(results):  # never name a configuration that a NaN chose
            if not math.isfinite(r["distances"][r["nearest"]]):
                raise TelemetryError(
                    f"{args.telemetry}: series {k}: the {args.method} distances are not finite "
                    f"({r['distances']}): no configuration can be named"
                )
            if note is not None:
                r["note"] = note
    except (
        TelemetryError,
        ClassifierError,
        UsageError,
        RunError,
        ManifestError,
        SequenceError,
        OSError,
    ) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(_strict(results if len(results) > 1 else results[0]), indent=2, allow_nan=False))
        return 0
    for k, r in enumerate(results):
        head = f"series {k}: " if len(results) > 1 else ""
        if r["known"]:
            margin = (
                "the only one" if r["margin"] is None else f"margin {r['margin']:.4g} over the next nearest"
            )
            print(f"{head}configuration: {r['configuration']} ({margin})")
        else:
            nearest = r["distances"][r["nearest"]]
            if args.method != "softdtw":
                origin = f"the chi-square quantile at 1 - {args.alpha:g}"
            elif "held_out_accuracy" in classifier.calibration:
                origin = "calibrated on held-out responses"
            else:  # fit from telemetry
                origin = "calibrated on the responses it was fitted to"
            print(f"{head}configuration: unknown: nearest is {r['nearest']} at {nearest:.4g}, beyond "
                  f"the threshold {r['threshold']:.4g}, {origin}")  # fmt: skip
        for name, d in r["distances"].items():
            print(f"    {method.measure} to {name}: {d:.4g}")
        if args.method == "lsq":
            sigma = r["inertia_sigma"]
            estimate = inertia_parameters(r["inertia"])
            print("    inertia estimate (kg m^2, 1-sigma): " + ", ".join(
                f"{name} {v:.6g} +- {sigma[name]:.3g}" for name, v in zip(PARAMETERS, estimate)))  # fmt: skip
        print(f"    threshold for a known configuration: {r['threshold']:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
