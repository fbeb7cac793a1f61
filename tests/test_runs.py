"""A run's folder names the shipped manifest and scenario by name, so that it works wherever it
is copied; folders written with absolute paths still read, and still resume."""

import json
import shutil

import torch

from agents.config import RunConfig, make_run_config
from eval.runs import load_run
from vecsim.manifest import config_reference, resolve_config_path
from vecsim.scenario import load_scenario


def test_config_reference_names_shipped_files_and_keeps_other_paths(tmp_path):
    speed = load_scenario("speed").source
    assert config_reference(resolve_config_path("deployer6")) == "deployer6"
    assert config_reference(speed, "scenario") == "speed"
    own = tmp_path / "deployer6.toml"  # a user's copy is not the shipped file, whatever its name
    shutil.copy(resolve_config_path("deployer6"), own)
    assert config_reference(own) == str(own.resolve())
    assert config_reference("deployer6") == "deployer6"  # a name stays a name
    gone = "/elsewhere/configs/deployer6.toml"  # a file that is not here is left as it is
    assert config_reference(gone) == gone


def test_a_run_folder_holds_names_and_works_when_moved(run_dir, tmp_path):
    config = json.loads((run_dir / "config.json").read_text())
    assert (config["manifest"], config["scenario"]) == ("deployer", "speed")
    calibration = torch.load(run_dir / "classifier.pt", weights_only=True)["calibration"]
    assert (calibration["manifest"], calibration["scenario"]) == ("deployer", "speed")
    moved = shutil.copytree(run_dir, tmp_path / "elsewhere" / "run")
    run = load_run(moved)
    assert run.manifest.name == "deployer" and run.scenario.name == "speed"
    assert run.classifier.configurations == [c.name for c in run.manifest.configurations]


def test_a_run_written_with_absolute_paths_still_reads_and_resumes(run_dir):
    """config.json and the checkpoint of a run from before: the shipped files by absolute path.
    They read as the same configuration (so --resume accepts the run), and load_run accepts the
    classifier's absolute scenario path against config.json's name."""
    new = make_run_config(manifest="deployer6", scenario="fuel").to_dict()
    old = dict(new, manifest=str(resolve_config_path("deployer6")), scenario=load_scenario("fuel").source)
    assert RunConfig.from_dict(old).to_dict() == new
    state = torch.load(run_dir / "classifier.pt", weights_only=True)
    state["calibration"]["scenario"] = load_scenario("speed").source
    torch.save(state, run_dir / "classifier.pt")
    assert load_run(run_dir).scenario.name == "speed"
