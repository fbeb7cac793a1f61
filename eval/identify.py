"""Identify a deployer's configuration from gyro telemetry recorded while a sequence was fired.

    python -m eval.identify classify --run DIR --telemetry FILE [--json]
    python -m eval.identify classify --classifier classifier.pt --telemetry FILE [--json]
    python -m eval.identify fit --telemetry A.csv B.csv ... --labels NAME_A NAME_B ... --out classifier.pt

Telemetry is a CSV with header ``t,wx,wy,wz`` (s since the sequence started, rad/s in body axes),
or the npz that ``python -m vecsim.simulate`` writes (``t`` and ``omega_measured``; each realisation
is classified). The rates are averaged over each period of the classifier's sample rate, taken
relative to the first average and scaled, exactly as in training (``vecsim/core.py``), then compared
with each configuration's barycenter by soft-DTW. The answer is the nearest configuration, its
margin over the second nearest, and, when even the nearest is farther than the classifier's
threshold (calibrated on held-out responses, ``agents/classifier.py``), "unknown": no known
configuration matches, for example a payload of the wrong mass.

``fit`` builds a classifier from recorded, labelled responses alone (the paper's telemetry case,
where the sequence cannot be changed): one barycenter per label, and as threshold the largest
soft-DTW from a response to its own label's barycenter plus one spread (that maximum minus the
median), as ``agents/classifier.py`` does with held-out responses.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from vecsim.barycenter import softdtw_barycenter
from vecsim.softdtw import cdist_soft_dtw


class TelemetryError(ValueError):
    """Telemetry that cannot be classified; the message names the problem."""


def read_telemetry(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) s and rates (R, T, 3) rad/s from a CSV (one series) or a simulate npz."""
    path = Path(path)
    if not path.exists():
        raise TelemetryError(f"{path}: no such telemetry file")
    if path.suffix == ".npz":
        data = np.load(path)
        for key in ("t", "omega_measured"):
            if key not in data:
                raise TelemetryError(f"{path}: npz has no '{key}' array (keys: {sorted(data.files)})")
        t, rates = np.asarray(data["t"], float), np.asarray(data["omega_measured"], float)
        if rates.ndim == 2:
            rates = rates[None]
    else:
        with open(path, newline="") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in ("t", "wx", "wy", "wz") if c not in (reader.fieldnames or [])]
            if missing:
                raise TelemetryError(f"{path}: missing column(s) {missing}; the header must be t,wx,wy,wz")
            rows = []
            for line, row in enumerate(reader, start=2):
                try:
                    values = [float(row[c]) for c in ("t", "wx", "wy", "wz")]
                except (TypeError, ValueError):
                    raise TelemetryError(f"{path}: line {line}: not a number in {row}") from None
                rows.append(values)
        if not rows:
            raise TelemetryError(f"{path}: no samples")
        array = np.array(rows)
        t, rates = array[:, 0], array[None, :, 1:]
    if rates.shape[-1] != 3 or rates.shape[-2] != t.shape[0]:
        raise TelemetryError(f"{path}: rates of shape {rates.shape} do not match {t.shape[0]} times")
    bad = np.argwhere(~np.isfinite(rates).all(-1) | ~np.isfinite(t)[None])
    if len(bad):
        raise TelemetryError(
            f"{path}: NaN or infinite value at sample {int(bad[0][-1])} (t = {t[bad[0][-1]]})"
        )
    steps = np.diff(t)
    if len(steps) and (steps <= 0).any():
        k = int(np.argmax(steps <= 0)) + 1
        raise TelemetryError(f"{path}: time is not increasing at sample {k} (t = {t[k - 1]} then {t[k]})")
    return t, rates


def preprocess(
    t: np.ndarray, rates: np.ndarray, duration: float, sample_hz: float, rate_scale: float, source="telemetry"
):
    """Series (R, T, 3) as the classifier sees them: means over each 1/sample_hz period of
    (0, duration], relative to the first mean, times rate_scale."""
    if len(t) < 2:
        raise TelemetryError(f"{source}: needs at least 2 samples, got {len(t)}")
    dt = np.diff(t)
    if np.abs(dt - dt.mean()).max() > 1e-6 * dt.mean():
        raise TelemetryError(
            f"{source}: samples are not evenly spaced (steps from {dt.min()} to {dt.max()} s)"
        )
    per_window = 1.0 / (sample_hz * dt.mean())
    if abs(per_window - round(per_window)) > 1e-6 or round(per_window) < 1:
        raise TelemetryError(
            f"{source}: cannot resample {1 / dt.mean():.6g} Hz telemetry to the classifier's "
            f"{sample_hz:g} Hz: the rate must be a whole multiple of it"
        )
    if t[-1] < duration - 1e-9 or t[0] > 1e-9:
        raise TelemetryError(
            f"{source}: covers {t[0]:g} to {t[-1]:g} s, but the sequence runs from 0 to {duration:g} s"
        )
    n = round(per_window)
    windows = round(duration * sample_hz)
    start = int(np.argmin(np.abs(t))) + 1  # the sample at t = 0 is the state before any actuation
    body = rates[:, start : start + windows * n]
    series = body.reshape(rates.shape[0], windows, n, 3).mean(2)
    return (series - series[:, :1]) * rate_scale


def load_classifier(path: Path) -> dict:
    path = Path(path)
    if not path.exists():
        raise TelemetryError(f"{path}: no such classifier file")
    try:
        return torch.load(path, weights_only=True)
    except Exception as err:  # a damaged file raises one of several types
        raise TelemetryError(f"{path}: unreadable classifier ({type(err).__name__})") from None


def sequence_duration(classifier: dict) -> float:
    return (
        float(sum(slot["duration"] for slot in classifier["sequence"]))
        if classifier.get("sequence")
        else float(classifier["duration"])
    )


def classify(classifier: dict, series: np.ndarray) -> list[dict]:
    """Nearest configuration, distances, margin and open-set verdict for each series (R, T, 3)."""
    centers = torch.as_tensor(classifier["barycenters"], dtype=torch.float64)
    if series.shape[1:] != tuple(centers.shape[1:]):
        raise TelemetryError(
            f"series of shape {series.shape[1:]} do not match the barycenters {tuple(centers.shape[1:])}"
        )
    dists = cdist_soft_dtw(torch.as_tensor(series), centers, classifier["gamma"]).numpy()
    names = classifier["configurations"]
    results = []
    for row in dists:
        order = np.argsort(row)
        best = int(order[0])
        margin = float(row[order[1]] - row[best]) if len(row) > 1 else math.inf
        known = bool(row[best] <= classifier["threshold"])
        results.append({
            "configuration": names[best] if known else "unknown",
            "nearest": names[best],
            "distances": {name: float(d) for name, d in zip(names, row)},
            "margin": margin,
            "threshold": float(classifier["threshold"]),
            "known": known,
        })  # fmt: skip
    return results


def fit(series_by_label: dict, gamma: float, sample_hz: float, rate_scale: float, duration: float) -> dict:
    """A classifier from labelled series: label -> (n, T, 3)."""
    names = list(series_by_label)
    lengths = {s.shape[1] for s in series_by_label.values()}
    if len(lengths) != 1:
        raise TelemetryError(f"all telemetry must give series of one length, got {sorted(lengths)}")
    centers = torch.stack([softdtw_barycenter(series_by_label[n], gamma, max_iter=100) for n in names])
    own = torch.cat(
        [
            cdist_soft_dtw(torch.as_tensor(series_by_label[n]), centers[k : k + 1], gamma)[:, 0]
            for k, n in enumerate(names)
        ]
    )
    return {
        "format": 1, "configurations": names, "gamma": gamma, "sample_hz": sample_hz,
        "rate_scale": rate_scale, "duration": duration, "sequence": [], "barycenters": centers,
        "threshold": float(own.max() + (own.max() - own.median())),
    }  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.identify", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("classify", help="which configuration produced this telemetry")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", type=Path, help="training output folder holding classifier.pt")
    source.add_argument("--classifier", type=Path, help="a classifier.pt file")
    p.add_argument(
        "--telemetry", type=Path, required=True, help="CSV t,wx,wy,wz (s, rad/s) or a simulate npz"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("fit", help="build a classifier from labelled telemetry alone")
    p.add_argument("--telemetry", type=Path, nargs="+", required=True, help="telemetry files")
    p.add_argument("--labels", nargs="+", required=True, help="configuration name of each file")
    p.add_argument("--duration", type=float, required=True, help="s of actuation the telemetry covers")
    p.add_argument("--gamma", type=float, default=0.1, help="soft-DTW gamma (default 0.1)")
    p.add_argument("--sample-hz", type=float, default=1.0, help="classifier rate (default 1 Hz)")
    p.add_argument("--rate-scale", type=float, default=1000.0, help="rad/s multiplier (default 1000: mrad/s)")
    p.add_argument("--out", type=Path, required=True, help="classifier.pt to write")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "fit":
            if len(args.labels) != len(args.telemetry):
                raise TelemetryError(f"{len(args.telemetry)} telemetry files but {len(args.labels)} labels")
            groups: dict = {}
            for path, label in zip(args.telemetry, args.labels):
                t, rates = read_telemetry(path)
                series = preprocess(t, rates, args.duration, args.sample_hz, args.rate_scale, str(path))
                groups.setdefault(label, []).append(series)
            groups = {k: np.concatenate(v) for k, v in groups.items()}
            classifier = fit(groups, args.gamma, args.sample_hz, args.rate_scale, args.duration)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            torch.save(classifier, args.out)
            print(f"classifier of {len(groups)} configurations ({', '.join(groups)}), threshold "
                  f"{classifier['threshold']:.4g} -> {args.out}")  # fmt: skip
            return 0
        classifier = load_classifier(args.classifier or args.run / "classifier.pt")
        t, rates = read_telemetry(args.telemetry)
        duration = sequence_duration(classifier)
        series = preprocess(
            t, rates, duration, classifier["sample_hz"], classifier["rate_scale"], str(args.telemetry)
        )
        results = classify(classifier, series)
    except TelemetryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
        return 0
    for k, r in enumerate(results):
        head = f"series {k}: " if len(results) > 1 else ""
        if r["known"]:
            print(
                f"{head}configuration: {r['configuration']} (margin {r['margin']:.4g} over the next nearest)"
            )
        else:
            nearest = r["distances"][r["nearest"]]
            print(f"{head}configuration: unknown: nearest is {r['nearest']} at {nearest:.4g}, beyond "
                  f"the threshold {r['threshold']:.4g} calibrated on held-out responses")  # fmt: skip
        for name, d in r["distances"].items():
            print(f"    soft-DTW to {name}: {d:.4g}")
        print(f"    threshold for a known configuration: {r['threshold']:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
