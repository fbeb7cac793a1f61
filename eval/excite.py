"""Write a standard excitation (``vecsim.identification.excitations``) as a folder that reads like a
training run.

    python -m eval.excite prbs --manifest deployer6 --slots 5 --budget-s 20 --out runs/prbs-5

``--out DIR`` gets ``config.json`` (the manifest and scenario), ``best_sequence.json`` and
``classifier.pt`` (the soft-DTW classifier of the sequence, calibrated by simulation), so that
``eval.identify --run``, ``eval.robustness --run``, ``eval.baselines --run`` and
``vecsim.physics.simulate --sequence DIR/best_sequence.json`` work on it unchanged. ``file --sequence F``
writes the folder of any sequence file instead (a hand-made one, or another run's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.config import make_run_config
from agents.run_folder import RunFolder
from vecsim.episodes.calibration import calibrate_classifier
from vecsim.identification.excitations import KINDS, excitation, nominal_on_time
from vecsim.inputs.cli import (
    UsageError,
    bounded_int,
    input_file,
    interrupted,
    output_dir,
    positive_float,
    positive_int,
    seed_int,
)
from vecsim.inputs.files import write_text
from vecsim.inputs.limits import MIN_REALISATIONS
from vecsim.inputs.manifest import Manifest, ManifestError, load_manifest
from vecsim.inputs.scenario import ScenarioError, load_scenario
from vecsim.inputs.sequence import Sequence, SequenceError, load_sequence, sequence_to_json


def write_folder(out: Path, manifest: Manifest, scenario: str, sequence: Sequence, realisations: int) -> None:
    """``out``: config.json, best_sequence.json and classifier.pt (module docstring)."""
    config = make_run_config(scenario=scenario, manifest=manifest.source)
    write_text(out / "config.json", json.dumps(config.to_dict(), indent=2, sort_keys=True))
    write_text(out / "best_sequence.json", json.dumps(sequence_to_json(sequence, manifest), indent=2))
    classifier = calibrate_classifier(manifest, load_scenario(scenario), sequence, realisations=realisations)
    classifier.save(out / "classifier.pt")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eval.excite", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "kind", choices=(*KINDS, "file"),
        help="prbs, 3211 (multi-step), chirp (wheels only), pitch (the +y thruster), or file (--sequence)",
    )  # fmt: skip
    parser.add_argument("--sequence", type=input_file, default=None, help="file: the sequence JSON to write")
    parser.add_argument("--manifest", default="deployer", help="manifest name or file (default deployer)")
    parser.add_argument("--scenario", default="speed", help="scenario of the classifier (default speed)")
    parser.add_argument("--slots", type=positive_int, default=None, help="slots of the sequence")
    parser.add_argument(
        "--budget-s", type=positive_float, default=None,
        help="thruster on-time at full output, summed over the thrusters, s (default: none, no thrusters)",
    )  # fmt: skip
    parser.add_argument("--seed", type=seed_int, default=0, help="prbs: where the shift register starts")
    parser.add_argument(
        "--axis", choices=("x", "y", "z"), default="y", help="3211: the body axis (default y)"
    )
    parser.add_argument(
        "--realisations", type=bounded_int(10_000, MIN_REALISATIONS), default=20,
        help=f"noisy responses per configuration that calibrate the classifier, {MIN_REALISATIONS}..10000 "
        "(default 20)",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=output_dir, required=True,
        help="folder to write (module docstring); one that holds files needs --overwrite",
    )  # fmt: skip
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace the run in OUT (any kind): its files stay until the new ones are all written",
    )  # fmt: skip
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        folder = RunFolder(args.out, overwrite=args.overwrite)
        folder.check()
        manifest = load_manifest(args.manifest)
        if (args.kind == "file") != (args.sequence is not None):
            raise UsageError("--sequence goes with the kind file, and only with it")
        if args.kind == "file" and (args.slots, args.budget_s) != (None, None):
            raise UsageError("file writes the sequence as it is: --slots and --budget-s do not apply")
        if args.kind == "file":
            sequence = load_sequence(args.sequence, manifest)
        elif args.slots is None:
            raise UsageError(f"{args.kind} needs --slots")
        else:
            sequence = excitation(args.kind, manifest, args.slots, args.budget_s or 0.0, args.seed, args.axis)
        with folder:  # a run that --overwrite replaces stays until every new file is written
            write_folder(args.out, manifest, args.scenario, sequence, args.realisations)
    except (ManifestError, ScenarioError, SequenceError, UsageError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(args.out)
    slots = f"{len(sequence)} slot{'s' * (len(sequence) != 1)}"
    on_time = nominal_on_time(manifest, sequence)
    print(f"{args.kind}: {slots}, thruster on-time {on_time:.1f} s commanded -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
