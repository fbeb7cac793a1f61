"""Shared fixtures: the shipped manifests and a way to edit a manifest's TOML before parsing."""

import copy
import tomllib

import pytest

from vecsim.manifest import load_manifest, parse_manifest, resolve_config_path


@pytest.fixture(scope="session")
def deployer():
    return load_manifest("deployer")


@pytest.fixture(scope="session")
def deployer_data():
    return tomllib.loads(resolve_config_path("deployer").read_text())


@pytest.fixture
def edited(deployer_data):
    """edited(change) -> Manifest parsed from the reference TOML after ``change(data)``."""

    def build(change):
        data = copy.deepcopy(deployer_data)
        change(data)
        return parse_manifest(data, source="test.toml")

    return build


def make_run_dir(path):
    """A training output folder without training, in ``path``: the four-slot thruster sequence as
    the best sequence, its classifier (6 realisations), the speed scenario's config and two
    metric rows."""
    import json
    from pathlib import Path

    from agents.config import make_run_config
    from agents.metrics import write_metrics
    from vecsim.calibration import calibrate_classifier
    from vecsim.scenario import load_scenario
    from vecsim.sequence import load_sequence, sequence_to_json

    manifest = load_manifest("deployer")
    sequence = load_sequence(
        Path(__file__).parents[1] / "configs" / "sequences" / "thrusters4.json", manifest
    )
    (path / "config.json").write_text(json.dumps(make_run_config().to_dict()))
    (path / "best_sequence.json").write_text(json.dumps(sequence_to_json(sequence, manifest)))
    classifier = calibrate_classifier(manifest, load_scenario("speed"), sequence, realisations=6)
    classifier.save(path / "classifier.pt")
    row = dict.fromkeys(
        ["episodes", "mean_final_f1", "success_rate", "mean_episode_slots", "mean_thruster_cost",
         "mean_wheel_cost", "loss_objective", "loss_critic", "loss_entropy", "clip_fraction", "eval_return",
         "eval_f1", "eval_slots", "eval_thruster_on_time_s", "eval_wheel_energy_j", "candidate_return"], 0.5
    )  # fmt: skip
    row["candidate"] = 0
    rows = [{"update": 1, "frames": 32768, "mean_episode_reward": -6.0, **row},
            {"update": 2, "frames": 65536, "mean_episode_reward": -5.0, **row}]  # fmt: skip
    write_metrics(path / "metrics.csv", rows)
    return path


@pytest.fixture
def run_dir(tmp_path):
    """``make_run_dir`` in the test's own folder."""
    return make_run_dir(tmp_path)
