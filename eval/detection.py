"""How heavy a payload error must be before the open set calls it "unknown": the detection limit.

    python -m eval.detection --run DIR [--payload P1] [--mass-errors 25,50,100,200,400]
        [--series 50] [--noise 1] [--uncertainty 1] [--methods marginal,likelihood,softdtw] [--json]

A payload whose mass is not its manifest's makes a configuration that no candidate is. For each
``--mass-errors`` value (kg, added to ``--payload``'s mass; the box's inertia grows with it), the
run's sequence is simulated at every candidate configuration that holds the payload, ``--series``
spacecraft each, drawn with the manifest's ``[uncertainty]`` times ``--uncertainty`` (each keeping
its hardware through the configurations) and the noise times ``--noise``; every response is
identified by each method, built from the manifest as it stands and told the noise. Per method and
error: the share of responses flagged "unknown" with its 95% Wilson interval, and the share taken
for the configuration it came from. The detection limit is the smallest error flagged in at least
95% of the responses; with none, it is beyond the largest error given. An error of 0 measures how
often the open set rejects a known configuration.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

from agents.run_folder import RunError, load_run
from eval.robustness import wilson
from vecsim.identification.methods import HARDWARE_SEED, METHODS, TOLD, build_method
from vecsim.inputs.cli import (
    UsageError,
    bounded_int,
    input_dir,
    interrupted,
    multiplier,
    number_list,
    positive_float,
    seed_int,
)
from vecsim.inputs.files import read_toml
from vecsim.inputs.manifest import Manifest, ManifestError, parse_manifest
from vecsim.inputs.scenario import candidate_stages
from vecsim.physics.hardware import draw_spacecraft
from vecsim.physics.noise import scale_noise
from vecsim.physics.simulate import simulate

DETECTED = 0.95  # share of responses flagged "unknown" that detects an error
CHOICES = [m for m in METHODS if m not in TOLD]  # the limit is told the truth, here none it could be told
COLUMNS = ["method", "payload", "mass_error_kg", "responses", "flagged", "ci_low", "ci_high", "as_own"]


def heavier(manifest: Manifest, payload: str, error: float) -> Manifest:
    """The manifest with ``error`` kg added to ``payload``'s mass (its shape and place kept)."""
    data = copy.deepcopy(read_toml(Path(manifest.source), "manifest", ManifestError))
    data["payloads"][payload]["mass"] = data["payloads"][payload]["mass"] + error
    return parse_manifest(data, source=f"{manifest.source} with {payload} {error:+g} kg")


def detection(args) -> list[dict]:
    """The rows (``COLUMNS``) of every method and mass error (module docstring)."""
    run = load_run(args.run)
    manifest, sequence = run.manifest, run.sequence
    first = manifest.configurations[0]
    payloads = [*first.aboard, *first.deployed]
    payload = args.payload or payloads[0]
    if payload not in payloads:
        raise UsageError(f"--payload {payload!r} is not a payload of {manifest.name} ({', '.join(payloads)})")
    stages = [
        s for s in candidate_stages(run.scenario, manifest) if payload in manifest.configuration(s).aboard
    ]
    if not stages:
        raise UsageError(f"--payload {payload}: no candidate configuration of {manifest.name} holds it")
    candidates = [manifest.configuration(s) for s in candidate_stages(run.scenario, manifest)]
    noisy = scale_noise(manifest, sensor=args.noise, actuation=args.noise)
    methods = {m: build_method(m, run.classifier, noisy, sequence, candidates) for m in args.methods}
    craft = draw_spacecraft(noisy, args.series, args.seed + HARDWARE_SEED, args.uncertainty)
    rows = []
    for error in args.mass_errors:
        truth = scale_noise(heavier(manifest, payload, error), sensor=args.noise, actuation=args.noise)
        tally = {m: [0, 0, 0] for m in methods}  # flagged, taken for its own configuration, responses
        for index, stage in enumerate(stages):
            out = simulate(truth, stage, sequence, args.series, args.seed + 1000 * index, spacecraft=craft)
            own = manifest.configuration(stage).name
            for name, method in methods.items():
                results = method.identify(out["t"], out["omega_measured"], out["wheel_speed"])
                tally[name][0] += sum(not r["known"] for r in results)
                tally[name][1] += sum(r["known"] and r["nearest"] == own for r in results)
                tally[name][2] += len(results)
        for name, (flagged, as_own, total) in tally.items():
            low, high = wilson(flagged, total)
            rows.append({"method": name, "payload": payload, "mass_error_kg": error, "responses": total,
                         "flagged": flagged / total, "ci_low": low, "ci_high": high,
                         "as_own": as_own / total})  # fmt: skip
    return rows


def detection_limits(rows: list[dict]) -> dict:
    """Per method, the smallest mass error flagged in at least ``DETECTED`` of its responses (None
    when none is)."""
    limits = {}
    for row in rows:
        limits.setdefault(row["method"], None)
        if row["flagged"] >= DETECTED and row["mass_error_kg"] > 0:
            found = limits[row["method"]]
            limits[row["method"]] = (
                row["mass_error_kg"] if found is None else min(found, row["mass_error_kg"])
            )
    return limits


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.detection", description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=input_dir, required=True, help="run or excitation folder")
    parser.add_argument("--payload", default=None, help="the payload whose mass is off (default: the first)")
    parser.add_argument(
        "--mass-errors", type=number_list(zero=True), default=[0.0, 25.0, 50.0, 100.0, 200.0, 400.0],
        help="kg added to the payload's mass, comma-separated (default 0,25,50,100,200,400)",
    )  # fmt: skip
    parser.add_argument(
        "--series", type=bounded_int(10_000), default=50, help="spacecraft per configuration (default 50)"
    )
    parser.add_argument(
        "--noise", type=positive_float, default=1.0,
        help="multiplier of the manifest's noise, which the methods are told (default 1)",
    )  # fmt: skip
    parser.add_argument(
        "--uncertainty", type=multiplier, default=1.0,
        help="multiplier of the manifest's [uncertainty] the spacecraft are drawn with (default 1)",
    )  # fmt: skip
    parser.add_argument(
        "--methods", default="marginal,likelihood,softdtw",
        help=f"comma-separated, of {', '.join(CHOICES)} (default marginal,likelihood,softdtw)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the spacecraft and recordings (default 0)"
    )
    parser.add_argument("--json", action="store_true", help="print the rows and the limits as JSON")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        wrong = [m for m in args.methods if m not in CHOICES]
        if wrong or not args.methods or len(set(args.methods)) < len(args.methods):
            raise UsageError(f"--methods: {','.join(args.methods)!r} must name some of {', '.join(CHOICES)}, "
                             "each once")  # fmt: skip
        rows = detection(args)
    except (RunError, UsageError, ManifestError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(None)
    limits = detection_limits(rows)
    if args.json:
        print(json.dumps({"rows": rows, "detection_limit_kg": limits}, indent=2))
        return 0
    print("| method | payload mass error | flagged unknown (95% CI) | taken for its own configuration |")
    print("| --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['method']} | {r['mass_error_kg']:+g} kg | {r['flagged']:.3f} ({r['ci_low']:.3f}-"
              f"{r['ci_high']:.3f}) | {r['as_own']:.3f} |")  # fmt: skip
    for method, limit in limits.items():
        largest = max(args.mass_errors)
        said = f"{limit:g} kg" if limit is not None else f"beyond {largest:g} kg"
        print(f"{method}: detection limit {said} (flagged in at least {DETECTED:.0%} of the responses)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
