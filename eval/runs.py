"""A training run's folder, read as the tools after a deployment need it.

``load_run`` reads ``config.json`` (the manifest and scenario of the run), ``best_sequence.json``
and ``classifier.pt``, and checks that they belong together: the classifier's configurations must
be the candidate configurations of the manifest and scenario the folder names, so that a tool
never simulates one manifest against another's classifier. Every problem is a ``RunError`` naming
the folder and the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from agents.config import RunConfig
from vecsim.files import read_json
from vecsim.identification import BarycenterClassifier, ClassifierError
from vecsim.manifest import Manifest, ManifestError, config_reference, load_manifest
from vecsim.scenario import Scenario, ScenarioError, candidate_stages, load_scenario
from vecsim.sequence import Sequence, SequenceError, load_sequence, sequence_to_json


class RunError(ValueError):
    """A run folder that cannot be used; the message names the folder and the file."""


@dataclass(frozen=True)
class TrainedRun:
    folder: Path
    config: RunConfig
    manifest: Manifest
    scenario: Scenario
    sequence: Sequence
    classifier: BarycenterClassifier | None  # None when the caller did not need classifier.pt


def load_run(folder: Path, need=("config.json", "classifier.pt", "best_sequence.json")) -> TrainedRun:
    """The run in ``folder`` (module docstring); ``need`` lists the files the caller cannot do without."""
    folder = Path(folder)
    missing = [name for name in need if not (folder / name).is_file()]
    if missing:
        raise RunError(f"{folder} lacks {missing}: not the folder of a finished training run")
    try:
        config = RunConfig.from_dict(read_json(folder / "config.json", "run configuration", RunError))
    except (TypeError, ValueError) as err:
        raise RunError(f"{folder / 'config.json'}: not a run configuration of this tool ({err})") from None
    if not isinstance(config.manifest, str) or not isinstance(config.scenario, str):
        raise RunError(f"{folder / 'config.json'}: manifest and scenario must be file names")
    try:
        manifest, scenario = load_manifest(config.manifest), load_scenario(config.scenario)
        sequence = load_sequence(folder / "best_sequence.json", manifest)
        classifier = BarycenterClassifier.load(folder / "classifier.pt") if "classifier.pt" in need else None
        expected = [manifest.configuration(s).name for s in candidate_stages(scenario, manifest)]
    except (ManifestError, ScenarioError, SequenceError, ClassifierError) as err:
        raise RunError(f"{folder}: {err}") from None
    if (
        classifier is not None
        and classifier.sequence
        and classifier.sequence != sequence_to_json(sequence, manifest)
    ):
        raise RunError(
            f"{folder / 'best_sequence.json'} is not the sequence that {folder / 'classifier.pt'} was "
            "calibrated for: not the files of one run"
        )
    made_for = classifier.calibration.get("scenario") if classifier is not None else None
    if made_for is not None and config_reference(made_for, "scenario") != config_reference(
        scenario.source, "scenario"
    ):
        raise RunError(
            f"{folder / 'classifier.pt'} was calibrated with the scenario {made_for}, but config.json names "
            f"{scenario.source}: not the files of one run"
        )
    if classifier is not None and classifier.configurations != expected:
        raise RunError(
            f"{folder / 'classifier.pt'} identifies {classifier.configurations}, but config.json's manifest "
            f"{manifest.source} and scenario give the configurations {expected}: not the files of one run"
        )
    return TrainedRun(folder, config, manifest, scenario, sequence, classifier)
